"""Figures of the paper (Malekzadeh et al. 2014, Figs. 1 and 4-6) and an animation.

Every ``plot_*`` function returns a :class:`matplotlib.figure.Figure` drawn
on the non-interactive Agg backend; the caller saves and closes it
(:func:`octoskill.report.write_report` does both). Lengths are shown in
millimetres, angles in degrees.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ._files import replacing

__all__ = [
    "METHOD_LABELS",
    "animate",
    "figure_dpi",
    "interactive_view",
    "plot_arm_poses",
    "plot_errors",
    "plot_module_parameters",
    "plot_primitives",
    "plot_robot_surfaces",
    "plot_smoothing",
    "plot_surfaces",
    "plot_tips",
    "plot_workspace",
]

#: Highest resolution of the PNG figures (``octoskill demo`` and ``octoskill plot``).
DPI = 110
#: Width in pixels of the report's column, the widest a figure is ever shown:
#: wider figures are drawn at this width (:func:`figure_dpi`), not finer.
SHOWN_WIDTH = 1160
#: Display names of the refinement methods.
METHOD_LABELS = {"rwr": "RWR", "power": "PoWER", "cmaes": "CMA-ES"}
#: Colours of the refinement methods.
METHOD_COLOURS = {"rwr": "tab:blue", "power": "tab:orange", "cmaes": "tab:green"}
#: Line styles too, so that methods whose curves coincide (neither finding
#: anything better than a close start) all stay visible.
METHOD_LINESTYLES = {"rwr": "-", "power": "--", "cmaes": "-."}
#: Colours of the robot's modules, base to tip (the paper's green and red).
MODULE_COLOURS = ("tab:green", "tab:red", "tab:purple", "tab:orange", "tab:brown", "tab:pink")

_SURFACES = ((r"$\theta_z$", "deg"), (r"$\theta_y$", "deg"), (r"$\theta_x$", "deg"),
             (r"$\Delta L$", "mm"))
_MM = 1e3


def figure_dpi(fig: Figure) -> float:
    """Resolution at which ``fig`` is as wide as it is shown, at most :data:`DPI`.

    The report shows every figure at most :data:`SHOWN_WIDTH` pixels wide;
    drawing a 16-inch figure at 110 dpi (1,760 pixels) only for the browser
    to shrink it costs twice the pixels and makes the text no sharper.
    """
    return float(min(DPI, SHOWN_WIDTH / fig.get_figwidth()))


def _module_colour(m: int, n_modules: int):
    """Module m's colour: the palette, or for more modules than it holds, viridis from base to tip."""
    if n_modules <= len(MODULE_COLOURS):
        return MODULE_COLOURS[m]
    return matplotlib.colormaps["viridis"](m / (n_modules - 1))


def _surface_values(x: np.ndarray) -> list[np.ndarray]:
    """[th_z, th_y, th_x] in degrees and dL in mm from x (n_t, n_links, 4)."""
    x = np.asarray(x, dtype=float)
    return [np.degrees(x[..., 0]), np.degrees(x[..., 1]), np.degrees(x[..., 2]), _MM * x[..., 3]]


def _nearest(grid: np.ndarray, value: float) -> int:
    return int(np.argmin(np.abs(np.asarray(grid) - value)))


def _equal_box(points, *, floor: float = 0.2, pad: float = 0.06):
    """Centre and side lengths of an equal-scale box around ``points`` (any shape (..., 3)).

    A flat dimension is widened to ``floor`` of the largest range so a planar
    motion does not collapse the box to a sheet.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    lo, hi = p.min(axis=0), p.max(axis=0)
    span = hi - lo
    big = max(float(span.max()), 1e-9)
    return (lo + hi) / 2, np.maximum(span, floor * big) * (1 + 2 * pad)


def _set_equal_3d(ax, points, *, floor: float = 0.2, pad: float = 0.06):
    """Equal scale on all three axes around ``points``: limits and box aspect
    agree, so one millimetre is as long along every axis."""
    mid, span = _equal_box(points, floor=floor, pad=pad)
    ax.set_xlim(mid[0] - span[0] / 2, mid[0] + span[0] / 2)
    ax.set_ylim(mid[1] - span[1] / 2, mid[1] + span[1] / 2)
    ax.set_zlim(mid[2] - span[2] / 2, mid[2] + span[2] / 2)
    ax.set_box_aspect(tuple(span / span.max()))


def _label_3d(ax, unit: str = "mm", nbins: int = 5):
    from matplotlib.ticker import MaxNLocator

    ax.set_xlabel(f"x ({unit})", labelpad=2)
    ax.set_ylabel(f"y ({unit})", labelpad=2)
    ax.set_zlabel(f"z ({unit})", labelpad=2)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(nbins))
    ax.tick_params(labelsize=7, pad=0)


def _plane_view(points, tilt: float = 30.0):
    """(elev, azim) in degrees looking roughly at the plane of a motion, ``tilt`` off its normal.

    A reach happens mostly in one plane; seen edge-on it is unreadable, seen
    exactly face-on it loses depth.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    _, _, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
    n = vt[2]
    if n[2] < -1e-6 or (abs(n[2]) <= 1e-6 and n[0] + n[1] < 0):
        n = -n  # look from above
    elev = float(np.clip(np.degrees(np.arcsin(min(n[2], 1.0))), 12.0, 70.0))
    azim = float(np.degrees(np.arctan2(n[1], n[0]))) + tilt
    return elev, azim


def _surface_axes(ax, sym: str, unit: str, *, elev: float):
    """Labels, ticks and view of a 3-D surface over (s, t)."""
    ax.set_xlabel("s (arm index)", labelpad=-4, fontsize=8)
    ax.set_ylabel("t (time)", labelpad=-4, fontsize=8)
    ax.set_zlabel(f"{sym} ({unit})", labelpad=0, fontsize=9)
    ax.set_xticks([0, 0.5, 1])
    ax.set_yticks([0, 0.5, 1])
    ax.zaxis.set_major_locator(plt.MaxNLocator(5))
    ax.tick_params(labelsize=7, pad=-2)
    ax.view_init(elev=elev, azim=-125)


