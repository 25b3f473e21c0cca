"""Physically simulated octopus reaches: a Cosserat rod in water (PyElastica).

:func:`reach` returns a :class:`~octoskill.Demonstration` of a reaching
movement computed by the equations of motion of an elastic rod rather
than drawn from kinematics (:func:`octoskill.synthetic_reach`). What is
modelled:

* **Arm.** A Cosserat rod (bending, twist, shear and stretch; PyElastica's
  ``CosseratRod``) of length ``arm_length``, circular cross-section
  tapering linearly from ``base_radius`` to ``taper * base_radius``,
  density 1042 kg/m^3 (arm tissue), nearly incompressible (the radius
  shrinks where the arm stretches). The base is clamped: its first node is
  fixed at the origin and its first element keeps the orientation
  :data:`BASE_ROTATION`, the recording's base frame.
* **Water.** Quadratic (Morison) drag per element, normal
  ``0.5 rho_w C_N d l |v_n| v_n`` and tangential skin friction
  ``0.5 rho_w C_T pi d l |v_t| v_t`` (sea water, rho_w = 1022 kg/m^3; the
  Reynolds number of a reach is 10^3-10^4, where drag is quadratic), plus
  added mass ``C_A rho_w`` per unit volume. Added mass is applied to all
  directions alike (a slender arm moves mostly sideways, where it is
  right). Gravity is left out: the arm is nearly neutrally buoyant.
* **Muscles.** Activation is a travelling wave of *rest* curvature and
  rest stretch, the state the muscles try to impose; the arm's shape
  follows it through its own stiffness, inertia and the drag. A bend
  point ``u_b(tau)`` (material coordinate, 0 at the base) travels from
  ``bend_onset`` to ``reach_extent`` with the minimum-jerk profile, so its
  speed is bell-shaped (Gutfreund et al. 1996). Proximal to it the rest
  curvature is small (``proximal_bend``: the arm is nearly straight,
  Yekutieli et al. 2005); at it there is a Gaussian peak
  (``bend_sharpness``, width ``bend_width``); distal to it the arm is
  curled (``curl``, rising towards the tip), so the distal arm unrolls as
  the bend passes. The bend lies in the plane at angle ``plane`` about
  the base z axis, with an out-of-plane part (``out_of_plane``) that
  changes sign along the arm. Optionally the proximal part behind the bend
  elongates (Hanassy et al. 2015: strain mean 0.57 +- 0.41): rest strain up
  to ``elongation`` at the base, fading to 0 at ``elongation_extent``. The
  activated arm behind the bend is stiff; ahead of it the passive tissue
  bends more easily (``passive_stiffness``), so drag and inertia shape the
  distal arm.
* **Recording.** The simulation starts at rest in the rest shape of the
  activation at its onset. The recording starts at ``start_phase`` of
  the wave (0: at rest; later: the arm is already moving when the window
  opens) and ends ``tail`` seconds after the wave has finished. It holds
  ``n_frames`` frames of ``n_points`` points at equal material spacing
  (markers on the skin), base to tip, noise-free unless ``noise`` > 0.
  Times start at 0 at the first frame.

Not modelled: self-contact (a tight curl may pass through itself), the
suckers, the body (the base is a clamp) and the nervous control beyond a
prescribed wave.

Numerical resolution
--------------------
``n_elements = 100`` and a time step of 0.3 times the axial wave's transit
time through one element or the thinnest radius (``dt = 0.3 h / sqrt(E /
rho)``, ``h = min(l, r_tip / sqrt(2))``; 0.04-0.14 ms for the shipped
reaches), position Verlet, with a weak Laplace filter (order 7) on the
velocities against grid-scale noise. Chosen by a convergence check (``python -m octoskill.simulate
--convergence``): halving the time step and doubling the elements moved the
arm by at most 0.30 % of its length (RMS 0.13 %) over the reach ``seed=0``,
and by at most 0.10 % (RMS 0.03 %) over the sharpest bend shipped
(``sim-13``, bend width 0.03).

Regenerate the shipped data of :mod:`octoskill.datasets` with
``python -m octoskill.simulate [--out DIR] [--quick]``. PyElastica (the
``sim`` extra, ``pip install "octoskill[sim]"``) is imported by this module
only.

References
----------
Gutfreund Y, Flash T, Yarom Y, Fiorito G, Segev I, Hochner B (1996).
Organization of octopus arm movements: a model system for studying the
control of flexible arms. J Neurosci 16:7297-7307.

Yekutieli Y, Sagiv-Zohar R, Aharonov R, Engel Y, Hochner B, Flash T (2005).
Dynamic model of the octopus arm. I. Biomechanics of the octopus reaching
movement. J Neurophysiol 94:1443-1458.

Hanassy S, Botvinnik A, Flash T, Hochner B (2015). Stereotypical reaching
movements of the octopus involve both bend propagation and arm elongation.
Bioinspir Biomim 10:035001.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._validation import as_float_array, check_float, check_int
from .data import Demonstration, _base_rotation
from .link_chain import cross_matrix

__all__ = ["BASE_ROTATION", "PARAMETERS", "Simulation", "convergence", "default_time_step", "main", "reach",
           "reach_parameters", "simulate"]

#: Orientation of the clamped base in world coordinates: columns are the base
#: frame's x, y, z axes, z along the first element of the arm. Every reach is
#: recorded in this frame unless ``base_rotation`` is given. (The same tilted
#: frame as :func:`octoskill.synthetic_reach`, so that no world axis is special.)
BASE_ROTATION = _base_rotation()
BASE_ROTATION.setflags(write=False)

#: Density of arm tissue and of sea water, kg/m^3.
ARM_DENSITY, WATER_DENSITY = 1042.0, 1022.0

# Default numerical resolution, from the convergence check (module notes).
_N_ELEMENTS = 100
_COURANT = 0.3
_FILTER_ORDER = 7


@dataclass(frozen=True)
class _Param:
    """A physical parameter: its range, unit and how the seed draws it."""

    low: float
    high: float
    unit: str
    draw: tuple  # ("uniform", a, b) | ("loguniform", a, b) | ("normal", mean, std) | ("fixed", v)
    doc: str


#: Every physical parameter of :func:`reach`: allowed range ``(low, high)``,
#: unit and the distribution a seed draws an unspecified one from.
PARAMETERS = {
    "arm_length": _Param(0.05, 1.0, "m", ("uniform", 0.17, 0.23), "rest length of the arm"),
    "base_radius": _Param(0.002, 0.05, "m", ("uniform", 0.045, 0.055),
                          "radius at the base; drawn as a fraction of arm_length"),
    "taper": _Param(0.05, 1.0, "1", ("uniform", 0.15, 0.30), "tip radius / base radius"),
    "youngs_modulus": _Param(1e3, 1e7, "Pa", ("loguniform", 3e4, 2e5),
                             "Young's modulus of the (active) arm tissue"),
    "drag_normal": _Param(0.0, 3.0, "1", ("uniform", 1.0, 1.4), "normal drag coefficient C_N"),
    "drag_tangential": _Param(0.0, 0.5, "1", ("uniform", 0.01, 0.04),
                              "tangential skin-friction coefficient C_T"),
    "added_mass": _Param(0.0, 2.0, "1", ("fixed", 1.0), "added-mass coefficient C_A"),
    "duration": _Param(0.2, 5.0, "s", ("uniform", 0.7, 1.3),
                       "time the bend point takes from bend_onset to reach_extent"),
    "bend_onset": _Param(0.0, 0.8, "1", ("uniform", 0.05, 0.35),
                         "material position u of the bend point when the wave starts"),
    "reach_extent": _Param(0.2, 1.3, "1", ("uniform", 0.95, 1.15),
                           "material position u of the bend point when the wave ends (> 1: past the tip)"),
    "curl": _Param(0.0, 15.0, "rad/arm length", ("uniform", 2.5, 5.0),
                   "rest curvature distal to the bend at u = 0.5 (rises as 0.5 + u towards the tip)"),
    "bend_sharpness": _Param(0.0, 40.0, "rad/arm length", ("uniform", 3.0, 8.0),
                             "extra rest curvature at the bend point (Gaussian peak)"),
    "bend_width": _Param(0.01, 0.3, "1", ("uniform", 0.05, 0.08),
                         "width (std, in u) of the bend and of the straight-to-curled transition"),
    "proximal_bend": _Param(-3.0, 3.0, "rad/arm length", ("uniform", -0.5, 0.5),
                            "rest curvature proximal to the bend"),
    "elongation": _Param(0.0, 1.5, "1", ("normal", 0.57, 0.41),
                         "rest strain of the base at the end of the wave (drawn clipped to [0, 1])"),
    "elongation_extent": _Param(0.1, 1.0, "1", ("uniform", 0.4, 0.7),
                                "material position u where the elongation fades to 0"),
    "plane": _Param(-math.pi, math.pi, "rad", ("uniform", -math.pi, math.pi),
                    "direction of the bend about the base z axis (0: towards base x)"),
    "out_of_plane": _Param(-1.0, 1.0, "1", ("uniform", -0.15, 0.15),
                           "out-of-plane rest curvature as a fraction of the in-plane one"),
    "start_phase": _Param(0.0, 0.6, "1", ("moving", 0.4, 0.1, 0.3),
                          "fraction of the wave elapsed when the recording starts"),
    "tail": _Param(0.0, 2.0, "s", ("uniform", 0.1, 0.25), "recording after the wave has ended"),
    "passive_stiffness": _Param(0.02, 1.0, "1", ("uniform", 0.15, 0.5),
                                "bending stiffness of the arm distal to the bend (passive) / proximal (active)"),
}


def _draw(rng: np.random.Generator, name: str, arm_length: float) -> float:
    p = PARAMETERS[name]
    kind = p.draw[0]
    if kind == "uniform":
        value = rng.uniform(p.draw[1], p.draw[2])
    elif kind == "loguniform":
        value = math.exp(rng.uniform(math.log(p.draw[1]), math.log(p.draw[2])))
    elif kind == "normal":
        value = float(np.clip(rng.normal(p.draw[1], p.draw[2]), 0.0, 1.0))
    elif kind == "moving":
        # With probability draw[1] the window opens after the motion began.
        moving = rng.random() < p.draw[1]
        value = rng.uniform(p.draw[2], p.draw[3])
        value = value if moving else 0.0
    else:
        value = p.draw[1]
    if name == "base_radius":
        value *= arm_length
    return float(value)


def reach_parameters(seed: int = 0, **params) -> dict:
    """The physical parameters a reach uses: given ones checked, the rest drawn.

    Parameters
    ----------
    seed : int
        Seed (>= 0) of ``numpy.random.default_rng``; every parameter is drawn
        in a fixed order whether or not it is given, so fixing one parameter
        does not change the others.
    **params : float
        Any of :data:`PARAMETERS` (see :func:`reach` for units and ranges).

    Returns
    -------
    dict
        Every name of :data:`PARAMETERS` -> float.

    Raises
    ------
    TypeError
        For an unknown name or a value that is not a real number.
    ValueError
        For a value outside its range; the message names the parameter.
    """
    seed = check_int(seed, "seed", minimum=0)
    unknown = sorted(set(params) - set(PARAMETERS))
    if unknown:
        raise TypeError(f"unknown reach parameter(s) {', '.join(map(repr, unknown))}; "
                        f"expected some of {', '.join(PARAMETERS)}")
    rng = np.random.default_rng(seed)
    out = {}
    for name, p in PARAMETERS.items():
        drawn = _draw(rng, name, out.get("arm_length", 0.2))
        if name in params:
            value = check_float(params[name], name)
            if not p.low <= value <= p.high:
                raise ValueError(f"{name} must be in [{p.low:g}, {p.high:g}] {p.unit}, got {value:g}")
            out[name] = value
        else:
            out[name] = drawn
    if out["reach_extent"] < out["bend_onset"] + 0.1:
        raise ValueError(f"reach_extent must be at least bend_onset + 0.1 = {out['bend_onset'] + 0.1:g}, "
                         f"got {out['reach_extent']:g}")
    return out


# ---------------------------------------------------------------------------
# Activation


def _minimum_jerk(tau):
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


class _Activation:
    """Rest curvature (per voronoi node) and rest strain (per element) over time."""

    def __init__(self, p: dict, n_elements: int):
        self.p = p
        self.u_elem = (np.arange(n_elements) + 0.5) / n_elements
        self.u_vor = np.arange(1, n_elements) / n_elements
        x = np.clip(self.u_elem / p["elongation_extent"], 0.0, 1.0)
        self.strain_profile = p["elongation"] * np.cos(0.5 * np.pi * x) ** 2
        phi = p["plane"]
        # Rotation axis (material frame) of the in-plane bend: bending towards
        # cos(phi) d1 + sin(phi) d2 is a rotation about d3 x that direction.
        self.in_axis = np.array([-math.sin(phi), math.cos(phi), 0.0])
        self.out_axis = np.array([math.cos(phi), math.sin(phi), 0.0])
        self.out_profile = p["out_of_plane"] * np.cos(np.pi * self.u_vor)
        self.kappa = np.zeros((3, n_elements - 1))
        self.strain = np.zeros(n_elements)
        self.stiff_vor = np.ones(n_elements - 1)

    def bend_point(self, time: float) -> float:
        """Material position of the prescribed bend point at ``time`` (s)."""
        p = self.p
        m = float(_minimum_jerk(time / p["duration"]))
        return p["bend_onset"] + (p["reach_extent"] - p["bend_onset"]) * m

    def __call__(self, time: float):
        p = self.p
        m = float(_minimum_jerk(time / p["duration"]))
        u_b = p["bend_onset"] + (p["reach_extent"] - p["bend_onset"]) * m
        w = p["bend_width"]
        u = self.u_vor
        distal = 0.5 * (1.0 + np.tanh((u - u_b) / w))
        k = (p["proximal_bend"] * (1.0 - distal) + p["curl"] * (0.5 + u) * distal
             + p["bend_sharpness"] * np.exp(-0.5 * ((u - u_b) / w) ** 2)) / p["arm_length"]
        np.multiply.outer(self.in_axis, k, out=self.kappa)
        self.kappa += np.multiply.outer(self.out_axis, k * self.out_profile)
        distal_e = 0.5 * (1.0 + np.tanh((self.u_elem - u_b) / w))
        np.multiply(self.strain_profile * (1.0 - distal_e), m, out=self.strain)
        # Muscles behind the bend are active and stiff in bending; the arm
        # ahead of it is passive tissue, softer by passive_stiffness. (Softening
        # stretch too let a fast reach stretch the passive arm by 10 %.)
        np.subtract(1.0, (1.0 - p["passive_stiffness"]) * distal, out=self.stiff_vor)
        return self.kappa, self.strain

    def stiffness(self):
        """Bending and twist stiffness factor per voronoi node at the last call, shape (n_elements - 1,)."""
        return self.stiff_vor


def _expm_so3(w):
    theta = float(np.linalg.norm(w))
    if theta < 1e-14:
        return np.eye(3) + cross_matrix(w)
    k = cross_matrix(w / theta)
    return np.eye(3) + math.sin(theta) * k + (1.0 - math.cos(theta)) * k @ k


def _rest_shape(kappa, rest_lengths, base_rotation):
    """Nodes (3, n+1) and directors (3, 3, n) of the rod at rest with ``kappa``.

    Frames F_k (columns d1, d2, d3 in world) turn by the body-frame rotation
    vector kappa * voronoi length between consecutive elements, which is what
    PyElastica's curvature measures (checked in the tests).
    """
    n = rest_lengths.size
    voronoi = 0.5 * (rest_lengths[1:] + rest_lengths[:-1])
    frame = np.array(base_rotation, dtype=float)
    nodes = np.zeros((3, n + 1))
    directors = np.zeros((3, 3, n))
    for k in range(n):
        directors[:, :, k] = frame.T
        nodes[:, k + 1] = nodes[:, k] + rest_lengths[k] * frame[:, 2]
        if k < n - 1:
            frame = frame @ _expm_so3(kappa[:, k] * voronoi[k])
    return nodes, directors


# ---------------------------------------------------------------------------
# Simulation


@dataclass(frozen=True)
class Simulation:
    """A simulated reach: the rod's points over the recording window.

    Attributes
    ----------
    times : ndarray, shape (n_frames,)
        Frame times in seconds, 0 at the first frame.
    positions : ndarray, shape (n_frames, n_points, 3)
        Points base to tip in metres, world frame (base at the origin),
        at the material positions ``material``.
    material : ndarray, shape (n_points,)
        Material coordinate u in [0, 1] of each point (0 base, 1 tip).
    base_rotation : ndarray, shape (3, 3)
        Base frame in world coordinates (columns x, y, z; z along the first
        element), fixed by the clamp.
    params : dict
        The physical parameters used (:func:`reach_parameters`).
    numerics : dict
        ``n_elements``, ``dt`` (s), ``filter_order``.
    prescribed_bend : ndarray, shape (n_frames,)
        Material position of the activation's bend point at each frame.
    base_directors : ndarray, shape (n_frames, 3, 3)
        Directors of the first element (rows d1, d2, d3 in world) at each
        frame, as simulated.
    """

    times: np.ndarray
    positions: np.ndarray
    material: np.ndarray
    base_rotation: np.ndarray
    params: dict
    numerics: dict
    prescribed_bend: np.ndarray
    base_directors: np.ndarray
    name: str = field(default="simulated reach")

    @property
    def arm_length(self) -> float:
        """Rest length of the arm in metres."""
        return float(self.params["arm_length"])

    def lengths(self) -> np.ndarray:
        """Arc length of the arm at each frame in metres, shape (n_frames,)."""
        return np.linalg.norm(np.diff(self.positions, axis=1), axis=2).sum(axis=1)

    def curvature(self) -> np.ndarray:
        """Curvature per unit rest length (1/m) at the interior points, shape (n_frames, n_points - 2).

        The turning angle between consecutive chords divided by the rest
        spacing: the curvature the muscles' rest curvature is compared with.
        """
        d = np.diff(self.positions, axis=1)
        d /= np.linalg.norm(d, axis=2, keepdims=True)
        cos = np.clip((d[:, 1:] * d[:, :-1]).sum(axis=2), -1.0, 1.0)
        spacing = np.diff(self.material)[0] * self.arm_length
        return np.arccos(cos) / spacing

    def bend_point(self, distal_cut: float = 0.9) -> np.ndarray:
        """Material position of the arm's bend point at each frame, shape (n_frames,).

        The point of largest curvature proximal to ``distal_cut`` (the tip's
        own curl is left out), as the bend point of Gutfreund et al. (1996).
        """
        kappa = self.curvature()
        u = self.material[1:-1]
        kappa = np.where(u[None, :] <= distal_cut, kappa, -np.inf)
        k = np.clip(np.argmax(kappa, axis=1), 1, u.size - 2)
        rows = np.arange(k.size)
        # Vertex of the parabola through the peak and its neighbours: the
        # bend point moves smoothly instead of from sample to sample.
        left, mid, right = kappa[rows, k - 1], kappa[rows, k], kappa[rows, k + 1]
        den = left - 2.0 * mid + right
        with np.errstate(invalid="ignore", divide="ignore"):
            shift = np.where(np.isfinite(den) & (den < 0), 0.5 * (left - right) / den, 0.0)
        return u[k] + np.clip(shift, -0.5, 0.5) * (u[1] - u[0])

    def demonstration(self, noise: float = 0.0, random_state=None) -> Demonstration:
        """The points as a :class:`~octoskill.Demonstration`, optionally with noise.

        Parameters
        ----------
        noise : float
            Standard deviation (m) of isotropic Gaussian noise per coordinate.
        random_state : int or numpy.random.Generator, optional
            Seed of the noise.
        """
        noise = check_float(noise, "noise", nonnegative=True)
        pts = self.positions
        if noise > 0:
            pts = pts + np.random.default_rng(random_state).normal(0.0, noise, pts.shape)
        return Demonstration(self.times, list(pts), name=self.name)


class _Drag:
    """Water drag on every element; created lazily so numba loads only with PyElastica."""

    kernel = None

    @classmethod
    def get(cls):
        if cls.kernel is None:
            from numba import njit

            @njit(cache=False)
            def drag(pos, vel, radius, forces, rho_w, cn, ct):  # pragma: no cover - compiled
                n = radius.shape[0]
                for k in range(n):
                    tx = pos[0, k + 1] - pos[0, k]
                    ty = pos[1, k + 1] - pos[1, k]
                    tz = pos[2, k + 1] - pos[2, k]
                    length = math.sqrt(tx * tx + ty * ty + tz * tz)
                    tx /= length
                    ty /= length
                    tz /= length
                    vx = 0.5 * (vel[0, k] + vel[0, k + 1])
                    vy = 0.5 * (vel[1, k] + vel[1, k + 1])
                    vz = 0.5 * (vel[2, k] + vel[2, k + 1])
                    vt = vx * tx + vy * ty + vz * tz
                    nx = vx - vt * tx
                    ny = vy - vt * ty
                    nz = vz - vt * tz
                    vn = math.sqrt(nx * nx + ny * ny + nz * nz)
                    d = 2.0 * radius[k]
                    an = 0.5 * rho_w * cn * d * length * vn
                    at = 0.5 * rho_w * ct * math.pi * d * length * abs(vt)
                    fx = -an * nx - at * vt * tx
                    fy = -an * ny - at * vt * ty
                    fz = -an * nz - at * vt * tz
                    forces[0, k] += 0.5 * fx
                    forces[1, k] += 0.5 * fy
                    forces[2, k] += 0.5 * fz
                    forces[0, k + 1] += 0.5 * fx
                    forces[1, k + 1] += 0.5 * fy
                    forces[2, k + 1] += 0.5 * fz

            cls.kernel = drag
        return cls.kernel


def _build(p: dict, n_elements: int, dt: float, filter_order: int, base_rotation):
    import elastica as ea

    class Simulator(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
        pass

    drag_kernel = _Drag.get()

    class WaterDrag(ea.NoForces):
        def __init__(self, rho_w, cn, ct):
            super().__init__()
            self.args = (rho_w, cn, ct)

        def apply_forces(self, system, time=0.0):
            drag_kernel(system.position_collection, system.velocity_collection, system.radius,
                        system.external_forces, *self.args)

    class Muscles(ea.NoForces):
        """Sets the rest curvature, rest strain and stiffness of the activation wave at each step."""

        def __init__(self, activation, bend_diag):
            super().__init__()
            self.activation = activation
            self.bend_diag = bend_diag

        def apply_forces(self, system, time=0.0):
            kappa, strain = self.activation(float(time))
            system.rest_kappa[:] = kappa
            system.rest_sigma[2, :] = strain
            f_vor = self.activation.stiffness()
            for i in range(3):
                np.multiply(self.bend_diag[i], f_vor, out=system.bend_matrix[i, i])

    length = p["arm_length"]
    u_elem = (np.arange(n_elements) + 0.5) / n_elements
    radius = p["base_radius"] * (1.0 - (1.0 - p["taper"]) * u_elem)
    rest_lengths = np.full(n_elements, length / n_elements)
    activation = _Activation(p, n_elements)
    kappa0, _ = activation(0.0)
    nodes, directors = _rest_shape(kappa0, rest_lengths, base_rotation)
    density = ARM_DENSITY + p["added_mass"] * WATER_DENSITY
    rod = ea.CosseratRod.straight_rod(
        n_elements, np.zeros(3), base_rotation[:, 2].copy(), base_rotation[:, 0].copy(), length, radius,
        density, youngs_modulus=p["youngs_modulus"], position=nodes, directors=directors)
    rod.rest_kappa[:] = kappa0
    # Bending stiffness of the fully active tissue; Muscles scales it along the arm.
    bend_diag = np.array([rod.bend_matrix[i, i].copy() for i in range(3)])
    sim = Simulator()
    sim.append(rod)
    sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
    sim.add_forcing_to(rod).using(Muscles, activation, bend_diag)
    sim.add_forcing_to(rod).using(WaterDrag, WATER_DENSITY, p["drag_normal"], p["drag_tangential"])
    if filter_order > 0:
        sim.dampen(rod).using(ea.LaplaceDissipationFilter, filter_order=filter_order)
    sim.finalize()
    return sim, rod, activation


def default_time_step(params: dict, n_elements: int = _N_ELEMENTS) -> float:
    """Largest time step (s) the default Courant number allows for these parameters.

    Parameters
    ----------
    params : dict
        Physical parameters, as returned by :func:`reach_parameters`.
    n_elements : int
        Elements of the rod.

    Returns
    -------
    float
        Time step in seconds.

    Notes
    -----
    ``0.3 * h / sqrt(E / rho)`` with ``h`` the smaller of the element length
    and the thinnest radius: the axial wave, the fastest in the rod, crosses
    0.3 of an element per step, and the fastest element mode (an element
    rocking on its shear stiffness, frequency about ``2 sqrt(G / rho) / r``)
    is resolved at the thin tip too. The tip radius is taken thinned by an
    elongation to twice the length (radius / sqrt(2)); coarse rods with a thin
    tip diverged without that bound.
    """
    c = math.sqrt(params["youngs_modulus"] / (ARM_DENSITY + params["added_mass"] * WATER_DENSITY))
    h = min(params["arm_length"] / n_elements, params["taper"] * params["base_radius"] / math.sqrt(2.0))
    return _COURANT * h / c


def simulate(seed: int = 0, *, n_frames: int = 100, n_points: int = 100, n_elements: int | None = None,
             dt: float | None = None, filter_order: int = _FILTER_ORDER, base_rotation=None,
             progress=None, name: str | None = None, **params) -> Simulation:
    """Simulate one reach and return the rod over the recording window.

    Parameters are those of :func:`reach`, less ``noise``, plus:

    Parameters
    ----------
    filter_order : int
        Order (>= 0; 0 = off) of PyElastica's Laplace dissipation filter on
        the velocities (higher is weaker).
    progress : callable, optional
        Called as ``progress(fraction)`` with the simulated fraction in
        [0, 1], a few hundred times over the run.
    name : str, optional
        Name of the returned demonstration; ``"simulated reach (seed=...)"``
        by default.

    Returns
    -------
    Simulation
    """
    p = reach_parameters(seed, **params)
    n_frames = check_int(n_frames, "n_frames", minimum=3)
    n_points = check_int(n_points, "n_points", minimum=3)
    n_elements = _N_ELEMENTS if n_elements is None else check_int(n_elements, "n_elements", minimum=4)
    filter_order = check_int(filter_order, "filter_order", minimum=0)
    if base_rotation is None:
        base_rotation = np.array(BASE_ROTATION)
    else:
        base_rotation = as_float_array(base_rotation, "base_rotation", shape=(3, 3)).copy()
        if (np.abs(base_rotation.T @ base_rotation - np.eye(3)).max() > 1e-9
                or np.linalg.det(base_rotation) < 0):
            raise ValueError("base_rotation must be a rotation matrix (orthonormal, det +1)")
    dt_max = default_time_step(p, n_elements) if dt is None else check_float(dt, "dt", positive=True)
    if dt is not None and dt > 3.0 * default_time_step(p, n_elements):
        raise ValueError(f"dt must be at most {3.0 * default_time_step(p, n_elements):.3g} s for these "
                         f"parameters (3 times the default time step, near the stability limit), got {dt:g}")
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be callable or None, got {type(progress).__name__}")

    t_start = p["start_phase"] * p["duration"]
    t_end = p["duration"] + p["tail"]
    window = t_end - t_start
    frame_dt = window / (n_frames - 1)
    # A whole number of steps per frame, so frames fall on steps exactly.
    steps_per_frame = max(1, math.ceil(frame_dt / dt_max))
    step = frame_dt / steps_per_frame
    steps_before = math.ceil(t_start / step) if t_start > 0 else 0
    # Re-time the pre-roll so that the first frame falls exactly at t_start.
    pre_step = t_start / steps_before if steps_before else 0.0

    sim, rod, activation = _build(p, n_elements, step, filter_order, base_rotation)
    import elastica as ea

    stepper = ea.PositionVerlet()
    nodes_u = np.linspace(0.0, 1.0, n_elements + 1)
    material = np.linspace(0.0, 1.0, n_points)
    positions = np.empty((n_frames, n_points, 3))
    base_dirs = np.empty((n_frames, 3, 3))
    bend = np.empty(n_frames)
    total = steps_before + steps_per_frame * (n_frames - 1)
    report_every = max(1, total // 400)
    done = 0
    time = np.float64(0.0)

    def advance(n_steps, h):
        nonlocal time, done
        for _ in range(n_steps):
            time = stepper.step(sim, time, np.float64(h))
            done += 1
            if progress is not None and done % report_every == 0:
                progress(done / total)
        if not np.isfinite(rod.position_collection).all():
            raise FloatingPointError(
                f"the simulation diverged at t = {float(time):.4g} s; use a smaller dt or more filtering")

    advance(steps_before, pre_step)
    for f in range(n_frames):
        if f:
            advance(steps_per_frame, step)
        x = rod.position_collection
        positions[f] = np.column_stack([np.interp(material, nodes_u, x[c]) for c in range(3)])
        base_dirs[f] = rod.director_collection[:, :, 0]
        bend[f] = activation.bend_point(t_start + f * frame_dt)
    if progress is not None:
        progress(1.0)
    return Simulation(
        times=np.arange(n_frames) * frame_dt, positions=positions, material=material,
        base_rotation=base_rotation, params=p,
        numerics=dict(n_elements=n_elements, dt=step, filter_order=filter_order),
        prescribed_bend=bend, base_directors=base_dirs,
        name=f"simulated reach (seed={seed})" if name is None else name)


def reach(seed: int = 0, *, noise: float = 0.0, n_frames: int = 100, n_points: int = 100,
          n_elements: int | None = None, dt: float | None = None, base_rotation=None,
          name: str | None = None, **params) -> Demonstration:
    """Simulate an octopus reach with a Cosserat rod in water (see the module notes).

    Parameters not given are drawn from ``seed`` within the ranges below
    (the draw is listed after the range).

    Parameters
    ----------
    seed : int
        Seed (>= 0) of every random draw; the same seed and parameters give
        the same numbers.
    arm_length : float
        Rest length, m, in [0.05, 1]; uniform 0.17-0.23.
    base_radius : float
        Radius at the base, m, in [0.002, 0.05]; uniform 0.045-0.055 times
        ``arm_length``.
    taper : float
        Tip radius / base radius, in [0.05, 1]; uniform 0.15-0.30.
    youngs_modulus : float
        Young's modulus of the active tissue, Pa, in [1e3, 1e7]; log-uniform
        3e4-2e5.
    drag_normal, drag_tangential : float
        Drag coefficients C_N in [0, 3] (uniform 1.0-1.4, a cylinder at
        Re 10^3-10^4) and C_T in [0, 0.5] (uniform 0.01-0.04).
    added_mass : float
        Added-mass coefficient C_A in [0, 2]; 1 (a cylinder) unless given.
    duration : float
        Time, s, the bend point takes from ``bend_onset`` to
        ``reach_extent``, in [0.2, 5]; uniform 0.7-1.3.
    bend_onset : float
        Material position (0 base, 1 tip) of the bend point at the start,
        in [0, 0.8]; uniform 0.05-0.35.
    reach_extent : float
        Material position of the bend point at the end of the wave, in
        [0.2, 1.3] and at least ``bend_onset + 0.1`` (above 1 the bend
        leaves the tip and the arm unrolls fully); uniform 0.95-1.15.
    curl : float
        Rest curvature distal to the bend, rad per arm length, at u = 0.5
        (it scales as 0.5 + u, the tip curls most), in [0, 15]; uniform 2.5-5.
    bend_sharpness : float
        Extra rest curvature at the bend point, rad per arm length, in
        [0, 40]; uniform 3-8.
    bend_width : float
        Width (std in u) of the bend and of the straight-to-curled
        transition, in [0.01, 0.3]; uniform 0.05-0.08.
    proximal_bend : float
        Rest curvature proximal to the bend, rad per arm length, in [-3, 3];
        uniform -0.5-0.5.
    elongation : float
        Rest strain at the base at the end of the wave (0: none), in
        [0, 1.5]; normal 0.57 +- 0.41 clipped to [0, 1] (Hanassy et al.
        2015).
    elongation_extent : float
        Material position where the elongation fades to 0 (cos^2 profile),
        in [0.1, 1]; uniform 0.4-0.7.
    plane : float
        Direction of the bend about the base z axis, rad, in [-pi, pi]
        (0: towards base x, pi/2: towards base y); uniform.
    out_of_plane : float
        Out-of-plane rest curvature as a fraction of the in-plane one
        (profile cos(pi u)), in [-1, 1]; uniform -0.15-0.15.
    start_phase : float
        Fraction of the wave elapsed when the recording starts, in
        [0, 0.6] (0: the arm starts at rest); 0 with probability 0.6, else
        uniform 0.1-0.3.
    tail : float
        Recorded time after the wave has ended, s, in [0, 2]; uniform
        0.1-0.25.
    passive_stiffness : float
        Bending and twist stiffness of the (passive) arm distal to the bend
        relative to the (active) arm proximal to it, in [0.02, 1]; uniform
        0.15-0.5.
    noise : float
        Standard deviation of isotropic Gaussian noise added to every
        coordinate, m (>= 0); 0 by default (noise-free).
    n_frames, n_points : int
        Frames (>= 3) over the window and points per frame (>= 3), at equal
        material spacing from the base to the tip.
    n_elements : int, optional
        Elements of the rod (>= 4); 100 by default (module notes).
    dt : float, optional
        Largest time step, s, at most 3 times the default
        (:func:`default_time_step`: 0.3 of the axial wave's transit time
        through one element or the tip radius). Rounded down so that frames
        fall on steps.
    base_rotation : array_like, shape (3, 3), optional
        Base frame in world coordinates (columns x, y, z; z along the first
        element); :data:`BASE_ROTATION` by default.
    name : str, optional
        Name of the demonstration; ``"simulated reach (seed=...)"`` by default.

    Returns
    -------
    Demonstration
        ``n_frames`` frames of ``n_points`` points, metres and seconds, base
        at the origin, times from 0.

    Raises
    ------
    TypeError
        For an unknown parameter or a non-numeric value.
    ValueError
        For a value out of its range, naming the parameter.
    ImportError
        If PyElastica is not installed (``pip install "octoskill[sim]"``).
    """
    noise = check_float(noise, "noise", nonnegative=True)
    sim = simulate(seed, n_frames=n_frames, n_points=n_points, n_elements=n_elements, dt=dt,
                   base_rotation=base_rotation, name=name, **params)
    return sim.demonstration(noise=noise, random_state=seed)


# ---------------------------------------------------------------------------
# Command line


def convergence(seed: int = 0, progress: bool = True, **params) -> dict:
    """Run one reach at the default resolution and at half dt with twice the elements.

    Parameters
    ----------
    seed : int
        Seed of the reach.
    progress : bool
        Show a progress bar on stderr.
    **params : float
        Parameters of the reach (:func:`reach`).

    Returns
    -------
    dict
        ``rms_pct``, ``max_pct``: RMS and largest distance between the two
        runs' points at the same material position and time, % of arm
        length; ``n_elements``, ``dt`` of both runs.
    """
    from tqdm import tqdm

    runs = []
    for factor in (1, 2):
        p = reach_parameters(seed, **params)
        dt = default_time_step(p) / factor
        with tqdm(total=1.0, desc=f"convergence x{factor}", disable=not progress,
                  bar_format="{l_bar}{bar}| {elapsed}<{remaining}") as bar:
            def tick(frac, bar=bar):
                bar.update(frac - bar.n)
            runs.append(simulate(seed, n_elements=_N_ELEMENTS * factor, dt=dt, progress=tick, **params))
    e = np.linalg.norm(runs[0].positions - runs[1].positions, axis=2)
    length = runs[0].arm_length
    return dict(rms_pct=float(100 * np.sqrt((e**2).mean()) / length),
                max_pct=float(100 * e.max() / length),
                n_elements=[r.numerics["n_elements"] for r in runs], dt=[r.numerics["dt"] for r in runs])


def main(argv=None) -> int:
    """``python -m octoskill.simulate``: regenerate the shipped datasets."""
    from tqdm import tqdm

    from .datasets import _families

    parser = argparse.ArgumentParser(
        prog="python -m octoskill.simulate",
        description="Simulate the reaches shipped in octoskill.datasets (PyElastica; minutes).")
    parser.add_argument("--out", default=None,
                        help="directory to write the .npz files to (default: the installed datasets package)")
    parser.add_argument("--quick", action="store_true",
                        help="coarse resolution (40 elements, 20 frames of 20 points): checks the pipeline, "
                             "not for use as data")
    parser.add_argument("--only", choices=("reaches", "targets"), default=None, help="one family only")
    parser.add_argument("--convergence", action="store_true",
                        help="print the convergence check (default vs half dt and twice the elements) and exit")
    args = parser.parse_args(argv)
    if args.quick and args.out is None:
        parser.error("--quick needs --out: coarse reaches must not replace the shipped data")
    if args.convergence:
        # A reach drawn from seed 0, and the sharpest bend of the shipped reaches.
        sharp = next(m for m in _families.REACHES.members if m.name == "sim-13")
        for label, seed, params in (("seed 0", 0, {}), (sharp.name, sharp.seed, sharp.params)):
            print(label, json.dumps(convergence(seed, **params)))
        return 0
    out = Path(args.out) if args.out else Path(_families.__file__).parent
    out.mkdir(parents=True, exist_ok=True)
    numerics = dict(n_elements=40, n_frames=20, n_points=20) if args.quick else {}
    families = [f for f in _families.FAMILIES if args.only in (None, f.key)]
    total = sum(len(f.members) for f in families)
    with tqdm(total=float(total), desc="simulating", unit="reach",
              bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} reaches [{elapsed}<{remaining}]") as bar:
        for family in families:
            sims = []
            for member in family.members:
                start = bar.n

                def tick(frac, start=start):
                    bar.update(start + frac - bar.n)
                sims.append(simulate(member.seed, progress=tick, name=member.name, **numerics,
                                     **member.params))
            path = _families.write(out, family, sims)
            tqdm.write(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
