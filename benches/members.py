"""The shipped family's members by name, for the benches' ``--members``."""

from __future__ import annotations

import octoskill.datasets as ds


def simulated():
    """``(name, demonstration, its noise-free twin or None)`` for every simulated reach and its
    tracker-like variant ("sim-05", "sim-05 tracked"): 32 members."""
    clean = ds.reaches()
    tracked = ds.reaches(tracked=True)
    return [(d.name, d, None) for d in clean] + [(d.name + " tracked", t, d) for d, t in zip(clean, tracked)]


def select(members, selected=None):
    """The ``members`` named in ``selected`` (a set of names; "sim-05" names both of its members); all if empty."""
    if not selected:
        return members
    return [m for m in members if m[0] in selected or m[0].split()[0] in selected]
