"""Reaching targets never shown: leave-one-out against two baselines (DESIGN step 12).

A model of several reaches with their targets as context
(``DSGMR().fit(chains, context="target")``) is judged on reaches it did not
see: each held-out reach is reproduced for its own target by a model fitted
on the others, and compared with the held-out demonstration. Two baselines
get the same information (the other demonstrations and their targets):

``nearest``
    the demonstration whose target is nearest to the held-out one;
``blend``
    a barycentric blend, in point space, of the demonstrations of the three
    nearest targets, with weights summing to one that bring the blended
    target closest to the held-out one.

Errors are in % of the held-out arm's length: the tip at the end against the
target, and the RMS 3-D distance over the whole motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .link_chain import LinkChain, reach_target

__all__ = ["HeldOut", "leave_one_out", "blend_weights", "interior"]


@dataclass(frozen=True)
class HeldOut:
    """One held-out reach: what the model and the baselines did for its target.

    Attributes
    ----------
    index : int
        The held-out demonstration.
    target : ndarray, shape (3,)
        Its target (base frame, metres).
    n_components : int
        K of the model fitted on the others.
    fit_seconds : float
    model_tip_pct, model_rms_pct : float
        The model's reproduction for the target: tip at the end against the
        target, whole motion against the held-out demonstration.
    nearest_tip_pct, nearest_rms_pct : float
        The same for the nearest demonstration.
    blend_tip_pct, blend_rms_pct : float
        The same for the barycentric blend of the three nearest.
    model_end_tip : ndarray, shape (3,)
        Where the model's reproduction ends (base frame, metres).
    train_tip_pct : float
        The model's end-tip error on the reaches it was fitted on (median,
        % of their arm lengths): what it misses even without generalising.
    model : DSGMR
        The model fitted on the others (to transfer it to the robot, say).
    """

    index: int
    target: np.ndarray
    n_components: int
    fit_seconds: float
    model_tip_pct: float
    model_rms_pct: float
    nearest_tip_pct: float
    nearest_rms_pct: float
    blend_tip_pct: float
    blend_rms_pct: float
    model_end_tip: np.ndarray
    train_tip_pct: float
    model: object


def blend_weights(targets, target) -> np.ndarray:
    """Weights summing to one of the rows of ``targets`` (m, 3) whose blend is closest to ``target``."""
    targets = np.asarray(targets, dtype=float)
    d = targets[1:] - targets[0]
    w, *_ = np.linalg.lstsq(d.T, np.asarray(target, dtype=float) - targets[0], rcond=None)
    return np.concatenate([[1.0 - w.sum()], w])


def interior(targets) -> np.ndarray:
    """Indices of the targets that the other targets surround.

    A target is interior when it lies inside the convex hull of the others
    by at least half their spacing (the median distance from a target to its
    nearest other one), in the targets' principal plane (their two leading
    principal axes), as reach targets spread over a patch of the workspace:
    such a reach can be held out without asking the model to extrapolate.
    On a grid of targets these are the ones off its edge.

    Parameters
    ----------
    targets : array_like, shape (n, 3)

    Returns
    -------
    ndarray of int
    """
    from scipy.spatial import ConvexHull, QhullError

    from .dsgmr import _median_spacing

    t = np.asarray(targets, dtype=float)
    if t.ndim != 2 or t.shape[1] != 3 or len(t) < 4:
        raise ValueError(f"targets must have shape (n, 3) with n >= 4, got {t.shape}")
    t = t - t.mean(axis=0)
    p = t @ np.linalg.svd(t, full_matrices=False)[2][:2].T
    spacing = _median_spacing(p)
    inside = []
    for i in range(len(p)):
        try:
            eq = ConvexHull(np.delete(p, i, axis=0)).equations  # inside: normal . x + offset <= 0
        except QhullError:  # the others on a line: no hull to be inside
            continue
        if (eq[:, :2] @ p[i] + eq[:, 2]).max() < -0.5 * spacing:
            inside.append(i)
    return np.array(inside, dtype=int)


def _rms_pct(a, b, length):
    e = np.linalg.norm(a - b, axis=-1)
    return float(100 * np.sqrt((e**2).mean()) / length)


def leave_one_out(chains, held_out=None, model=None) -> list[HeldOut]:
    """Hold each of ``held_out`` out in turn, fit on the rest, reproduce for its target.

    Parameters
    ----------
    chains : sequence of LinkChain
        Reaches of one skill, on one grid and in one base frame.
    held_out : sequence of int, optional
        Which to hold out (the interior of a family: a held-out reach at the
        edge would ask the model to extrapolate); all by default.
    model : DSGMR, optional
        Unfitted settings of the model (cloned for every fit); ``DSGMR()``
        by default.

    Returns
    -------
    list of HeldOut
    """
    import time

    from sklearn.base import clone

    from .dsgmr import DSGMR

    chains = list(chains)
    if len(chains) < 4 or not all(isinstance(c, LinkChain) for c in chains):
        raise ValueError("chains must be at least 4 LinkChain reaches (3 to blend, 1 to hold out)")
    template = DSGMR() if model is None else model
    if not isinstance(template, DSGMR):
        raise TypeError(f"model must be a DSGMR (unfitted settings), got {type(template).__name__}")
    targets = np.stack([reach_target(c) for c in chains])
    held_out = range(len(chains)) if held_out is None else [int(i) for i in held_out]
    out = []
    for i in held_out:
        train = [k for k in range(len(chains)) if k != i]
        held, target = chains[i], targets[i]
        length = held.arm_length
        start = time.perf_counter()
        m = clone(template).fit([chains[k] for k in train], context="target")  # the targets above
        seconds = time.perf_counter() - start
        rep = m.reproduce(context=target)
        truth = held.positions()
        near = [train[k] for k in np.argsort(np.linalg.norm(targets[train] - target, axis=1))[:3]]
        w = blend_weights(targets[near], target)
        blend = sum(wk * chains[k].positions() for wk, k in zip(w, near))
        end = reach_target(rep)
        train_tip = [np.linalg.norm(reach_target(m.reproduce(context=targets[k])) - targets[k]) / chains[k].arm_length
                     for k in train]
        out.append(HeldOut(
            index=i, target=target, n_components=m.n_components_, fit_seconds=seconds,
            model_tip_pct=float(100 * np.linalg.norm(end - target) / length),
            model_rms_pct=_rms_pct(rep.positions(), truth, length),
            nearest_tip_pct=float(100 * np.linalg.norm(targets[near[0]] - target) / length),
            nearest_rms_pct=_rms_pct(chains[near[0]].positions(), truth, length),
            blend_tip_pct=float(100 * np.linalg.norm(blend[-1, -1] @ held.base_rotation - target) / length),
            blend_rms_pct=_rms_pct(blend, truth, length), model_end_tip=end,
            train_tip_pct=float(100 * np.median(train_tip)), model=m))
    return out