def _ts_grid(n_t: int, n_links: int):
    s = np.linspace(0.0, 1.0, n_links)
    t = np.linspace(0.0, 1.0, n_t)
    return np.meshgrid(s, t)  # S, T of shape (n_t, n_links)


# ---------------------------------------------------------------------------
# Figs. 1 and 4: the link surfaces and the arm poses


def plot_surfaces(chains: dict, title: str = "Link-chain surfaces x = [θz, θy, θx, ΔL] over (s, t)",
                  *, time_slices=(0.0, 0.5, 1.0)) -> Figure:
    """The four surfaces th_z, th_y, th_x (deg) and dL (mm) over (s, t), one row per chain.

    Parameters
    ----------
    chains : dict of str -> LinkChain
        E.g. ``{"demonstration": chain, "reproduction": rep}``; rows in this order.
    title : str
        Figure title.
    time_slices : sequence of float
        Normalised times drawn as black lines (static poses of the arm).
    """
    chains = dict(chains)
    if not chains:
        raise ValueError("chains must hold at least one LinkChain")
    rows = len(chains)
    fig = plt.figure(figsize=(12.5, 3.3 * rows + 1.1))
    values = {name: _surface_values(c.x) for name, c in chains.items()}
    # one colour scale per quantity, shared by all rows, so rows compare by colour
    limits = []
    for q in range(4):
        vals = np.concatenate([values[n][q].ravel() for n in chains])
        limits.append((float(np.nanmin(vals)), float(np.nanmax(vals))))
    # the panels fill the figure above one colour bar per quantity, under its column
    top = 1 - 0.75 / fig.get_figheight()
    bottom = 0.75 / fig.get_figheight()
    height = (top - bottom) / rows
    for r, (name, chain) in enumerate(chains.items()):
        S, T = _ts_grid(chain.n_t, chain.n_links)
        for q, (sym, unit) in enumerate(_SURFACES):
            ax = fig.add_axes((0.03 + 0.245 * q, top - (r + 1) * height, 0.225, height),
                              projection="3d")
            Z = values[name][q]
            vmin, vmax = limits[q]
            surf = ax.plot_surface(S, T, Z, cmap="viridis", vmin=vmin, vmax=vmax, linewidth=0,
                                   antialiased=True, rstride=1, cstride=1, alpha=0.9)
            for ts in time_slices:
                i = _nearest(chain.t, ts)
                ax.plot(S[i], T[i], Z[i], color="k", lw=1.6, zorder=10)
            _surface_axes(ax, sym, unit, elev=28)
            ax.set_title(f"{name}: {sym}", fontsize=10, pad=0)
            pad = 0.02 * (vmax - vmin) or 1e-9
            ax.set_zlim(vmin - pad, vmax + pad)  # same scale in every row
            if r == rows - 1:
                cax = fig.add_axes((0.07 + 0.245 * q, 0.42 / fig.get_figheight(), 0.15,
                                    0.12 / fig.get_figheight()))
                cb = fig.colorbar(surf, cax=cax, orientation="horizontal")
                cb.set_label(f"{sym} ({unit})", fontsize=8, labelpad=1)
                cb.ax.tick_params(labelsize=7)
    slices = ", ".join(f"{ts:g}" for ts in time_slices)
    fig.suptitle(f"{title}\nblack lines: poses at t = {slices}", fontsize=12)
    return fig


def plot_arm_poses(chain, times=(0.0, 0.5, 1.0), frames_every: int = 8, *,
                   title: str = "Arm poses and link frames") -> Figure:
    """3-D arm poses at several instants with link frames (x red, y green, z blue).

    Parameters
    ----------
    chain : LinkChain
    times : sequence of float
        Normalised times of the poses.
    frames_every : int
        Draw the frame of every ``frames_every``-th link (and the last one).
    """
    points, frames = chain.positions(return_frames=True)
    points = points * _MM
    t = chain.t
    fig = plt.figure(figsize=(7.5, 7))
    ax = fig.add_subplot(projection="3d")
    cmap = plt.get_cmap("copper")
    n = len(times)
    length = 0.07 * chain.arm_length * _MM
    handles = []
    links = sorted(set(range(0, chain.n_links, max(1, int(frames_every)))) | {chain.n_links - 1})
    for k, ts in enumerate(times):
        i = _nearest(t, ts)
        colour = cmap(0.15 + 0.7 * k / max(n - 1, 1))
        p = points[i]
        (h,) = ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, lw=3,
                       label=f"arm at t = {t[i]:.2f}")
        handles.append(h)
        for j in links:
            origin = 0.5 * (p[j] + p[j + 1])  # link centre
            for a, c in enumerate(("r", "g", "b")):
                d = frames[i, j, :, a] * length
                ax.plot(*[[origin[q], origin[q] + d[q]] for q in range(3)], color=c, lw=1.3)
    tips = points[:, -1]
    handles.append(ax.scatter(tips[:, 0], tips[:, 1], tips[:, 2], s=9, color="tab:blue",
                              depthshade=False, label="tip trajectory"))
    handles += [Line2D([], [], color=c, lw=1.3, label=f"link frame {a}")
                for a, c in zip("xyz", "rgb")]
    ax.scatter([0], [0], [0], color="k", marker="s", s=30)
    _set_equal_3d(ax, np.concatenate([points.reshape(-1, 3), np.zeros((1, 3))]))
    _label_3d(ax)
    ax.view_init(*_plane_view(points))
    ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.9)
    ax.set_title(f"{title}\n(frames every {frames_every} links; base at the origin, black square)",
                 fontsize=11)
    fig.subplots_adjust(left=0.0, right=0.95, bottom=0.03, top=0.9)
    return fig


