"""The transfer's options of the benches that run it with settings of their own (family, refinement_tuning)."""

from __future__ import annotations

import json

from octoskill.robot_transfer import MOUNTS, SCALES


def add_transfer_options(ap):
    """``--robot-model``, ``--scale`` and ``--mount`` on the argument parser ``ap``."""
    ap.add_argument("--robot-model", type=json.loads, default=None, metavar="JSON",
                    help="settings of the robot's policy model (octoskill.defaults.ROBOT_MODEL), "
                         "e.g. '{\"n_components\": 16}'")
    ap.add_argument("--scale", default="auto", type=lambda v: v if v in SCALES else float(v),
                    help="the transfer's scale: auto (default), lengths or a number")
    ap.add_argument("--mount", default="auto", choices=MOUNTS, help="the transfer's mount: auto (default) or fixed")


def robot_model_settings(args) -> dict:
    """``--robot-model`` as keyword arguments of ``octoskill.SurfaceDSGMR`` (JSON lists as tuples)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in (args.robot_model or {}).items()}
