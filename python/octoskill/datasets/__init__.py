"""Physically simulated octopus reaches shipped with octoskill.

No octopus recording is public, so these reaches, computed with
:mod:`octoskill.simulate` (a tapered Cosserat rod with a clamped base in
water, driven by a travelling wave of rest curvature and optional proximal
elongation), are what defaults are chosen on. Every reach has 100 frames of
100 points, base to tip, in metres and seconds, base at the origin, in the
base frame :data:`BASE_ROTATION` (columns = base x, y, z in world
coordinates, z along the first element); the clean points are stored as
float32.

Families
--------
:func:`reaches` (``"sim-00"`` ... ``"sim-15"``)
    16 single reaches of different arms and motions. Every parameter not
    listed is drawn from the member's seed (100-115) within the ranges of
    :func:`octoskill.simulate.reach`; :func:`reach_params` gives all of them.

    ======  ===========================================================
    sim-00  drawn from the seed, starts at rest
    sim-01  starts already moving (start_phase 0.2)
    sim-02  strong elongation (0.9)
    sim-03  sharp bend (sharpness 20 rad per arm length, width 0.03)
    sim-04  already moving (0.25), strong elongation (0.8)
    sim-05  no elongation
    sim-06  already moving (0.15), soft arm (E = 25 kPa)
    sim-07  stiff arm (E = 300 kPa), strong elongation (1.0)
    sim-08  short arm (0.15 m), bend stops at u = 0.8
    sim-09  already moving (0.3), sharp bend (16, width 0.035)
    sim-10  long arm (0.26 m), slow wave (1.4 s)
    sim-11  no elongation, fast wave (0.7 s)
    sim-12  already moving (0.1), strong elongation (0.85)
    sim-13  sharp bend (24, width 0.03), bend stops at u = 0.85
    sim-14  strongly out of plane (0.35)
    sim-15  drawn from the seed, starts at rest
    ======  ===========================================================

    ``reaches(tracked=True)`` gives their tracker-like variants in the same
    order (:func:`track`): 0.5-1 mm noise, 85-115 points a frame evenly spaced
    in arc length, and about 15 % of frames that lose their distal 10-20 %.
    They are made on load from the clean reaches with fixed seeds; the
    clean reach is each variant's noise-free twin.

:func:`target_family` (``"target-00"`` ... ``"target-15"``)
    One arm (0.2 m, every physical parameter fixed: ``TARGET_ARM``)
    reaching to 16 targets: the bending plane in {-45, -15, 15, 45}
    degrees about the base z axis times the reach extent (where the bend
    stops, in u) in {0.45, 0.61, 0.77, 0.93}, member ``i`` at plane
    ``i % 4`` and extent ``i // 4``. The targets (tip at the end, in the
    base frame) cover x 40-93 mm, y -66-69 mm, z 112-205 mm; grid
    neighbours are 30-50 mm apart. The four interior members (5, 6, 9, 10)
    serve for leave-one-out.

Regenerate the files with ``python -m octoskill.simulate`` (PyElastica,
``pip install "octoskill[sim]"``; about two minutes on two cores). Loading
needs numpy and scipy only.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from .._validation import check_float
from ..data import Demonstration
from ..simulate import BASE_ROTATION
from . import _families

__all__ = ["BASE_ROTATION", "TargetFamily", "reach_params", "reaches", "target_family", "track"]

_HERE = Path(__file__).parent
#: Physical parameters of the arm of :func:`target_family` (see :func:`octoskill.simulate.reach`).
TARGET_ARM = dict(_families.TARGET_ARM)

# Seeds of the tracker-like variants: member i of a family uses base + i.
_TRACK_SEEDS = {"reaches": 1000, "targets": 2000}


@lru_cache(maxsize=None)
def _load(key: str) -> dict:
    family = next(f for f in _families.FAMILIES if f.key == key)
    return _families.read(_HERE / family.filename)


def _clean(key: str) -> list[Demonstration]:
    data = _load(key)
    return [Demonstration(t, list(p.astype(np.float64)), name=str(n))
            for t, p, n in zip(data["times"], data["points"], data["names"])]


def _check_tracked(tracked) -> bool:
    if not isinstance(tracked, bool):
        raise TypeError(f"tracked must be True or False, got {tracked!r}")
    return tracked


def track(demo: Demonstration, random_state=0, *, noise=None, n_points=(85, 115),
          loss_rate: float = 0.15, loss=(0.10, 0.20)) -> Demonstration:
    """What a motion tracker would record of a clean reach.

    Each frame is resampled at evenly spaced arc lengths along a cubic
    spline through the clean points, with a point count drawn per frame;
    some frames lose their distal part (the tracker missed the tip); every
    coordinate gets Gaussian noise.

    Parameters
    ----------
    demo : Demonstration
        The clean reach (points base to tip).
    random_state : int or numpy.random.Generator
        Seed; the same seed gives the same variant.
    noise : float, optional
        Noise standard deviation per coordinate, m (>= 0); drawn uniformly
        from 0.5-1 mm if not given.
    n_points : (int, int)
        Inclusive range of the point count per frame (low >= 3).
    loss_rate : float
        Probability in [0, 1] that a frame loses its distal part.
    loss : (float, float)
        Range of the lost fraction of the arc length, within [0, 0.9].

    Returns
    -------
    Demonstration
        Same times and name (with ``" (tracked)"`` appended).
    """
    if not isinstance(demo, Demonstration):
        raise TypeError(f"demo must be a Demonstration, got {type(demo).__name__}")
    rng = np.random.default_rng(random_state)
    sigma = rng.uniform(0.5e-3, 1.0e-3)
    if noise is not None:
        sigma = check_float(noise, "noise", nonnegative=True)
    lo, hi = (int(v) for v in n_points)
    if not 3 <= lo <= hi:
        raise ValueError(f"n_points must be a range (low, high) with 3 <= low <= high, got {n_points!r}")
    loss_rate = check_float(loss_rate, "loss_rate", minimum=0.0, maximum=1.0)
    l_lo, l_hi = (float(v) for v in loss)
    if not 0.0 <= l_lo <= l_hi <= 0.9:
        raise ValueError(f"loss must be a range (low, high) with 0 <= low <= high <= 0.9, got {loss!r}")
    frames = []
    for pts in demo.frames:
        count = int(rng.integers(lo, hi + 1))
        lost = rng.uniform(l_lo, l_hi) if rng.random() < loss_rate else 0.0
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        along = np.linspace(0.0, (1.0 - lost) * arc[-1], count)
        out = CubicSpline(arc, pts, axis=0)(along)
        frames.append(out + rng.normal(0.0, sigma, out.shape))
    name = None if demo.name is None else f"{demo.name} (tracked)"
    return Demonstration(demo.times, frames, name=name)


def reaches(tracked: bool = False) -> list[Demonstration]:
    """The 16 single simulated reaches ``"sim-00"`` ... ``"sim-15"`` (module notes).

    Parameters
    ----------
    tracked : bool
        Return the tracker-like variants (:func:`track` with seed 1000 + i for
        member i) instead of the clean reaches.

    Returns
    -------
    list of Demonstration
        Clean: 100 frames of 100 points each, noise-free (float32 precision).
    """
    demos = _clean("reaches")
    if _check_tracked(tracked):
        demos = [track(d, _TRACK_SEEDS["reaches"] + i) for i, d in enumerate(demos)]
    return demos


def reach_params(family: str = "reaches") -> list[dict]:
    """The physical parameters of every member (see :func:`octoskill.simulate.reach`).

    Parameters
    ----------
    family : {"reaches", "targets"}

    Returns
    -------
    list of dict
        Parameter name -> value, in the members' order.
    """
    if family not in _TRACK_SEEDS:
        raise ValueError(f"family must be 'reaches' or 'targets', got {family!r}")
    return [json.loads(str(p)) for p in _load(family)["params"]]


@dataclass(frozen=True)
class TargetFamily:
    """Reaches of one arm towards a grid of targets.

    Attributes
    ----------
    demos : list of Demonstration
        The reaches, ``"target-00"`` ... ``"target-15"``, 100 frames of 100
        points; clean or tracked.
    base_rotation : ndarray, shape (3, 3)
        The base frame all of them are recorded in (columns = base x, y, z in
        world coordinates, z along the first element).
    targets : ndarray, shape (n, 3)
        Tip of each clean reach at its last frame, in the base frame, metres.
    grid : ndarray, shape (n, 2)
        The varied parameters of each member: bending plane (rad, about the
        base z axis) and reach extent (material position where the bend stops).
    interior : ndarray of int, shape (n_interior,)
        Members whose grid neighbours surround them on both axes (for
        leave-one-out: held out, they are interpolated, not extrapolated).
    """

    demos: list
    base_rotation: np.ndarray
    targets: np.ndarray
    grid: np.ndarray

    @property
    def interior(self) -> np.ndarray:
        planes, extents = np.unique(self.grid[:, 0]), np.unique(self.grid[:, 1])
        return np.flatnonzero((self.grid[:, 0] > planes[0]) & (self.grid[:, 0] < planes[-1])
                              & (self.grid[:, 1] > extents[0]) & (self.grid[:, 1] < extents[-1]))

    def context(self) -> np.ndarray:
        """Targets as the context of each demonstration, shape (n, 3) (the same as ``targets``)."""
        return self.targets.copy()


def target_family(tracked: bool = False) -> TargetFamily:
    """One arm's reaches toward 16 targets on a 4 x 4 grid (module notes).

    Parameters
    ----------
    tracked : bool
        Tracker-like variants (:func:`track`, seed 2000 + i) instead of the
        clean reaches; the targets stay those of the clean reaches.

    Returns
    -------
    TargetFamily
    """
    data = _load("targets")
    demos = _clean("targets")
    if _check_tracked(tracked):
        demos = [track(d, _TRACK_SEEDS["targets"] + i) for i, d in enumerate(demos)]
    return TargetFamily(demos=demos, base_rotation=np.array(data["base_rotation"], dtype=float),
                        targets=np.array(data["targets"], dtype=float), grid=np.array(data["grid"], dtype=float))