# ---------------------------------------------------------------------------
# Fig. 5 (right): octopus vs robot surfaces, and the module parameters


def plot_robot_surfaces(transfer, *, title: str = "Octopus link surfaces (grey) and the "
                        "robot's piecewise-constant modules") -> Figure:
    """Octopus surfaces (light grey) and robot link surfaces, one colour per module.

    Parameters
    ----------
    transfer : Transfer
        Uses ``transfer.octopus.x`` and ``transfer.link_surfaces`` (n_t, n_links, 4).
    """
    from .extraction import module_of_link

    octo = _surface_values(transfer.octopus.x)
    robot = _surface_values(transfer.link_surfaces)
    n_t, n_links = transfer.link_surfaces.shape[:2]
    S_o, T_o = _ts_grid(*transfer.octopus.x.shape[:2])
    S_r, T_r = _ts_grid(n_t, n_links)
    n_mod = transfer.robot.n_modules
    mod = module_of_link(n_links, n_mod)
    fig = plt.figure(figsize=(12.5, 4.0))
    n_col = 6  # legend columns: a robot of many modules takes more rows, and the axes make room
    lift = 0.06 * (-(-(n_mod + 1) // n_col) - 1)
    for q, (sym, unit) in enumerate(_SURFACES):
        ax = fig.add_axes((0.03 + 0.245 * q, 0.1 + lift, 0.225, 0.76 - lift), projection="3d")
        ax.plot_surface(S_o, T_o, octo[q], color="0.75", alpha=0.45, linewidth=0, shade=False)
        ax.plot_wireframe(S_o, T_o, octo[q], color="0.55", linewidth=0.3, rstride=7, cstride=7)
        for m in range(n_mod):
            idx = np.flatnonzero(mod == m)
            ax.plot_surface(S_r[:, idx], T_r[:, idx], robot[q][:, idx], color=_module_colour(m, n_mod),
                            alpha=0.75, linewidth=0, shade=True)
        _surface_axes(ax, sym, unit, elev=26)
        ax.set_title(sym, fontsize=11, pad=0)
    handles = [matplotlib.patches.Patch(color="0.7", label="octopus (robot scale)")]
    handles += [matplotlib.patches.Patch(color=_module_colour(m, n_mod), label=f"robot module {m + 1}")
                for m in range(n_mod)]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), n_col), fontsize=9, frameon=False)
    fig.suptitle(title, fontsize=12)
    return fig


def plot_module_parameters(transfer, refined_policy=None, *,
                           title: str = "Module parameters over time") -> Figure:
    """alpha, beta (deg) and L (mm) per module over t, with the robot's limits dashed.

    Solid: the parameters extracted from the octopus (``transfer.params``,
    skipped if ``None``); dotted: the transferred DS-GMR policy rolled out
    (``transfer.problem.motion(transfer.problem.policy0)``); dash-dot: a
    refined policy, if given.
    """
    robot = transfer.robot
    params = getattr(transfer, "params", None)
    rolled = _motion(transfer, transfer.problem.policy0)
    refined = None if refined_policy is None else _motion(transfer, refined_policy)
    shape = np.shape(params if params is not None else rolled)
    t = np.linspace(0.0, 1.0, shape[0])
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharex=True)
    conv = (np.degrees, np.degrees, lambda v: _MM * v)
    labels = (r"bending direction $\alpha$ (deg)", r"bending angle $\beta$ (deg)",
              "module length L (mm)")
    sources = [(name, np.asarray(v), style) for name, v, style in
               (("extracted", params, dict(lw=2)), ("DS-GMR policy", rolled, dict(lw=1.3, ls=":")),
                ("refined policy", refined, dict(lw=1.3, ls="-."))) if v is not None]
    for k, ax in enumerate(axes):
        for m in range(shape[1]):
            for _, v, style in sources:
                ax.plot(t, conv[k](v[:, m, k]), color=_module_colour(m, shape[1]), **style)
        ax.set_xlabel("t (normalised time)")
        ax.set_ylabel(labels[k])
        ax.grid(alpha=0.3)
    l0 = robot.module_length
    axes[1].axhline(np.degrees(robot.max_bending), color="k", ls="--", lw=1,
                    label=rf"limit $\beta \leq$ {np.degrees(robot.max_bending):.0f}°")
    axes[1].axhline(0.0, color="k", ls="--", lw=1)
    axes[2].axhline(_MM * l0, color="k", ls="--", lw=1, label=f"limits {_MM * l0:.0f} mm ≤ L")
    axes[2].axhline(_MM * robot.max_stretch * l0, color="k", ls="--", lw=1,
                    label=f"L ≤ {robot.max_stretch:g} L0 = {_MM * robot.max_stretch * l0:.0f} mm")
    axes[0].set_title(r"$\alpha$ (undefined where $\beta \approx 0$)", fontsize=10)
    axes[1].set_title(r"$\beta$", fontsize=10)
    axes[2].set_title("L", fontsize=10)
    # The legend: a colour per module, a line style per source, then the limits.
    handles = [Line2D([], [], color=_module_colour(m, shape[1]), lw=2, label=f"module {m + 1}")
               for m in range(shape[1])]
    handles += [Line2D([], [], color="0.3", label=name, **style) for name, _, style in sources]
    handles += [h for ax in axes[1:] for h in ax.get_legend_handles_labels()[0]]
    n_col = 6
    fig.legend(handles=handles, loc="lower center", ncol=min(n_col, len(handles)), fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=12)
    n_rows = -(-len(handles) // n_col)
    fig.subplots_adjust(left=0.06, right=0.99, top=0.86, bottom=0.17 + 0.055 * n_rows, wspace=0.3)
    return fig


def _motion(transfer, policy):
    problem = getattr(transfer, "problem", None)
    if problem is None or policy is None:
        return None
    return np.asarray(problem.motion(policy))


# ---------------------------------------------------------------------------
# Fig. 6 (a-g): arms and tips; Fig. 6 (h): the refinement errors


def _octopus_points(transfer) -> np.ndarray:
    """Octopus arm points in the robot base frame, (n_t, n_links + 1, 3), metres."""
    return transfer.octopus.base_positions()


def _draw_robot(ax, backbone, per_module, n_modules, *, lw=3.0, alpha=1.0, ls="-"):
    artists = []
    for m in range(n_modules):
        seg = backbone[m * per_module:(m + 1) * per_module + 1] * _MM
        artists += ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=_module_colour(m, n_modules), lw=lw,
                           alpha=alpha, ls=ls, solid_capstyle="round")
    return artists


