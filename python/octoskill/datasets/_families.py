"""What the shipped reaches are: the parameters of every member, and their file format.

Read by :mod:`octoskill.datasets` (loading) and by ``python -m
octoskill.simulate`` (regenerating); imports neither PyElastica nor the
simulator.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT_VERSION = 1


@dataclass(frozen=True)
class Member:
    """One reach: its name, the seed that draws its unspecified parameters and the fixed ones."""

    name: str
    seed: int
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Family:
    """A set of reaches stored in one file."""

    key: str
    filename: str
    members: tuple
    grid: tuple | None = None  # per member (plane, reach_extent), target family only


# The single reaches: seeds draw everything not given here. Chosen so that the
# family spans the parameters: five start already moving (start_phase > 0),
# four elongate strongly (strain 0.8-1.0), three have a sharp bend, two do not
# elongate at all, one soft and one stiff arm, a short and a long arm, and two
# whose bend stops before the tip.
REACHES = Family("reaches", "reaches.npz", (
    Member("sim-00", 100, dict(start_phase=0.0)),
    Member("sim-01", 101, dict(start_phase=0.2)),
    Member("sim-02", 102, dict(start_phase=0.0, elongation=0.9)),
    Member("sim-03", 103, dict(start_phase=0.0, bend_sharpness=20.0, bend_width=0.03)),
    Member("sim-04", 104, dict(start_phase=0.25, elongation=0.8)),
    Member("sim-05", 105, dict(start_phase=0.0, elongation=0.0)),
    Member("sim-06", 106, dict(start_phase=0.15, youngs_modulus=2.5e4)),
    Member("sim-07", 107, dict(start_phase=0.0, youngs_modulus=3e5, elongation=1.0)),
    Member("sim-08", 108, dict(start_phase=0.0, arm_length=0.15, reach_extent=0.8)),
    Member("sim-09", 109, dict(start_phase=0.3, bend_sharpness=16.0, bend_width=0.035)),
    Member("sim-10", 110, dict(start_phase=0.0, arm_length=0.26, duration=1.4)),
    Member("sim-11", 111, dict(start_phase=0.0, elongation=0.0, duration=0.7)),
    Member("sim-12", 112, dict(start_phase=0.1, elongation=0.85)),
    Member("sim-13", 113, dict(start_phase=0.0, bend_sharpness=24.0, bend_width=0.03, reach_extent=0.85)),
    Member("sim-14", 114, dict(start_phase=0.0, out_of_plane=0.35)),
    Member("sim-15", 115, dict(start_phase=0.0)),
))

# One arm (every physical parameter fixed) reaching to 16 targets: the bending
# plane and the reach extent on a 4 x 4 grid. Neighbouring targets are
# 30-50 mm apart along the grid (46-57 mm along its diagonals).
TARGET_ARM = dict(
    arm_length=0.2, base_radius=0.01, taper=0.2, youngs_modulus=8e4, drag_normal=1.2,
    drag_tangential=0.02, added_mass=1.0, duration=1.0, bend_onset=0.15, curl=4.0,
    bend_sharpness=5.0, bend_width=0.06, proximal_bend=0.8, elongation=0.4, elongation_extent=0.6,
    out_of_plane=0.08, start_phase=0.0, tail=0.2, passive_stiffness=0.3)
TARGET_PLANES = tuple(math.radians(a) for a in (-45.0, -15.0, 15.0, 45.0))
TARGET_EXTENTS = (0.45, 0.61, 0.77, 0.93)
_grid = tuple((plane, extent) for extent in TARGET_EXTENTS for plane in TARGET_PLANES)
TARGETS = Family("targets", "target_family.npz", tuple(
    Member(f"target-{i:02d}", 200, dict(TARGET_ARM, plane=plane, reach_extent=extent))
    for i, (plane, extent) in enumerate(_grid)), grid=_grid)

FAMILIES = (REACHES, TARGETS)


def write(out: Path, family: Family, sims) -> Path:
    """Store the clean reaches of ``family`` (float32 points) in ``out / family.filename``."""
    n_frames = {s.positions.shape[0] for s in sims}
    n_points = {s.positions.shape[1] for s in sims}
    if len(n_frames) != 1 or len(n_points) != 1:
        raise ValueError("every member of a family needs the same number of frames and points")
    base = sims[0].base_rotation
    arrays = dict(
        format_version=np.array(FORMAT_VERSION),
        names=np.array([m.name for m in family.members]),
        seeds=np.array([m.seed for m in family.members]),
        times=np.stack([s.times for s in sims]),
        points=np.stack([s.positions for s in sims]).astype(np.float32),
        base_rotation=base,
        params=np.array([json.dumps(s.params, sort_keys=True) for s in sims]),
        numerics=np.array([json.dumps(s.numerics, sort_keys=True) for s in sims]),
        # The tip at the end of each reach in the base frame, from the float64 simulation.
        targets=np.stack([s.positions[-1, -1] @ s.base_rotation for s in sims]),
    )
    if family.grid is not None:
        arrays["grid"] = np.array(family.grid)
    path = Path(out) / family.filename
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)
    return path


def read(path: Path) -> dict:
    """Load a family file written by :func:`write` (no pickle) into a dict of arrays."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    version = int(arrays["format_version"])
    if version != FORMAT_VERSION:
        raise ValueError(f"{path.name}: format version {version}, this octoskill reads {FORMAT_VERSION}")
    return arrays