def plot_tips(transfer, refined_policy=None, *, instants=(0.2, 0.5, 1.0), per_module: int = 20,
              title: str | None = None) -> Figure:
    """Octopus arm and robot at t = 0.2, 0.5, 1 with their tips and tip trajectories.

    Octopus: grey arm, blue tip and blue tip trajectory. Robot before
    refinement (the transferred policy): modules in colour, dashed, red tip
    and red trajectory. Refined robot (if ``refined_policy``): modules in
    colour, solid, black tip and black trajectory. The arms are drawn at
    the frame nearest each instant; at an evaluation time of the problem
    the tip errors in the titles are the rollout's there (those the tip
    error E averages), elsewhere the frame's.
    """
    robot = transfer.robot
    octo = _octopus_points(transfer)
    n_t = octo.shape[0]
    t = np.linspace(0.0, 1.0, n_t)
    octo_tips = np.asarray(transfer.octopus_tips)
    p0 = _motion(transfer, transfer.problem.policy0)
    p1 = _motion(transfer, refined_policy)
    tips0 = robot.tip(p0)
    tips1 = None if p1 is None else robot.tip(p1)
    bb0 = robot.backbone(p0, per_module)
    bb1 = None if p1 is None else robot.backbone(p1, per_module)
    everything = [octo.reshape(-1, 3), bb0.reshape(-1, 3), np.zeros((1, 3))]
    if p1 is not None:
        everything.append(bb1.reshape(-1, 3))
    everything = np.concatenate(everything) * _MM
    view = _plane_view(octo)
    problem = transfer.problem
    eval_times = np.asarray(problem.eval_times)
    exact = [np.linalg.norm(problem.rollouts(p)["tips"][0] - problem.targets, axis=1)
             for p in (problem.policy0, refined_policy) if p is not None]
    fig = plt.figure(figsize=(4.4 * len(instants), 6.6))
    for k, ts in enumerate(instants):
        i = _nearest(t, ts)
        ax = fig.add_subplot(1, len(instants), k + 1, projection="3d")
        a = octo[i] * _MM
        ax.plot(a[:, 0], a[:, 1], a[:, 2], color="0.45", lw=4, alpha=0.6)
        ax.scatter(*(octo_tips * _MM).T, s=6, color="tab:blue", alpha=0.5, depthshade=False)
        ax.scatter(*(tips0 * _MM).T, s=6, color="tab:red", alpha=0.5, depthshade=False)
        _draw_robot(ax, bb0[i], per_module, robot.n_modules, lw=2.5,
                    alpha=0.6 if p1 is not None else 1.0, ls="--" if p1 is not None else "-")
        ax.scatter(*(octo_tips[i] * _MM), s=70, color="tab:blue", edgecolor="k", zorder=20,
                   depthshade=False)
        ax.scatter(*(tips0[i] * _MM), s=70, color="tab:red", edgecolor="k", zorder=20,
                   depthshade=False)
        err = [np.linalg.norm(tips0[i] - octo_tips[i])]
        if p1 is not None:
            ax.scatter(*(tips1 * _MM).T, s=6, color="k", alpha=0.6, depthshade=False)
            _draw_robot(ax, bb1[i], per_module, robot.n_modules, lw=3.5)
            ax.scatter(*(tips1[i] * _MM), s=70, color="k", edgecolor="w", zorder=21,
                       depthshade=False)
            err.append(np.linalg.norm(tips1[i] - octo_tips[i]))
        _set_equal_3d(ax, everything)
        _label_3d(ax, nbins=4)
        ax.view_init(*view)
        at = np.flatnonzero(np.isclose(eval_times, ts))
        when = f"t = {t[i]:.2f}"
        if at.size:  # the rollout's own tips at the evaluation time, not the frame's
            err = [e[at[0]] for e in exact]
            if f"{t[i]:.2f}" != f"{ts:.2f}":
                when = f"t = {ts:.2f} (arms drawn at t = {t[i]:.2f})"
        e = f"tip error: initial {_MM * err[0]:.2f} mm"
        if len(err) > 1:
            e += f", refined {_MM * err[1]:.2f} mm"
        ax.set_title(f"{when}\n{e}", fontsize=10)
    handles = [Line2D([], [], color="0.45", lw=4, alpha=0.6, label="octopus arm"),
               Line2D([], [], color="tab:blue", marker="o", ls="", label="octopus tip"),
               Line2D([], [], color="tab:red", marker="o", ls="",
                      label="robot tip, before refinement")]
    if p1 is not None:
        handles.append(Line2D([], [], color="k", marker="o", ls="",
                              label="robot tip, after refinement"))
    for m in range(robot.n_modules):
        handles.append(Line2D([], [], color=_module_colour(m, robot.n_modules), lw=3, label=f"robot module {m + 1}"))
    if p1 is not None:
        handles.append(Line2D([], [], color="0.3", lw=2, ls="--",
                              label="dashed: before refinement"))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 4), fontsize=9,
               frameon=False)
    if title is None:
        title = ("Octopus arm vs STIFF-FLOP robot (robot base frame); "
                 "small dots: whole tip trajectories")
    fig.suptitle(title, fontsize=12)
    n_rows = -(-len(handles) // 4)  # a robot of many modules makes a taller legend
    fig.subplots_adjust(left=0.0, right=0.97, top=0.88, bottom=0.17 + 0.045 * max(0, n_rows - 2), wspace=0.0)
    return fig


def plot_errors(experiment, floor_pct: float | None = None, *,
                title: str = "Self-refinement: tip error per iteration") -> Figure:
    """Tip error (% of arm length) per iteration, mean and ±1 std band per method.

    ``floor_pct``: the least error any policy reaches (:attr:`Transfer.reach_floor_pct
    <octoskill.robot_transfer.Transfer.reach_floor_pct>`), drawn as a dashed line where the
    targets are beyond the robot's reach (above 0), so that a method ending on it is seen to
    have reached what the robot can.
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    lows, highs = [], []
    if floor_pct is not None and floor_pct > 0:
        ax.axhline(floor_pct, color="0.35", ls="--", lw=1,
                   label=f"beyond the robot's reach: no policy below {floor_pct:.3g} %")
        lows.append(floor_pct)
        highs.append(floor_pct)
    n_runs = 0
    for m in experiment.runs:
        e = np.asarray(experiment.errors(m), dtype=float)
        if e.size == 0:
            continue
        n_runs = max(n_runs, e.shape[0])
        mean, std = experiment.mean_std(m)
        it = np.arange(e.shape[1])
        c = METHOD_COLOURS.get(m)
        lab = (f"{METHOD_LABELS.get(m, m)}: {mean[-1]:.3g} ± {std[-1]:.2g} % "
               f"(from {mean[0]:.3g} %)")
        (line,) = ax.plot(it, mean, color=c, ls=METHOD_LINESTYLES.get(m, "-"), lw=2, label=lab)
        lo = mean - std
        positive = e[e > 0]
        floor = float(positive.min()) / 2 if positive.size else 1e-6
        ax.fill_between(it, np.maximum(lo, floor), mean + std, color=line.get_color(), alpha=0.2)
        lows.append(max(float(e.min()), floor))
        highs.append(float((mean + std).max()))
    if lows and min(lows) > 0 and max(highs) / min(lows) > 100:
        ax.set_yscale("log")
    elif highs:
        ax.set_ylim(0, 1.1 * max(highs))  # room above the curves, which may all lie near the top
    else:
        ax.set_ylim(bottom=0)
    ax.set_xlabel("iteration (0 = after the initial rollouts)")
    ax.set_ylabel("tip error E (% of arm length)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(title=f"final mean ± std over {n_runs} runs", fontsize=9, title_fontsize=9)
    ax.set_title(title, fontsize=12)
    # What each method is told of a rollout, where methods are compared: not as equals.
    others = [METHOD_LABELS.get(m, m) for m in experiment.runs if m != "rwr"]
    if "rwr" in experiment.runs and others:
        fig.text(0.5, 0.01, "RWR sees the robot's tips of every rollout and the goals; "
                 f"{' and '.join(others)} see only its reward", ha="center", va="bottom", fontsize=8,
                 color="0.3")
        fig.tight_layout(rect=(0, 0.04, 1, 1))
    else:
        fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------
# Preprocessing


def plot_smoothing(demo, arm, *, instants=(0.0, 0.33, 0.67, 1.0)) -> Figure:
    """Raw tracked points vs the smoothed surface at a few instants.

    Left: 3-D; right: the same projected on the plane of the motion (the two
    principal directions of the smoothed arm). Raw frames are translated so
    that their first point is at the origin (and rescaled like the arm).
    """
    times = np.asarray(demo.times, dtype=float)
    tn = (times - times[0]) / max(times[-1] - times[0], 1e-12)
    scale = float(getattr(arm, "scale", 1.0) or 1.0)
    pos = np.asarray(arm.positions)
    flat = pos.reshape(-1, 3)
    centre = flat.mean(axis=0)
    _, _, vt = np.linalg.svd(flat - centre, full_matrices=False)
    plane = vt[:2]
    fig = plt.figure(figsize=(13, 6))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    cmap = plt.get_cmap("plasma")
    allpts = [flat]
    for k, ts in enumerate(instants):
        c = cmap(0.1 + 0.75 * k / max(len(instants) - 1, 1))
        f = _nearest(tn, ts)
        raw = np.asarray(demo.frames[f], dtype=float)
        raw = raw[np.isfinite(raw).all(axis=1)]
        raw = (raw - raw[0]) * scale
        allpts.append(raw)
        i = _nearest(arm.t, ts)
        sm = pos[i]
        ax3.scatter(*(raw * _MM).T, s=5, color=c, alpha=0.55, depthshade=False)
        ax3.plot(*(sm * _MM).T, color=c, lw=2.2)
        r2, s2 = raw @ plane.T * _MM, sm @ plane.T * _MM
        ax2.scatter(r2[:, 0], r2[:, 1], s=6, color=c, alpha=0.55)
        ax2.plot(s2[:, 0], s2[:, 1], color=c, lw=2.2,
                 label=f"t = {arm.t[i]:.2f} ({times[f] - times[0]:.2f} s): {len(raw)} points")
    _set_equal_3d(ax3, np.concatenate(allpts) * _MM)
    _label_3d(ax3)
    ax3.view_init(*_plane_view(flat))
    ax3.set_title("3-D (dots: tracked points; lines: smoothed surface)", fontsize=10)
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_xlabel("first principal direction (mm)")
    ax2.set_ylabel("second principal direction (mm)")
    ax2.grid(alpha=0.3)
    handles = ax2.get_legend_handles_labels()[0]
    handles += [Line2D([], [], color="0.3", marker="o", ls="", ms=3, label="tracked points"),
                Line2D([], [], color="0.3", lw=2.2, label="smoothed surface")]
    ax2.legend(handles=handles, fontsize=8, loc="best")
    ax2.set_title("projected on the plane of the motion", fontsize=10)
    degree = getattr(arm, "degree", None)
    basis = getattr(arm, "basis", None)
    base = getattr(arm, "base", None)
    fit = (f"{'cubic B-splines' if degree == 3 else f'degree {degree} B-splines'}" if basis == "bspline"
           else f"degree {degree}" if degree else "fit")
    if base:
        fit += f", {base} base"
    fig.suptitle(f"Smoothing ({fit}): residual RMS {arm.residual_rms_pct:.2f} %, "
                 f"max {arm.residual_max_pct:.2f} % of arm length "
                 f"({_MM * arm.arm_length:.0f} mm)", fontsize=12)
    fig.subplots_adjust(left=0.0, right=0.98, top=0.9, bottom=0.08, wspace=0.1)
    return fig


# ---------------------------------------------------------------------------
# Animation


def animate(transfer, path, refined_policy=None, fps: int = 15, *, max_frames: int = 25,
            dpi: int = 80, per_module: int = 12) -> Path:
    """Animated GIF of the octopus arm (left) and the robot (right) over the motion.

    The robot shown is the refined policy if given, else the transferred
    (initial) policy; the octopus tip trajectory is drawn in blue on both
    panels. At most ``max_frames`` frames (evenly spaced time steps) with
    fixed axis limits. Written atomically. Returns the path.

    Only the moving lines are drawn frame by frame, over one rendering of the
    axes (panes, ticks, labels do not move: the view is fixed), and every
    frame shares one palette, so that the GIF stores only what changed from
    the frame before.
    """
    from PIL import Image

    path = Path(path)
    robot = transfer.robot
    octo = _octopus_points(transfer) * _MM
    n_t = octo.shape[0]
    t = np.linspace(0.0, 1.0, n_t)
    policy = transfer.problem.policy0 if refined_policy is None else refined_policy
    params = _motion(transfer, policy)
    bb = robot.backbone(params, per_module) * _MM
    tips = robot.tip(params) * _MM
    octo_tips = np.asarray(transfer.octopus_tips) * _MM
    idx = np.unique(np.linspace(0, n_t - 1, min(max_frames, n_t)).round().astype(int))
    limits_pts = np.concatenate([octo.reshape(-1, 3), bb.reshape(-1, 3), np.zeros((1, 3))])

    view = _plane_view(octo)
    fig = plt.figure(figsize=(9.5, 5.2), dpi=dpi)
    try:
        axes = [fig.add_subplot(1, 2, k + 1, projection="3d") for k in range(2)]
        names = ["octopus arm (robot scale)",
                 "STIFF-FLOP robot, " + ("refined" if refined_policy is not None else "initial")
                 + " policy"]
        for ax, name in zip(axes, names):
            _set_equal_3d(ax, limits_pts)
            _label_3d(ax, nbins=4)
            ax.view_init(*view)
            ax.set_title(name, fontsize=10)
            ax.plot(*octo_tips.T, ls="", marker=".", ms=2, color="tab:blue", alpha=0.5)
        robot_colour = "k" if refined_policy is not None else "tab:red"
        # animated: left out of the full draw below, drawn on its copy frame by frame
        (arm_line,) = axes[0].plot([], [], [], color="0.4", lw=4, animated=True)
        (arm_tip,) = axes[0].plot([], [], [], "o", color="tab:blue", ms=7, animated=True)
        (ghost,) = axes[1].plot([], [], [], color="0.6", lw=3, alpha=0.35, animated=True)
        mods = [axes[1].plot([], [], [], color=_module_colour(m, robot.n_modules), lw=4, animated=True)[0]
                for m in range(robot.n_modules)]
        (rob_trail,) = axes[1].plot([], [], [], ls="", marker=".", ms=3, color=robot_colour,
                                    animated=True)
        (rob_tip,) = axes[1].plot([], [], [], "o", color=robot_colour, ms=7, animated=True)
        label = fig.suptitle("", fontsize=11)
        label.set_animated(True)
        fig.subplots_adjust(left=0.02, right=0.92, top=0.86, bottom=0.12, wspace=0.15)
        moving = [(axes[0], arm_line), (axes[0], arm_tip), (axes[1], ghost),
                  *[(axes[1], line) for line in mods], (axes[1], rob_trail), (axes[1], rob_tip),
                  (fig, label)]

        def put(line, pts):
            pts = np.atleast_2d(pts)
            line.set_data(pts[:, 0], pts[:, 1])
            line.set_3d_properties(pts[:, 2])

        def update(i):
            put(arm_line, octo[i])
            put(arm_tip, octo[i, -1])
            put(ghost, octo[i])
            for m, line in enumerate(mods):
                put(line, bb[i, m * per_module:(m + 1) * per_module + 1])
            put(rob_trail, tips[:i + 1])
            put(rob_tip, tips[i])
            err = np.linalg.norm(tips[i] - octo_tips[i])
            label.set_text(f"t = {t[i]:.2f}  (tip error {err:.1f} mm;"
                           " blue dots: octopus tip trajectory)")

        canvas = fig.canvas
        canvas.draw()  # everything that does not move, and each 3-D axes' projection
        background = canvas.copy_from_bbox(fig.bbox)
        width, height = canvas.get_width_height()
        frames = []
        for i in idx:
            update(int(i))
            canvas.restore_region(background)
            for owner, artist in moving:
                owner.draw_artist(artist)
            frames.append(Image.frombuffer("RGBA", (width, height), bytes(canvas.buffer_rgba()),
                                           "raw", "RGBA", 0, 1).convert("RGB"))
    finally:
        plt.close(fig)
    # One palette for all frames, from the first, middle and last (every colour
    # that ever shows), without dithering: unchanged pixels keep their index.
    sample = Image.new("RGB", (width, 3 * height))
    for k, frame in enumerate((frames[0], frames[len(frames) // 2], frames[-1])):
        sample.paste(frame, (0, k * height))
    palette = sample.quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    indexed = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    with replacing(path) as tmp:
        indexed[0].save(tmp, format="GIF", save_all=True, append_images=indexed[1:],
                        duration=round(1000 / fps), loop=0, disposal=1)
    return path


def interactive_view(transfer, refined_policy=None, *, per_module: int = 12,
                     max_frames: int = 50) -> dict:
    """A plotly figure (as a plain dict) of the octopus arm and the robot over time.

    The octopus arm (grey) and the robot before refinement (dashed) and, if
    ``refined_policy`` is given, after it (solid), each module in its colour
    of the other figures, with the tips and their whole trajectories (octopus
    blue, robot before red, after black) in the robot's base frame, in mm. A
    slider and a play button move through ``max_frames`` evenly spaced time
    steps; the scene turns with the mouse; legend entries hide what they name.

    Parameters
    ----------
    transfer : Transfer
    refined_policy : ndarray of shape (n_policy,), optional
        A refined policy of ``transfer.problem`` (e.g. the best RWR run's).
    per_module : int
        Backbone points per module.
    max_frames : int
        Most time steps in the animation.

    Returns
    -------
    dict
        ``{"data": [...], "layout": {...}, "frames": [...]}``, for
        ``plotly.io.to_html`` or ``plotly.graph_objects.Figure``; plain lists,
        so building it needs no plotly.
    """
    from matplotlib.colors import to_hex

    robot = transfer.robot
    n_mod = robot.n_modules
    octo = _octopus_points(transfer) * _MM
    n_t = octo.shape[0]
    t = np.linspace(0.0, 1.0, n_t)
    octo_tips = np.asarray(transfer.octopus_tips) * _MM
    robots = [("before refinement", _motion(transfer, transfer.problem.policy0), "dash", 4,
               "#d62728")]
    if refined_policy is not None:
        robots.append(("after refinement", _motion(transfer, refined_policy), "solid", 7, "#000000"))
    robots = [(name, robot.backbone(p, per_module) * _MM, robot.tip(p) * _MM, dash, width, tip)
              for name, p, dash, width, tip in robots]
    idx = np.unique(np.linspace(0, n_t - 1, min(max_frames, n_t)).round().astype(int))

    def xyz(points):  # 0.01 mm is finer than anything shown, and keeps the page small
        p = np.round(np.asarray(points, dtype=float).reshape(-1, 3), 2)
        return {"x": p[:, 0].tolist(), "y": p[:, 1].tolist(), "z": p[:, 2].tolist()}

    def line(points, name, colour, width, dash="solid", group=None, opacity=1.0):
        return {"type": "scatter3d", "mode": "lines", "name": name, **xyz(points),
                "line": {"color": colour, "width": width, "dash": dash}, "opacity": opacity,
                "legendgroup": group or name, "hoverinfo": "name"}

    def dot(point, name, colour, group, size=7):
        return {"type": "scatter3d", "mode": "markers", "name": name, **xyz(point),
                "marker": {"color": colour, "size": size, "line": {"color": "#ffffff", "width": 1}},
                "legendgroup": group, "showlegend": False, "hoverinfo": "name"}

    static = [{"type": "scatter3d", "mode": "markers", "name": "octopus tip trajectory",
               **xyz(octo_tips), "marker": {"color": "#1f77b4", "size": 2.5},
               "legendgroup": "octopus", "hoverinfo": "name"}]
    for name, _, tips, _, _, tip in robots:
        static.append({"type": "scatter3d", "mode": "markers", "name": f"robot tip trajectory, {name}",
                       **xyz(tips), "marker": {"color": tip, "size": 2.5}, "legendgroup": name,
                       "hoverinfo": "name"})
    static.append({"type": "scatter3d", "mode": "markers", "name": "robot base", **xyz([0, 0, 0]),
                   "marker": {"color": "#000000", "size": 5, "symbol": "square"},
                   "showlegend": False, "hoverinfo": "name"})

    def moving(i):
        # the octopus arm see-through: the robot follows it closely, often inside it
        traces = [line(octo[i], "octopus arm", "#8c8c8c", 12, group="octopus", opacity=0.45),
                  dot(octo_tips[i], "octopus tip", "#1f77b4", "octopus")]
        for name, bb, tips, dash, width, tip in robots:
            for m in range(n_mod):
                traces.append(line(bb[i, m * per_module:(m + 1) * per_module + 1],
                                   f"robot module {m + 1}, {name}", to_hex(_module_colour(m, n_mod)),
                                   width, dash, group=name))
            traces.append(dot(tips[i], f"robot tip, {name}", tip, name))
        return traces

    first = moving(int(idx[0]))
    dynamic = list(range(len(static), len(static) + len(first)))
    frames = [{"name": f"{t[i]:.2f}", "traces": dynamic, "data": moving(int(i))} for i in idx]
    step = {"mode": "immediate", "frame": {"duration": 0, "redraw": True}, "transition": {"duration": 0}}
    limits = np.concatenate([octo.reshape(-1, 3), *[r[1].reshape(-1, 3) for r in robots],
                             np.zeros((1, 3))])
    mid, span = _equal_box(limits, floor=0.25, pad=0.05)
    ratio = span / span.max()
    elev, azim = np.radians(_plane_view(octo))
    eye = 1.45 * np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    axis = {"showbackground": True, "backgroundcolor": "#f4f4f4", "gridcolor": "#d0d0d0"}
    scene = {"aspectmode": "manual", "aspectratio": dict(zip("xyz", ratio.round(3).tolist())),
             "camera": {"eye": dict(zip("xyz", eye.round(3).tolist())), "up": {"x": 0, "y": 0, "z": 1}}}
    for k, name in enumerate("xyz"):
        scene[f"{name}axis"] = {**axis, "title": {"text": f"{name} (mm)"},
                                "range": [float(mid[k] - span[k] / 2), float(mid[k] + span[k] / 2)]}
    layout = {
        "title": {"text": "Octopus arm and STIFF-FLOP robot over the reach (mm, robot base frame)",
                  "x": 0.02},
        "height": 680, "margin": {"l": 0, "r": 0, "t": 40, "b": 90},
        "legend": {"x": 0.0, "y": 0.98, "font": {"size": 11}, "bgcolor": "rgba(255,255,255,0.7)"},
        "scene": scene,
        "updatemenus": [{
            "type": "buttons", "direction": "left", "showactive": False,
            "x": 0.0, "y": 0.0, "xanchor": "left", "yanchor": "top", "pad": {"r": 10, "t": 45},
            "buttons": [
                {"label": "play", "method": "animate",
                 "args": [None, {"frame": {"duration": 80, "redraw": True}, "fromcurrent": True,
                                 "transition": {"duration": 0}, "mode": "immediate"}]},
                {"label": "pause", "method": "animate", "args": [[None], step]},
            ],
        }],
        "sliders": [{
            "active": 0, "x": 0.12, "y": 0.0, "len": 0.86, "xanchor": "left", "yanchor": "top",
            "pad": {"t": 10, "b": 0}, "currentvalue": {"prefix": "t = ", "font": {"size": 13}},
            "steps": [{"label": f["name"], "method": "animate", "args": [[f["name"]], step]}
                      for f in frames],
        }],
    }
    return {"data": static + first, "layout": layout, "frames": frames}


def plot_primitives(models: dict, *, times=(0.0, 0.25, 0.5, 0.75, 1.0)) -> Figure:
    """Manually designed primitives (paper Fig. 3), one row per primitive.

    Left: the reproduced ``th_x`` (deg, the main bending plane's relative
    rotation) over (s, t); middle: link length ``dL`` (mm); right: the arm in
    its bending plane (y, z) at several instants, darker later.

    Parameters
    ----------
    models : dict of str -> DSGMR
        E.g. ``{"bend propagation": bend_propagation(), "elongation": elongation()}``.
    """
    models = dict(models)
    if not models:
        raise ValueError("models must hold at least one primitive")
    # Fixed margins rather than constrained layout, which measured every tick label
    # of the nine panels twice and took half of the figure's time.
    fig, axes = plt.subplots(len(models), 3, figsize=(13, 3.4 * len(models)), squeeze=False)
    fig.subplots_adjust(left=0.06, right=0.97, top=1 - 0.75 / (3.4 * len(models)),
                        bottom=0.5 / (3.4 * len(models)), wspace=0.42, hspace=0.45)
    for row, (name, model) in zip(axes, models.items()):
        chain = model.reproduce()
        x = chain.x
        s, t = chain.s, chain.t
        for ax, values, label in ((row[0], np.degrees(x[..., 2]), "θx (deg)"),
                                  (row[1], 1e3 * x[..., 3], "ΔL (mm)")):
            mesh = ax.pcolormesh(s, t, values, shading="auto", cmap="viridis")
            fig.colorbar(mesh, ax=ax, label=label)
            ax.set_xlabel("arm index s (base 0, tip 1)")
            ax.set_ylabel("time t")
            ax.set_title(f"{name}: {label.split()[0]}")
        pts = chain.positions()
        ax = row[2]
        for k, tv in enumerate(times):
            j = _nearest(t, tv)
            shade = plt.cm.copper(0.15 + 0.7 * k / max(1, len(times) - 1))
            ax.plot(1e3 * pts[j, :, 1], 1e3 * pts[j, :, 2], color=shade, lw=2, label=f"t = {t[j]:.2f}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("y (mm)")
        ax.set_ylabel("z (mm)")
        ax.set_title(f"{name}: arm, bending plane")
        ax.legend(fontsize=8, loc="best")
    fig.suptitle("Manually designed motion primitives reproduced by DS-GMR (paper Fig. 3)")
    return fig


# ---------------------------------------------------------------------------
# Generalisation to new targets


def plot_workspace(demonstrated, targets, reached=None, *, labels=None, kind: str = "new",
                   title: str = "Workspace: demonstrated targets and new ones") -> Figure:
    """Reach targets in the base frame: the demonstrated ones and new ones with what was reached.

    Parameters
    ----------
    demonstrated : array_like, shape (n_demos, 3)
        Targets of the demonstrations (metres; all three arguments in one
        frame, e.g. the base frame or the recordings' axes).
    targets : array_like, shape (n, 3)
        New (or held-out) targets.
    reached : array_like, shape (n, 3), optional
        Where each was reached (e.g. the reproduction's tip at the end); a
        line joins it to its target and the distance is written beside it,
        in millimetres.
    labels : sequence of str, optional
        One label per new target, written before its distance.
    kind : str
        What the new targets are, for the legend ("new", "held-out").
    """
    demonstrated = np.asarray(demonstrated, dtype=float).reshape(-1, 3)
    targets = np.asarray(targets, dtype=float).reshape(-1, 3)
    fig = plt.figure(figsize=(7.5, 6.0))
    ax = fig.add_subplot(projection="3d")
    d, t = demonstrated * _MM, targets * _MM
    ax.scatter(*d.T, color="0.45", s=30, depthshade=False, label="demonstrated targets")
    ax.scatter(*t.T, color="tab:blue", marker="*", s=140, depthshade=False, label=f"{kind} targets")
    pts = [d, t]
    if reached is not None:
        r = np.asarray(reached, dtype=float).reshape(-1, 3) * _MM
        ax.scatter(*r.T, color="tab:red", marker="x", s=60, depthshade=False, label="reached")
        for k, (a, b) in enumerate(zip(t, r)):
            ax.plot(*np.stack([a, b]).T, color="tab:red", lw=1.2)
            name = "" if labels is None else f"{labels[k]}: "
            ax.text(*b, f" {name}{np.linalg.norm(a - b):.1f} mm", fontsize=8, color="tab:red")
        pts.append(r)
    _set_equal_3d(ax, np.concatenate(pts), floor=0.3)
    _label_3d(ax)
    ax.view_init(*_plane_view(np.concatenate(pts), tilt=20.0))
    ax.legend(fontsize=9, loc="upper left")
    ax.set_title(title, fontsize=12)
    fig.tight_layout()
    return fig
