"""Bad input to every public entry point: a clear exception that names the argument.

Every case below calls one public function or method with one bad argument
(wrong shape or dtype, NaN/inf, empty or single-frame data, K larger than
the data, impossible gains or robot parameters, bool where an int is
expected, ...) and must raise ``ValueError`` or ``TypeError`` (or
``FileNotFoundError`` / ``FileExistsError`` / ``IsADirectoryError`` where a
file is the problem, ``RuntimeError`` for a model used before ``fit``) whose
message names the argument (or the file).

The same table also runs once in a fresh interpreter
(:func:`test_table_in_subprocess`), so that an abort of the interpreter (a
segfault, a Rust panic that escapes, a failed allocation) fails a test
instead of killing the run. Cases that abort or hang are marked
``isolate`` and run one per subprocess, with a timeout.

Known bugs are cases with ``bug=...``: they run as
``xfail(strict=True)``, so a fix shows up as an XPASS failure and the mark
must then be removed.

``CASE_COUNTS`` (entry point -> number of bad-input cases) is printed by
:func:`test_case_counts` (visible with ``-s``) and by
``python tests/test_bad_input.py``.

Accepted-and-converted input is checked at the end: lists, float32, ints,
Fortran-ordered and strided arrays give bit-identical results to the C
float64 array for gmr, cc_transform, integrate and LinkChain.positions.
"""

from __future__ import annotations

import collections
import functools
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np
import octoskill as o
import octoskill.primitives as prim
import pytest
from octoskill._validation import show
from octoskill.extraction import module_ends
from octoskill.persistence import save_arrays
from octoskill.pipeline import run_demo
from sklearn.exceptions import NotFittedError

HERE = os.path.dirname(os.path.abspath(__file__))
NAN, INF = float("nan"), float("inf")


# ---------------------------------------------------------------------------
# Shared objects, built lazily (the subprocess builds its own)


class Ctx:
    """Small valid objects the cases perturb; everything is cheap to build."""

    def __init__(self, tmpdir: str):
        self.tmp = tmpdir

    def path(self, name: str) -> str:
        return os.path.join(self.tmp, name)

    def write(self, name: str, content) -> str:
        p = self.path(name)
        with open(p, "wb") as fh:
            fh.write(content.encode() if isinstance(content, str) else content)
        return p

    def npz(self, name: str, **arrays) -> str:
        p = self.path(name)
        with open(p, "wb") as fh:
            np.savez(fh, **arrays)
        return p

    @functools.cached_property
    def demo(self):
        return o.synthetic_reach(seed=0, n_frames=12, n_points=20)

    @functools.cached_property
    def arm(self):
        return o.smooth(self.demo, n_s=12, n_t=10, degree=3)

    @functools.cached_property
    def chain(self):
        return o.decompose(self.arm)

    @functools.cached_property
    def model(self):
        return prim.bend_propagation(n_links=9, n_t=10)

    @functools.cached_property
    def model_file(self):
        p = self.path("model.npz")
        if not os.path.exists(p):
            self.model.save(p)
        return p

    @functools.cached_property
    def existing(self):
        return self.write("existing.npz", b"x")

    @functools.cached_property
    def problem(self):
        return o.transfer(self.chain, random_state=0).problem

    @functools.cached_property
    def experiment(self):
        return o.run_experiment(self.problem, n_runs=1, n_init=2, n_iter=0, methods=("rwr",))

    @functools.cached_property
    def robot(self):
        return o.StiffFlop()

    params = np.array([[0.1, 0.5, 0.06], [0.2, 0.3, 0.07]])


def frames(n=3, p=4):
    """n valid frames of p points each."""
    return [np.column_stack([np.zeros(p), np.zeros(p), np.linspace(0, 0.1, p)]) for _ in range(n)]


def straight_arm(n_t=3, n_s=5):
    pts = np.zeros((n_t, n_s, 3))
    pts[:, :, 2] = np.linspace(0.0, 0.2, n_s)
    return pts


def link_x(n_t=5, n_l=3):
    x = np.zeros((n_t, n_l, 4))
    x[..., 3] = 0.01
    return x


def gmm(k=2, d=3):
    """A valid GMM: priors (k,), means (k, d), covariances (k, d, d)."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((k, d, d))
    return np.full(k, 1.0 / k), rng.standard_normal((k, d)), a @ np.swapaxes(a, 1, 2) + np.eye(d)


def call_gmr(**over):
    p, m, c = gmm()
    args = dict(priors=p, means=m, covariances=c, x=np.zeros((4, 2)), in_dims=[0, 1], out_dims=[2])
    args.update(over)
    return o.gmr(**args)


def with_cov(fn):
    """A covariance stack transformed by ``fn``."""
    c = gmm()[2].copy()
    fn(c)
    return c


# ---------------------------------------------------------------------------
# The table


@dataclass(frozen=True)
class Case:
    entry: str                      # public entry point
    label: str                      # what is wrong
    call: Callable[[Ctx], object]   # the call, given the shared objects
    exc: tuple                      # acceptable exception types
    names: str                      # substring the message must contain
    bug: str | None = None          # known bug: xfail(strict=True) with this reason
    isolate: bool = False           # may abort or hang: own subprocess with a timeout

    @property
    def id(self) -> str:
        return f"{self.entry}: {self.label}"


VT = (ValueError, TypeError)
V, T = (ValueError,), (TypeError,)
CASES: list[Case] = []


def case(entry, label, call, exc, names, bug=None, isolate=False):
    CASES.append(Case(entry, label, call, exc, names, bug, isolate))


# Demonstration --------------------------------------------------------------
E = "Demonstration"
case(E, "times str", lambda c: o.Demonstration("abc", frames()), T, "times")
case(E, "times None", lambda c: o.Demonstration(None, frames()), T, "times")
case(E, "times complex", lambda c: o.Demonstration(np.arange(3) + 1j, frames()), T, "times")
case(E, "times object array", lambda c: o.Demonstration(np.array([0, "a", 2], object), frames()), T, "times")
case(E, "times ragged", lambda c: o.Demonstration([[0, 1], [2]], frames()), T, "times")
case(E, "times 2-D", lambda c: o.Demonstration(np.zeros((3, 1)), frames()), V, "times")
case(E, "times NaN", lambda c: o.Demonstration([0, NAN, 2], frames()), V, "times")
case(E, "times inf", lambda c: o.Demonstration([0, 1, INF], frames()), V, "times")
case(E, "times empty", lambda c: o.Demonstration([], []), V, "times")
case(E, "single frame", lambda c: o.Demonstration([0.0], frames(1)), V, "times")
case(E, "two frames", lambda c: o.Demonstration([0.0, 1.0], frames(2)), V, "times")
case(E, "times repeated", lambda c: o.Demonstration([0, 1, 1], frames()), V, "times")
case(E, "times decreasing", lambda c: o.Demonstration([2, 1, 0], frames()), V, "times")
case(E, "frames str", lambda c: o.Demonstration([0, 1, 2], "abc"), T, "frames")
case(E, "frames int", lambda c: o.Demonstration([0, 1, 2], 5), T, "frames")
case(E, "frames count mismatch", lambda c: o.Demonstration([0, 1, 2], frames(4)), V, "frames")
case(E, "frame (n, 2)", lambda c: o.Demonstration([0, 1, 2], [np.zeros((4, 2))] * 3), V, "frames[0]")
case(E, "frame 1-D", lambda c: o.Demonstration([0, 1, 2], [np.zeros(3)] * 3), V, "frames[0]")
case(E, "frame inf", lambda c: o.Demonstration([0, 1, 2], frames(2) + [np.full((4, 3), INF)]), V, "frames[2]")
case(E, "frame all NaN", lambda c: o.Demonstration([0, 1, 2], [np.full((4, 3), NAN)] + frames(2)), V,
     "frames[0]")
case(E, "frame 2 points", lambda c: o.Demonstration([0, 1, 2], frames(2) + [np.zeros((2, 3))]), V, "frames[2]")
case(E, "frame empty", lambda c: o.Demonstration([0, 1, 2], frames(2) + [np.zeros((0, 3))]), V, "frames[2]")
case(E, "frame complex", lambda c: o.Demonstration([0, 1, 2], [frames(1)[0] + 1j] + frames(2)), T, "frames[0]")
case(E, "frame strings", lambda c: o.Demonstration([0, 1, 2], [[["a", "b", "c"]] * 4] * 3), T, "frames[0]")
case(E, "frame ragged", lambda c: o.Demonstration([0, 1, 2], [[[0, 0, 0], [1, 1]]] * 3), T, "frames[0]")
case(E, "name int", lambda c: o.Demonstration([0, 1, 2], frames(), name=5), T, "name")

# load_demonstration ---------------------------------------------------------
E = "load_demonstration"
CSV_OK = "t,x,y,z\n" + "".join(f"{t},0,0,{z}\n" for t in (0, 1, 2) for z in (0, 0.05, 0.1))
case(E, "path None", lambda c: o.load_demonstration(None), T, "path")
case(E, "path float", lambda c: o.load_demonstration(3.5), T, "path")
case(E, "missing file", lambda c: o.load_demonstration(c.path("missing.csv")), (FileNotFoundError,),
     "missing.csv")
case(E, "a directory", lambda c: o.load_demonstration(os.makedirs(c.path("dir.csv"), exist_ok=True)
                                                      or c.path("dir.csv")),
     (IsADirectoryError, ValueError), "dir.csv")
case(E, "unknown suffix", lambda c: o.load_demonstration(c.write("a.txt", CSV_OK)), V, "a.txt")
case(E, "no suffix", lambda c: o.load_demonstration(c.write("noext", CSV_OK)), V, "noext")
case(E, "csv empty", lambda c: o.load_demonstration(c.write("empty.csv", "")), V, "empty.csv")
case(E, "csv header only", lambda c: o.load_demonstration(c.write("hdr.csv", "t,x,y,z\n")), V, "hdr.csv")
case(E, "csv bad header", lambda c: o.load_demonstration(c.write("bh.csv", CSV_OK.replace("t,x", "a,b"))), V,
     "bh.csv")
case(E, "csv 3 columns", lambda c: o.load_demonstration(c.write("c3.csv", "t,x,y,z\n0,1,2\n")), V, "c3.csv")
case(E, "csv text value", lambda c: o.load_demonstration(c.write("tx.csv", CSV_OK + "3,a,0,0\n")), V, "tx.csv")
case(E, "csv t NaN", lambda c: o.load_demonstration(c.write("tn.csv", CSV_OK + "nan,0,0,0\n")), V, "tn.csv")
case(E, "csv t inf", lambda c: o.load_demonstration(c.write("ti.csv", CSV_OK + "inf,0,0,0\n")), V, "ti.csv")
case(E, "csv t decreasing", lambda c: o.load_demonstration(c.write("td.csv", CSV_OK + "1,0,0,0\n")), V,
     "td.csv")
case(E, "csv all NaN points", lambda c: o.load_demonstration(
    c.write("an.csv", "t,x,y,z\n" + "".join(f"{t},nan,nan,nan\n" for t in (0, 1, 2) for _ in range(3)))),
    V, "an.csv")
case(E, "csv single frame", lambda c: o.load_demonstration(
    c.write("sf.csv", "t,x,y,z\n0,0,0,0\n0,0,0,1\n0,0,0,2\n")), V, "sf.csv")
case(E, "csv 2 points per frame", lambda c: o.load_demonstration(
    c.write("p2.csv", "t,x,y,z\n" + "".join(f"{t},0,0,{z}\n" for t in (0, 1, 2) for z in (0, 1)))), V, "p2.csv")
case(E, "csv not UTF-8", lambda c: o.load_demonstration(c.write("bin.csv", b"t,x,y,z\n\xff\xfe\x00\n")), V,
     "bin.csv")
case(E, "npz garbage", lambda c: o.load_demonstration(c.write("g.npz", b"not a zip")), V, "g.npz")
case(E, "npz missing points", lambda c: o.load_demonstration(c.npz("mk.npz", t=np.arange(3.0))), V, "mk.npz")
case(E, "npz points 2-D", lambda c: o.load_demonstration(c.npz("p2d.npz", t=np.arange(3.0),
                                                              points=np.zeros((3, 4)))), V, "p2d.npz")
case(E, "npz t/points mismatch", lambda c: o.load_demonstration(
    c.npz("mm.npz", t=np.arange(4.0), points=np.zeros((3, 4, 3)))), V, "mm.npz")
case(E, "npz complex points", lambda c: o.load_demonstration(
    c.npz("cx.npz", t=np.arange(3.0), points=np.zeros((3, 4, 3)) + 1j)), V, "cx.npz")
case(E, "npz string t", lambda c: o.load_demonstration(
    c.npz("st.npz", t=np.array(["a", "b", "c"]), points=np.zeros((3, 4, 3)))), V, "st.npz")
case(E, "npz object (pickle)", lambda c: o.load_demonstration(
    c.npz("ob.npz", t=np.array([0, 1, 2], object), points=np.zeros((3, 4, 3)))), V, "ob.npz")
case(E, "npz all NaN", lambda c: o.load_demonstration(
    c.npz("nan.npz", t=np.arange(3.0), points=np.full((3, 4, 3), NAN))), V, "nan.npz")
case(E, "npz single frame", lambda c: o.load_demonstration(
    c.npz("one.npz", t=np.arange(1.0), points=np.zeros((1, 4, 3)))), V, "one.npz")
case(E, "npz empty", lambda c: o.load_demonstration(
    c.npz("e.npz", t=np.zeros(0), points=np.zeros((0, 4, 3)))), V, "e.npz")
case(E, "mat empty", lambda c: o.load_demonstration(c.write("e.mat", b"")), V, "e.mat")
case(E, "mat random bytes", lambda c: o.load_demonstration(c.write("r.mat", bytes(range(256)) * 2)), V, "r.mat")
case(E, "mat short text", lambda c: o.load_demonstration(c.write("g.mat", b"not a mat file at all")), V, "g.mat")
case(E, "name int", lambda c: o.load_demonstration(c.write("ok.csv", CSV_OK), name=5), VT, "name")

# save_demonstration ---------------------------------------------------------
E = "save_demonstration"
case(E, "demo None", lambda c: o.save_demonstration(None, c.path("s1.npz")), T, "demo")
case(E, "demo array", lambda c: o.save_demonstration(np.zeros((3, 4, 3)), c.path("s2.npz")), T, "demo")
case(E, "path None", lambda c: o.save_demonstration(c.demo, None), T, "path")
case(E, "unknown suffix", lambda c: o.save_demonstration(c.demo, c.path("s.txt")), V, "s.txt")
case(E, "file exists", lambda c: o.save_demonstration(c.demo, c.existing), (FileExistsError,), "existing.npz")
case(E, "missing directory", lambda c: o.save_demonstration(c.demo, c.path("nodir/s.csv")),
     (FileNotFoundError,), "nodir")
case(E, "overwrite str", lambda c: o.save_demonstration(c.demo, c.path("s3.csv"), overwrite="no"), T,
     "overwrite")
case(E, "overwrite int", lambda c: o.save_demonstration(c.demo, c.path("s4.csv"), overwrite=1), T, "overwrite")

# synthetic_reach ------------------------------------------------------------
E = "synthetic_reach"
for arg, bad, exc in [("seed", -1, V), ("seed", 1.5, T), ("seed", True, T), ("seed", "0", T), ("seed", None, T),
                      ("n_frames", 2, V), ("n_frames", 0, V), ("n_frames", True, T), ("n_frames", 3.0, T),
                      ("n_points", 2, V), ("n_points", -5, V), ("n_points", False, T),
                      ("duration", 0.0, V), ("duration", -1.0, V), ("duration", NAN, V), ("duration", INF, V),
                      ("duration", "1", T), ("duration", 1j, T),
                      ("arm_length", 0.0, V), ("arm_length", -0.2, V), ("arm_length", NAN, V),
                      ("arm_length", INF, V), ("noise", -0.001, V), ("noise", NAN, V), ("noise", INF, V),
                      ("dropout", 1, T), ("dropout", "yes", T), ("dropout", None, T)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: o.synthetic_reach(**{a: b}), exc, arg)

# smooth ---------------------------------------------------------------------
E = "smooth"
case(E, "demo None", lambda c: o.smooth(None), T, "demo")
case(E, "demo array", lambda c: o.smooth(np.zeros((3, 4, 3))), T, "demo")
case(E, "demo LinkChain", lambda c: o.smooth(c.chain), T, "demo")
for arg, bad, exc in [("n_s", 2, V), ("n_s", 0, V), ("n_s", True, T), ("n_s", 50.0, T), ("n_s", "50", T),
                      ("n_t", 2, V), ("n_t", -1, V), ("n_t", None, T), ("degree", 0, V), ("degree", 12, V),
                      ("degree", 3.5, T), ("degree", True, T), ("base", "x", V), ("base", None, V),
                      ("arm_length", 0.0, V), ("arm_length", -0.2, V), ("arm_length", NAN, V),
                      ("arm_length", "0.2", T)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: o.smooth(c.demo, **{a: b}), exc, arg)
case(E, "degree >= fewest points", lambda c: o.smooth(o.Demonstration(np.arange(10.0), frames(10, 4)),
                                                      degree=4), V, "degree")
case(E, "zero-length frames", lambda c: o.smooth(o.Demonstration(np.arange(10.0), [np.zeros((5, 3))] * 10),
                                                 degree=3), V, "demo")

# decompose ------------------------------------------------------------------
E = "decompose"
case(E, "arm None", lambda c: o.decompose(None), T, "arm")
case(E, "arm str", lambda c: o.decompose("arm"), T, "arm")
case(E, "arm complex", lambda c: o.decompose(straight_arm() + 0j), T, "arm")
case(E, "arm object", lambda c: o.decompose(straight_arm().astype(object)), T, "arm")
case(E, "arm 2-D", lambda c: o.decompose(np.zeros((5, 3))), V, "arm")
case(E, "arm (n, n, 2)", lambda c: o.decompose(np.zeros((3, 5, 2))), V, "arm")
case(E, "arm empty", lambda c: o.decompose(np.zeros((0, 5, 3))), V, "arm")
case(E, "arm single frame", lambda c: o.decompose(straight_arm(n_t=1)), V, "arm")
case(E, "arm 2 points", lambda c: o.decompose(straight_arm(n_s=2)), V, "arm")
case(E, "arm NaN", lambda c: o.decompose(np.where(straight_arm() > 0.1, NAN, straight_arm())), V, "arm")
case(E, "arm inf", lambda c: o.decompose(np.where(straight_arm() > 0.1, INF, straight_arm())), V, "arm")
case(E, "base not at origin", lambda c: o.decompose(straight_arm() + 0.01), V, "arm")
case(E, "repeated points", lambda c: o.decompose(np.repeat(straight_arm(), 2, axis=1)), V, "arm")
case(E, "frames 'x'", lambda c: o.decompose(straight_arm(), frames="x"), V, "frames")
case(E, "frames None", lambda c: o.decompose(straight_arm(), frames=None), V, "frames")
case(E, "base_rotation (2, 2)", lambda c: o.decompose(straight_arm(), base_rotation=np.eye(2)), V,
     "base_rotation")
case(E, "base_rotation scaled", lambda c: o.decompose(straight_arm(), base_rotation=2 * np.eye(3)), V,
     "base_rotation")
case(E, "base_rotation NaN", lambda c: o.decompose(straight_arm(), base_rotation=np.full((3, 3), NAN)), V,
     "base_rotation")
case(E, "base_rotation str", lambda c: o.decompose(straight_arm(), base_rotation="eye"), T, "base_rotation")
case(E, "link folds back by pi", lambda c: o.decompose(
    np.stack([np.array([[0, 0, 0], [0, 0, 1], [0, 0, 0.5], [0, 0, 0.2]], float)] * 3)), V, "arm")
case(E, "base_rotation opposes first link", lambda c: o.decompose(
    straight_arm(), base_rotation=np.diag([1.0, -1.0, -1.0])), V, "base_rotation")

# LinkChain ------------------------------------------------------------------
E = "LinkChain"
case(E, "x None", lambda c: o.LinkChain(None), T, "x")
case(E, "x str", lambda c: o.LinkChain("x"), T, "x")
case(E, "x complex", lambda c: o.LinkChain(link_x() + 1j), T, "x")
case(E, "x object", lambda c: o.LinkChain(link_x().astype(object)), T, "x")
case(E, "x 2-D", lambda c: o.LinkChain(np.zeros((5, 4))), V, "x")
case(E, "x last axis 3", lambda c: o.LinkChain(np.zeros((5, 3, 3))), V, "x")
case(E, "x single time step", lambda c: o.LinkChain(link_x(n_t=1)), V, "x")
case(E, "x no links", lambda c: o.LinkChain(np.zeros((5, 0, 4))), V, "x")
case(E, "x NaN", lambda c: o.LinkChain(np.where(link_x() == 0, NAN, 0.01)), V, "x")
case(E, "x inf", lambda c: o.LinkChain(np.where(link_x() == 0, INF, 0.01)), V, "x")
case(E, "base_rotation (3,)", lambda c: o.LinkChain(link_x(), np.ones(3)), V, "base_rotation")
case(E, "base_rotation reflection", lambda c: o.LinkChain(link_x(), np.diag([1.0, 1.0, -1.0])), V,
     "base_rotation")
case(E, "base_rotation not orthonormal", lambda c: o.LinkChain(link_x(), np.ones((3, 3))), V, "base_rotation")
case(E, "base_rotation inf", lambda c: o.LinkChain(link_x(), np.full((3, 3), INF)), V, "base_rotation")
case(E, "duration -1", lambda c: o.LinkChain(link_x(), duration=-1.0), V, "duration")
case(E, "duration NaN", lambda c: o.LinkChain(link_x(), duration=NAN), V, "duration")
case(E, "duration 'abc'", lambda c: o.LinkChain(link_x(), duration="abc"), VT, "duration")
case(E, "duration '2'", lambda c: o.LinkChain(link_x(), duration="2"), T, "duration")
case(E, "frames 'x'", lambda c: o.LinkChain(link_x(), frames="x"), V, "frames")
case(E, "negative link length", lambda c: o.LinkChain(-link_x()), V, "x")
E = "LinkChain.positions"
case(E, "return_frames str", lambda c: o.LinkChain(link_x()).positions(return_frames="yes"), T, "return_frames")
case(E, "return_frames int", lambda c: o.LinkChain(link_x()).positions(return_frames=1), T, "return_frames")
case(E, "x edited to NaN", lambda c: (lambda ch: (ch.x.__setitem__((0, 0, 0), NAN), ch.positions()))(
    o.LinkChain(link_x())), V, "x")

# DSGMR (constructor parameters, checked by fit) -----------------------------
E = "DSGMR"
for arg, bad, exc in [("n_components", 0, V), ("n_components", -3, V), ("n_components", 2.5, T),
                      ("n_components", True, T), ("n_components", "aic", V), ("n_components", None, T),
                      ("kp", 0.0, V), ("kp", -600.0, V), ("kp", NAN, V), ("kp", INF, V), ("kp", True, T),
                      ("kp", "600", V), ("kp", None, T), ("kv", -1.0, V), ("kv", NAN, V), ("kv", "x", T),
                      ("initial", "x", V), ("initial", None, V), ("n_init", 0, V), ("n_init", True, T),
                      ("selection", "bic", V), ("max_components", 0, V), ("max_components", 1.5, T),
                      ("reg_covar", 0.0, V), ("reg_covar", -1e-6, V), ("reg_covar", NAN, V),
                      ("random_state", "x", T), ("random_state", 1.5, T)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: o.DSGMR(**{a: b}).fit(c.chain), exc, arg)
case(E, "K larger than the data", lambda c: o.DSGMR(10_000).fit(c.chain), V, "n_components")
case(E, "kp=1e30 (sub-steps)", lambda c: o.DSGMR(3, kp=1e30, n_init=2).fit(c.chain), V, "kp", isolate=True)
E = "DSGMR.fit"
case(E, "chain None", lambda c: o.DSGMR(3).fit(None), T, "chain")
case(E, "chain str", lambda c: o.DSGMR(3).fit("chain"), T, "chain")
case(E, "surfaces for a link-chain model", lambda c: o.DSGMR(3).fit(link_x()), T, "LinkChain")
case(E, "chains of different grids", lambda c: o.DSGMR(3).fit([c.chain, o.LinkChain(c.chain.x[:, :10], c.chain.base_rotation)]), V, "grid")
case(E, "chains in different base frames", lambda c: o.DSGMR(3).fit(
    [c.chain, o.LinkChain(c.chain.x, np.eye(3))]), V, "base frames")
case(E, "context of the wrong length", lambda c: o.DSGMR(3).fit([c.chain, c.chain], context=np.zeros((3, 2))), V,
     "context")
case(E, "context 'tip'", lambda c: o.DSGMR(3).fit([c.chain, c.chain], context="tip"), V, "context")
case(E, "context NaN", lambda c: o.DSGMR(3).fit([c.chain, c.chain], context=[[0.0], [NAN]]), V, "context")
case(E, "empty list", lambda c: o.DSGMR(3).fit([]), V, "chain")
E = "SurfaceDSGMR.fit"
case(E, "chain list", lambda c: o.SurfaceDSGMR(3).fit(link_x().tolist()), T, "chain")
case(E, "chain complex", lambda c: o.SurfaceDSGMR(3).fit(link_x() + 1j), T, "chain")
case(E, "chain 2-D", lambda c: o.SurfaceDSGMR(3).fit(np.zeros((10, 4))), V, "chain")
case(E, "chain NaN", lambda c: o.SurfaceDSGMR(3).fit(np.full((10, 5, 4), NAN)), V, "chain")
case(E, "chain inf", lambda c: o.SurfaceDSGMR(3).fit(np.full((10, 5, 4), INF)), V, "chain")
case(E, "chain empty", lambda c: o.SurfaceDSGMR(3).fit(np.zeros((0, 5, 4))), V, "chain")
case(E, "chain single frame", lambda c: o.SurfaceDSGMR(3).fit(np.zeros((1, 5, 4))), V, "chain")
case(E, "chain 2 frames", lambda c: o.SurfaceDSGMR(3).fit(np.zeros((2, 5, 4))), V, "chain")
case(E, "K larger than the data", lambda c: o.SurfaceDSGMR(200).fit(np.random.default_rng(0).random((5, 5, 2))), V,
     "n_components")
E = "DSGMR.attractor"
case(E, "not fitted", lambda c: o.DSGMR().attractor(0.5, 0.5), (NotFittedError,), "fit")
case(E, "s and t do not broadcast", lambda c: c.model.attractor([0.1, 0.2], [0.1, 0.2, 0.3]), V, "s and t")
case(E, "cov_mode 'x'", lambda c: c.model.attractor(0.5, 0.5, cov_mode="x"), V, "cov_mode")
case(E, "s NaN", lambda c: c.model.attractor(NAN, 0.5), V, "s")
case(E, "t inf", lambda c: c.model.attractor(0.5, INF), V, "t")
case(E, "s None", lambda c: c.model.attractor(None, 0.5), VT, "s")
# "s must": the current message, "s and t must broadcast together", names s but is wrong.
case(E, "s str", lambda c: c.model.attractor("a", 0.5), VT, "s must")
case(E, "s complex", lambda c: c.model.attractor(0.5 + 1j, 0.5), T, "s")
E = "DSGMR.reproduce"
case(E, "not fitted", lambda c: o.DSGMR().reproduce(), (NotFittedError,), "fit")
case(E, "context for a model without one", lambda c: c.model.reproduce(context=[0.1, 0.0, 0.1]), V, "context")
case(E, "x0 of the wrong shape", lambda c: c.model.reproduce(x0=np.zeros((3, 4))), V, "x0")
case(E, "x0 NaN", lambda c: c.model.reproduce(x0=np.full(c.model.x0_.shape, NAN)), V, "x0")
case(E, "v0 without x0", lambda c: c.model.reproduce(v0=c.model.v0_), V, "v0")
E = "reach_target"
case(E, "an array", lambda c: o.reach_target(link_x()), T, "LinkChain")
case(E, "None", lambda c: o.reach_target(None), T, "LinkChain")
case(E, "initial 'x'", lambda c: c.model.reproduce(initial="x"), V, "initial")
case(E, "initial 3", lambda c: c.model.reproduce(initial=3), V, "initial")
E = "DSGMR.save"
case(E, "not fitted", lambda c: o.DSGMR().save(c.path("unfitted.npz")), (NotFittedError,), "fit")
case(E, "suffix not .npz", lambda c: c.model.save(c.path("m.txt")), V, "path")
case(E, "file exists", lambda c: c.model.save(c.existing), (FileExistsError,), "existing.npz")
case(E, "missing directory", lambda c: c.model.save(c.path("nodir/m.npz")), (FileNotFoundError,), "nodir")
case(E, "path None", lambda c: c.model.save(None), T, "path")
case(E, "overwrite 'no'", lambda c: c.model.save(c.model_file, overwrite="no"), T, "overwrite")
E = "DSGMR.load"
case(E, "missing file", lambda c: o.DSGMR.load(c.path("missing.npz")), (FileNotFoundError,), "missing.npz")
case(E, "garbage", lambda c: o.DSGMR.load(c.write("garbage.npz", b"\x00" * 64)), V, "garbage.npz")
case(E, "a demonstration file", lambda c: o.DSGMR.load(c.npz("demo.npz", t=np.arange(3.0),
                                                             points=np.zeros((3, 4, 3)))), V, "demo.npz")
case(E, "edited file", lambda c: o.DSGMR.load(c.npz("edited.npz", **{
    **dict(np.load(c.model_file)), "priors": 2 * np.load(c.model_file)["priors"]})), V, "edited.npz")
case(E, "another kind", lambda c: o.DSGMR.load(save_arrays(c.path("kind.npz"), "RobotPolicy", {}, {},
                                                           overwrite=True)), V, "kind.npz")
case(E, "newer format", lambda c: o.DSGMR.load(c.npz("newer.npz", **{
    **dict(np.load(c.model_file)), "__version__": np.array(99)})), V, "newer")
case(E, "path None", lambda c: o.DSGMR.load(None), T, "path")

# GaussianMixture (scikit-learn's checks, the native E and M steps) ------------
E = "GaussianMixture"
_GM_X = np.random.default_rng(0).normal(size=(50, 3))
for arg, bad in [("n_components", 0), ("covariance_type", "diag"), ("reg_covar", -1.0), ("tol", -1.0),
                 ("n_init", 0), ("init_params", "x"), ("weights_init", [0.5, 0.6]),
                 ("means_init", np.zeros((3, 2)))]:
    case(E, f"{arg}={show(bad)}", lambda c, a=arg, b=bad: o.GaussianMixture(**{"n_components": 2, a: b}).fit(_GM_X),
         V, {"weights_init": "weights", "means_init": "means"}.get(arg, arg))
case(E, "X NaN", lambda c: o.GaussianMixture(2).fit(np.full((50, 3), NAN)), V, "NaN")
case(E, "X one sample", lambda c: o.GaussianMixture(2).fit(np.zeros((1, 3))), V, "sample")
case(E, "X empty", lambda c: o.GaussianMixture(2).fit(np.zeros((0, 3))), V, "sample")
case(E, "predict before fit", lambda c: o.GaussianMixture(2).predict(_GM_X), (NotFittedError,), "fit")

# gmr ------------------------------------------------------------------------
E = "gmr"
for label, over, exc, arg in [
    ("priors str", dict(priors="ab"), T, "priors"),
    ("priors complex", dict(priors=np.array([0.5, 0.5]) + 0j), T, "priors"),
    ("priors object", dict(priors=np.array([0.5, None], object)), T, "priors"),
    ("priors 2-D", dict(priors=np.full((2, 1), 0.5)), V, "priors"),
    ("priors empty", dict(priors=np.zeros(0)), V, "priors"),
    ("priors NaN", dict(priors=[0.5, NAN]), V, "priors"),
    ("priors negative", dict(priors=[1.5, -0.5]), V, "priors"),
    ("priors all zero", dict(priors=[0.0, 0.0]), V, "priors"),
    ("means 1-D", dict(means=np.zeros(3)), V, "means"),
    ("means wrong K", dict(means=np.zeros((3, 3))), V, "means"),
    ("means NaN", dict(means=np.full((2, 3), NAN)), V, "means"),
    ("means inf", dict(means=np.full((2, 3), INF)), V, "means"),
    ("means str", dict(means=[["a"] * 3] * 2), T, "means"),
    ("covariances wrong shape", dict(covariances=np.stack([np.eye(2)] * 2)), V, "covariances"),
    ("covariances 2-D", dict(covariances=np.eye(3)), V, "covariances"),
    ("covariances NaN", dict(covariances=with_cov(lambda c: c.__setitem__((0, 0, 0), NAN))), V, "covariances"),
    ("covariances inf", dict(covariances=with_cov(lambda c: c.__setitem__((1, 2, 2), INF))), V, "covariances"),
    ("covariances complex", dict(covariances=gmm()[2] + 0j), T, "covariances"),
    ("covariances non-symmetric", dict(covariances=with_cov(lambda c: c.__setitem__((0, 0, 1), c[0, 0, 1] + 1))),
     V, "covariances"),
    ("covariances non-symmetric cross block",
     dict(covariances=with_cov(lambda c: c.__setitem__((1, 0, 2), c[1, 0, 2] + 1))), V, "covariances"),
    ("covariances non-symmetric output block", dict(covariances=np.stack([np.eye(3), [[1, 0, 0], [0, 1, 0.5], [0, 0.4, 1]]])),
     V, "covariances"),
    ("covariances singular (zeros)", dict(covariances=np.zeros((2, 3, 3))), V, "covariances"),
    ("covariances singular input block", dict(covariances=np.stack([np.diag([1.0, 0.0, 1.0])] * 2)), V,
     "covariances"),
    ("covariances indefinite", dict(covariances=np.stack([np.diag([1.0, -1.0, 1.0])] * 2)), V, "covariances"),
    ("x wrong width", dict(x=np.zeros((4, 3))), V, "x"),
    ("x 3-D", dict(x=np.zeros((4, 2, 1))), V, "x"),
    ("x NaN", dict(x=[[0.0, NAN]]), V, "x"),
    ("x inf", dict(x=[[0.0, -INF]]), V, "x"),
    ("x empty", dict(x=np.zeros((0, 2))), V, "x"),
    ("x str", dict(x="x"), T, "x"),
    ("x complex", dict(x=np.zeros((4, 2)) + 1j), T, "x"),
    ("in_dims empty", dict(in_dims=[]), V, "in_dims"),
    ("in_dims out of range", dict(in_dims=[0, 5]), V, "in_dims"),
    ("in_dims negative", dict(in_dims=[-1, 0]), V, "in_dims"),
    ("in_dims repeated", dict(in_dims=[0, 0]), V, "in_dims"),
    ("in_dims float", dict(in_dims=[0.0, 1.0]), T, "in_dims"),
    ("in_dims bool", dict(in_dims=[False, True]), T, "in_dims"),
    ("in_dims str", dict(in_dims="01"), T, "in_dims"),
    ("out_dims overlaps in_dims", dict(out_dims=[1]), V, "out_dims"),
    ("out_dims out of range", dict(out_dims=[3]), V, "out_dims"),
    ("out_dims None", dict(out_dims=None), T, "out_dims"),
    ("cov_mode 'x'", dict(cov_mode="x"), V, "cov_mode"),
]:
    case(E, label, lambda c, kw=over: call_gmr(**kw), exc, arg)

# attractor / integrate ------------------------------------------------------
E = "attractor"
for label, args, kw, exc, arg in [
    ("x str", ("x", 0.1, 100.0), {}, T, "x"), ("x None", (None, 0.1, 100.0), {}, T, "x"),
    ("x complex", (np.zeros((5, 2)) + 1j, 0.1, 100.0), {}, T, "x"),
    ("x object", (np.zeros((5, 2), object), 0.1, 100.0), {}, T, "x"),
    ("x scalar", (1.0, 0.1, 100.0), {}, V, "x"), ("x single step", (np.zeros((1, 3)), 0.1, 100.0), {}, V, "x"),
    ("x empty", (np.zeros((0, 3)), 0.1, 100.0), {}, V, "x"),
    ("x no channels", (np.zeros((5, 0)), 0.1, 100.0), {}, V, "x"),
    ("x NaN", (np.full((5, 2), NAN), 0.1, 100.0), {}, V, "x"),
    ("x inf", (np.full((5, 2), INF), 0.1, 100.0), {}, V, "x"),
    ("dt 0", (np.zeros((5, 2)), 0.0, 100.0), {}, V, "dt"), ("dt -0.1", (np.zeros((5, 2)), -0.1, 100.0), {}, V, "dt"),
    ("dt NaN", (np.zeros((5, 2)), NAN, 100.0), {}, V, "dt"), ("dt True", (np.zeros((5, 2)), True, 100.0), {}, T, "dt"),
    ("dt str", (np.zeros((5, 2)), "0.1", 100.0), {}, T, "dt"),
    ("kp 0", (np.zeros((5, 2)), 0.1, 0.0), {}, V, "kp"), ("kp -1", (np.zeros((5, 2)), 0.1, -1.0), {}, V, "kp"),
    ("kp inf", (np.zeros((5, 2)), 0.1, INF), {}, V, "kp"), ("kp None", (np.zeros((5, 2)), 0.1, None), {}, T, "kp"),
    ("kp True", (np.zeros((5, 2)), 0.1, True), {}, T, "kp"),
    ("kv -1", (np.zeros((5, 2)), 0.1, 100.0), dict(kv=-1.0), V, "kv"),
    ("kv NaN", (np.zeros((5, 2)), 0.1, 100.0), dict(kv=NAN), V, "kv"),
    ("kv str", (np.zeros((5, 2)), 0.1, 100.0), dict(kv="20"), T, "kv"),
]:
    case(E, label, lambda c, a=args, k=kw: o.attractor(*a, **k), exc, arg)
E = "integrate"
Y = np.zeros((5, 2))
for label, args, kw, exc, arg in [
    ("y str", ("y", 0.1, 100.0), {}, T, "y"), ("y complex", (Y + 1j, 0.1, 100.0), {}, T, "y"),
    ("y object", (Y.astype(object), 0.1, 100.0), {}, T, "y"),
    ("y scalar", (0.0, 0.1, 100.0), {}, V, "y"), ("y single step", (np.zeros((1, 2)), 0.1, 100.0), {}, V, "y"),
    ("y empty", (np.zeros((0, 2)), 0.1, 100.0), {}, V, "y"),
    ("y NaN", (np.full((5, 2), NAN), 0.1, 100.0), {}, V, "y"),
    ("y inf", (np.full((5, 2), -INF), 0.1, 100.0), {}, V, "y"),
    ("dt 0", (Y, 0.0, 100.0), {}, V, "dt"), ("dt inf", (Y, INF, 100.0), {}, V, "dt"),
    ("dt True", (Y, True, 100.0), {}, T, "dt"),
    ("kp -1", (Y, 0.1, -1.0), {}, V, "kp"), ("kp NaN", (Y, 0.1, NAN), {}, V, "kp"),
    ("kp str", (Y, 0.1, "100"), {}, T, "kp"), ("kv -1", (Y, 0.1, 100.0), dict(kv=-1.0), V, "kv"),
    ("x0 wrong shape", (Y, 0.1, 100.0), dict(x0=np.zeros(3)), V, "x0"),
    ("x0 NaN", (Y, 0.1, 100.0), dict(x0=[NAN, 0.0]), V, "x0"),
    ("x0 str", (Y, 0.1, 100.0), dict(x0="x0"), T, "x0"),
    ("x0 wrong length for 1-D y", (np.zeros(5), 0.1, 100.0), dict(x0=np.zeros(3)), V, "x0"),
    ("v0 wrong shape", (Y, 0.1, 100.0), dict(v0=np.zeros((2, 1))), V, "v0"),
    ("v0 inf", (Y, 0.1, 100.0), dict(v0=[INF, 0.0]), V, "v0"),
    ("substeps 0", (Y, 0.1, 100.0), dict(substeps=0), V, "substeps"),
    ("substeps -1", (Y, 0.1, 100.0), dict(substeps=-1), V, "substeps"),
    ("substeps True", (Y, 0.1, 100.0), dict(substeps=True), T, "substeps"),
    ("substeps 2.5", (Y, 0.1, 100.0), dict(substeps=2.5), T, "substeps"),
    ("substeps str", (Y, 0.1, 100.0), dict(substeps="4"), T, "substeps"),
]:
    case(E, label, lambda c, a=args, k=kw: o.integrate(*a, **k), exc, arg)
case(E, "substeps 10**30", lambda c: o.integrate(Y, 0.1, 100.0, substeps=10**30), V, "substeps")
case(E, "dt 1e300 (automatic sub-steps)", lambda c: o.integrate(Y, 1e300, 1.0), V, "dt", isolate=True)
case(E, "kp 1e300 (automatic sub-steps)", lambda c: o.integrate(Y, 0.1, 1e300), V, "kp", isolate=True)
case(E, "kv 1e300 (automatic sub-steps)", lambda c: o.integrate(Y, 0.1, 1.0, kv=1e300), V, "kv", isolate=True)

# cc_transform ---------------------------------------------------------------
E = "cc_transform"
for label, args, exc, arg in [
    ("alpha str", ("a", 0.1, 0.05), T, "alpha"), ("alpha None", (None, 0.1, 0.05), T, "alpha"),
    ("alpha complex", (1j, 0.1, 0.05), T, "alpha"), ("alpha object", (np.array([0.1, None]), 0.1, 0.05), T, "alpha"),
    ("alpha NaN", (NAN, 0.1, 0.05), V, "alpha"), ("alpha inf", ([0.0, INF], 0.1, 0.05), V, "alpha"),
    ("beta NaN", (0.0, [0.1, NAN], 0.05), V, "beta"), ("beta str", (0.0, "b", 0.05), T, "beta"),
    ("beta ragged", (0.0, [[0.1], [0.1, 0.2]], 0.05), T, "beta"),
    ("length inf", (0.0, 0.1, INF), V, "length"), ("length complex", (0.0, 0.1, 0.05 + 0j), T, "length"),
    ("shapes do not broadcast", (np.zeros(2), np.zeros(3), 0.05), V, "broadcast"),
]:
    case(E, label, lambda c, a=args: o.cc_transform(*a), exc, arg)

# StiffFlop and its methods --------------------------------------------------
E = "StiffFlop"
for arg, bad, exc in [("n_modules", 0, V), ("n_modules", -1, V), ("n_modules", True, T), ("n_modules", 2.0, T),
                      ("n_modules", "2", T), ("n_modules", None, T), ("module_length", 0.0, V),
                      ("module_length", -0.05, V), ("module_length", NAN, V), ("module_length", INF, V),
                      ("module_length", "0.05", T), ("max_stretch", 0.5, V), ("max_stretch", NAN, V),
                      ("max_stretch", -1.8, V), ("max_bending", 0.0, V), ("max_bending", -1.0, V),
                      ("max_bending", 4.0, V), ("max_bending", NAN, V), ("max_bending", True, T),
                      ("diameter", 0.0, V), ("diameter", -0.04, V), ("diameter", INF, V)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: o.StiffFlop(**{a: b}), exc, arg)
BAD_PARAMS = [("params (2, 4)", np.zeros((2, 4)), V), ("params (3, 3) for 2 modules", np.zeros((3, 3)), V),
              ("params 1-D", np.zeros(6), V), ("params scalar", 0.0, V), ("params empty", np.zeros((0, 2, 3)), V),
              ("params NaN", np.full((2, 3), NAN), V), ("params inf", np.full((2, 3), INF), V),
              ("params str", "params", T), ("params complex", np.zeros((2, 3)) + 1j, T),
              ("params object", np.zeros((2, 3), object), T)]
for meth in ("project", "tip", "backbone", "within_limits"):
    for label, bad, exc in BAD_PARAMS:
        case(f"StiffFlop.{meth}", label, lambda c, m=meth, b=bad: getattr(c.robot, m)(b), exc, "params")
E = "StiffFlop.backbone"
case(E, "per_module 0", lambda c: c.robot.backbone(c.params, per_module=0), V, "per_module")
case(E, "per_module True", lambda c: c.robot.backbone(c.params, per_module=True), T, "per_module")
case(E, "per_module 2.5", lambda c: c.robot.backbone(c.params, per_module=2.5), T, "per_module")
case(E, "per_module 10**30", lambda c: c.robot.backbone(c.params, per_module=10**30), V, "per_module")
case(E, "per_module 2**62", lambda c: c.robot.backbone(c.params, per_module=2**62), V, "per_module")
case(E, "per_module 10**11", lambda c: c.robot.backbone(c.params, per_module=10**11), V, "per_module", isolate=True)
E = "StiffFlop.nearest_reachable"
for label, bad, exc in [("points 1-D", np.zeros(3), V), ("points (2, 2)", np.zeros((2, 2)), V),
                        ("points NaN", np.full((1, 3), NAN), V), ("points str", "points", T)]:
    case(E, label, lambda c, b=bad: c.robot.nearest_reachable(b), exc, "points")
case(E, "atol -1", lambda c: c.robot.nearest_reachable(np.zeros((1, 3)), atol=-1.0), V, "atol")
case(E, "starts 0", lambda c: c.robot.nearest_reachable(np.zeros((1, 3)), starts=0), V, "starts")
for label, bad, exc in [("x0 (3,)", np.zeros(3), V), ("x0 NaN", np.full((2, 2, 3), NAN), V),
                        ("x0 for one of two points", np.zeros((1, 2, 3)), V), ("x0 str", "x0", T)]:
    case(E, label, lambda c, b=bad: c.robot.nearest_reachable(np.zeros((2, 3)), x0=b), exc, "x0")

# transfer -------------------------------------------------------------------
E = "transfer"
case(E, "chain None", lambda c: o.transfer(None), T, "chain_or_model")
case(E, "chain array", lambda c: o.transfer(c.chain.x), T, "chain_or_model")
case(E, "context with a chain", lambda c: o.transfer(c.chain, context=[0.1, 0.0, 0.1]), V, "context")
case(E, "context for a model without one", lambda c: o.transfer(c.model, context=[0.1, 0.0, 0.1]), V, "context")
case(E, "robot str", lambda c: o.transfer(c.chain, "stiff-flop"), T, "robot")
case(E, "robot int", lambda c: o.transfer(c.chain, 2), T, "robot")
case(E, "fewer links than modules", lambda c: o.transfer(o.LinkChain(link_x(n_l=2)), o.StiffFlop(3)), V, "chain")
for arg, bad, exc in [("method", "x", V), ("method", None, V), ("scale", "x", V), ("scale", -1.0, V),
                      ("scale", 0.0, V), ("scale", NAN, V), ("scale", True, T), ("policy_model", "em", T),
                      ("policy_model", o.DSGMR, T), ("gamma", 0.0, V), ("gamma", -30.0, V), ("gamma", NAN, V),
                      ("n_links", 1, V),
                      ("n_links", 2.5, T), ("random_state", "x", T), ("mount", "tilted", V), ("mount", None, T),
                      ("mount", np.eye(2), V), ("mount", 2 * np.eye(3), V), ("mount", -np.eye(3), V),
                      ("mount", np.full((3, 3), NAN), V), ("continuity", -0.1, V), ("continuity", NAN, V),
                      ("continuity", True, T), ("continuity", "x", T)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: o.transfer(c.chain, **{a: b}), exc, arg)
case(E, "continuity with the chord extraction", lambda c: o.transfer(c.chain, method="chord", continuity=0.1), V,
     "continuity applies to method='tip'")
E = "extraction.module_ends"
for args, exc, name in [((3, 4), V, "n_modules"), ((0, 1), V, "n_links"), ((5, 0), V, "n_modules"),
                        ((5.5, 2), T, "n_links"), ((5, True), T, "n_modules")]:
    case(E, f"module_ends{args!r}", lambda c, a=args: module_ends(*a), exc, name)
case(E, "gamma='x'", lambda c: o.transfer(c.chain, gamma="x"), VT, "gamma")
for arg, bad, exc in [("n_components", 0, V), ("n_components", True, T), ("n_components", 10_000, V),
                      ("kp", 0.0, V), ("kp", -1.0, V)]:
    case(E, f"policy model with {arg}={bad!r}",
         lambda c, a=arg, b=bad: o.transfer(c.chain, policy_model=o.SurfaceDSGMR(**{a: b})), exc, arg)
E = "RefinementProblem.rollouts"
for label, bad, exc in [("policies wrong width", lambda c: np.zeros((2, c.problem.n_params + 1)), V),
                        ("policies 3-D", lambda c: np.zeros((2, 1, c.problem.n_params)), V),
                        ("policies empty", lambda c: np.zeros((0, c.problem.n_params)), V),
                        ("policies NaN", lambda c: np.full((2, c.problem.n_params), NAN), V),
                        ("policies inf", lambda c: np.full((1, c.problem.n_params), INF), V),
                        ("policies str", lambda c: "policies", T),
                        ("policies complex", lambda c: c.problem.policy0 + 1j, T)]:
    case(E, label, lambda c, b=bad: c.problem.rollouts(b(c)), exc, "policies")
E = "RefinementProblem.motion"
case(E, "policy wrong length", lambda c: c.problem.motion(np.zeros(3)), V, "policy")
case(E, "policy NaN", lambda c: c.problem.motion(np.full(c.problem.n_params, NAN)), V, "policy")
E = "RefinementProblem.basis"
case(E, "policy wrong length", lambda c: c.problem.basis(np.zeros(3)), V, "policy")
case(E, "policy NaN", lambda c: c.problem.basis(np.full(c.problem.n_params, NAN)), V, "policy")
case(E, "policy str", lambda c: c.problem.basis("policy"), T, "policy")
E = "RefinementProblem.imitate"
case(E, "motion wrong shape", lambda c: c.problem.imitate(np.zeros((3, 2, 3))), V, "motion")
case(E, "motion NaN", lambda c: c.problem.imitate(np.full((c.problem.n_t, c.problem.n_modules, 3), NAN)), V,
     "motion")
case(E, "motion str", lambda c: c.problem.imitate("motion"), T, "motion")
case(E, "policy wrong length", lambda c: c.problem.imitate(np.zeros((c.problem.n_t, c.problem.n_modules, 3)),
                                                           np.zeros(3)), V, "policy")
E = "RefinementProblem.with_gamma"
case(E, "gamma 0", lambda c: c.problem.with_gamma(0.0), V, "gamma")
case(E, "gamma NaN", lambda c: c.problem.with_gamma(NAN), V, "gamma")
case(E, "gamma None", lambda c: c.problem.with_gamma(None), T, "gamma")
case(E, "gamma 'x'", lambda c: c.problem.with_gamma("x"), T, "gamma")
E = "RefinementProblem"
for label, bad in [("refined too short", lambda p: np.ones(3, bool)),
                   ("refined not boolean", lambda p: np.ones(p.n_params)),
                   ("refined marks nothing", lambda p: np.zeros(p.n_params, bool))]:
    case(E, label, lambda c, b=bad: c.problem._replace(refined=b(c.problem)), V, "refined")

E = "RobotPolicy"
case(E, "problem None", lambda c: o.RobotPolicy(None), T, "problem")
case(E, "problem str", lambda c: o.RobotPolicy("problem"), T, "problem")
case(E, "policy wrong length", lambda c: o.RobotPolicy(c.problem, np.zeros(3)), V, "policy")
case(E, "policy NaN", lambda c: o.RobotPolicy(c.problem, np.full(c.problem.n_params, NAN)), V, "policy")
case(E, "policy str", lambda c: o.RobotPolicy(c.problem, "policy"), T, "policy")
case(E, "meta list", lambda c: o.RobotPolicy(c.problem, meta=[1]), T, "meta")
case(E, "meta array value", lambda c: o.RobotPolicy(c.problem, meta={"a": np.zeros(2)}), T, "meta")
case(E, "octopus array", lambda c: o.RobotPolicy(c.problem, octopus=c.chain.x), T, "octopus")
case(E, "params wrong shape", lambda c: o.RobotPolicy(c.problem, params=np.zeros((4, 3, 3))), V, "params")
case(E, "params NaN", lambda c: o.RobotPolicy(c.problem, params=np.full((4, 2, 3), NAN)), V, "params")
E = "RobotPolicy.save"
case(E, "suffix not .npz", lambda c: o.RobotPolicy(c.problem).save(c.path("p.txt")), V, "path")
case(E, "file exists", lambda c: o.RobotPolicy(c.problem).save(c.existing), (FileExistsError,), "existing.npz")
case(E, "missing directory", lambda c: o.RobotPolicy(c.problem).save(c.path("nodir/p.npz")),
     (FileNotFoundError,), "nodir")
E = "RobotPolicy.load"
case(E, "missing file", lambda c: o.RobotPolicy.load(c.path("missing.npz")), (FileNotFoundError,), "missing.npz")
case(E, "garbage", lambda c: o.RobotPolicy.load(c.write("pgarbage.npz", b"PK\x03\x04" + b"\x00" * 60)), V,
     "pgarbage.npz")
case(E, "a DSGMR file", lambda c: o.RobotPolicy.load(c.model_file), V, "model.npz")

# refine / run_experiment ----------------------------------------------------
E = "refine"
case(E, "problem None", lambda c: o.refine(None), T, "problem")
case(E, "problem str", lambda c: o.refine("problem"), T, "problem")
for arg, bad, exc in [("method", "x", V), ("method", None, V), ("n_init", 1, V), ("n_init", 0, V),
                      ("n_init", True, T), ("n_init", 2.5, T), ("n_iter", -1, V), ("n_iter", True, T),
                      ("n_best", 1, V), ("n_best", 2.0, T), ("sigma_init", 0.0, V), ("sigma_init", -0.1, V),
                      ("sigma_init", NAN, V), ("sigma_init", "0.1", T), ("sigma0", -0.01, V), ("sigma0", INF, V),
                      ("eigen_scale", "own", V), ("eigen_scale", 1, V)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: o.refine(c.problem, **{a: b}), exc, arg)
for bad in ("x", -1, 1.5):
    case(E, f"random_state={bad!r}", lambda c, b=bad: o.refine(c.problem, n_init=2, n_iter=0, random_state=b),
         VT, "random_state")
case(E, "anneal='no'", lambda c: o.refine(c.problem, n_init=2, n_iter=0, anneal="no"), T, "anneal")
case("RefinementProblem.exploration_scale", "eigen_scale='own'", lambda c: c.problem.exploration_scale("own"), V,
     "eigen_scale")
E = "run_experiment"
case(E, "problem str", lambda c: o.run_experiment("problem", n_runs=1), T, "problem")
for arg, bad, exc in [("n_runs", 0, V), ("n_runs", True, T), ("n_runs", 2.5, T), ("methods", ["x"], V),
                      ("methods", "x", V), ("methods", [None], V), ("batch_size", 0, V), ("n_init", 1, V),
                      ("n_iter", -1, V), ("sigma_init", -1.0, V)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: o.run_experiment(c.problem, **{"n_runs": 1, a: b}), exc, arg)
case(E, "unknown keyword", lambda c: o.run_experiment(c.problem, n_runs=1, bogus=1), T, "bogus")
case(E, "random_state='x'", lambda c: o.run_experiment(c.problem, n_runs=1, random_state="x"), VT,
     "random_state")
case(E, "n_jobs='x'", lambda c: o.run_experiment(c.problem, n_runs=1, n_jobs="x"), VT, "n_jobs")
case(E, "methods=[]", lambda c: o.run_experiment(c.problem, n_runs=1, n_init=2, n_iter=0, methods=[]), V,
     "methods")
E = "ExperimentResult.errors"
case(E, "unknown method", lambda c: c.experiment.errors("x"), V, "method")

# ArmMotion ------------------------------------------------------------------
E = "ArmMotion"
case(E, "positions str", lambda c: o.ArmMotion("p", 1.0), T, "positions")
case(E, "positions (n, n, 2)", lambda c: o.ArmMotion(np.zeros((3, 4, 2)), 1.0), V, "positions")
case(E, "positions single frame", lambda c: o.ArmMotion(straight_arm(n_t=1), 1.0), V, "positions")
case(E, "positions NaN", lambda c: o.ArmMotion(np.where(straight_arm() > 0.1, NAN, 0.0), 1.0), V, "positions")
case(E, "base not at origin", lambda c: o.ArmMotion(straight_arm() + 1.0, 1.0), V, "positions")
case(E, "duration 0", lambda c: o.ArmMotion(straight_arm(), 0.0), V, "duration")
case(E, "duration str", lambda c: o.ArmMotion(straight_arm(), "1"), T, "duration")

# primitives -----------------------------------------------------------------
E = "primitives.bend_propagation"
for arg, bad, exc in [("bend", NAN, V), ("bend", "x", T), ("width", 0.0, V), ("width", -0.1, V),
                      ("arm_length", -0.2, V), ("arm_length", INF, V), ("n_links", 1, V), ("n_links", True, T)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: prim.bend_propagation(**{a: b}), exc, arg)
for arg, bad, exc in [("n_t", 1, V), ("n_t", "a", T), ("kp", -1.0, V), ("kp", NAN, V)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: prim.bend_propagation(**{a: b}), exc, arg)
E = "primitives.elongation"
for arg, bad, exc in [("strain", -1.0, V), ("strain", NAN, V), ("region", 0.0, V), ("region", 1.5, V),
                      ("arm_length", 0.0, V), ("n_links", 0, V), ("n_links", 2.5, T)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: prim.elongation(**{a: b}), exc, arg)
for arg, bad, exc in [("n_t", 0, V), ("kp", 0.0, V)]:
    case(E, f"{arg}={bad!r}", lambda c, a=arg, b=bad: prim.elongation(**{a: b}), exc, arg)
E = "primitives.combine"
case(E, "empty dict", lambda c: prim.combine({}), V, "weights")
case(E, "None", lambda c: prim.combine(None), V, "weights")
case(E, "key not a model", lambda c: prim.combine({"bend": 1.0}), T, "weights")
case(E, "model not fitted", lambda c: prim.combine({o.DSGMR(): 1.0}), T, "weights")
case(E, "weight negative", lambda c: prim.combine({c.model: -1.0}), V, "weights")
case(E, "weight NaN", lambda c: prim.combine({c.model: NAN}), V, "weights")
case(E, "weight bool", lambda c: prim.combine({c.model: True}), T, "weights")
case(E, "weight str", lambda c: prim.combine({c.model: "1"}), T, "weights")
case(E, "different grids", lambda c: prim.combine({c.model: 1.0, prim.elongation(): 1.0}), V, "grid_shape_")
case(E, "list of models", lambda c: prim.combine([c.model]), VT, "weights")

# Recordings' order and checks, smooth's degree, sweep ----------------------
E = "Demonstration"
case(E, "order unknown", lambda c: o.Demonstration([0, 1, 2], frames(), order="sideways"), V, "order")
case(E, "check not bool", lambda c: o.Demonstration([0, 1, 2], frames(), check=1), T, "check")
E = "load_demonstration"
case(E, "order unknown", lambda c: o.load_demonstration(c.write("ord.csv", CSV_OK), order="up"), V, "order")
case(E, "check not bool", lambda c: o.load_demonstration(c.write("chk.csv", CSV_OK), check="no"), T, "check")
case(E, "csv no header", lambda c: o.load_demonstration(c.write("nh.csv", CSV_OK.split("\n", 1)[1])), V,
     "nh.csv")
case(E, "npz second arm mixed in", lambda c: o.load_demonstration(c.npz(
    "two.npz", t=np.arange(3.0), points=np.concatenate(
        [np.stack([np.c_[np.zeros(20), np.zeros(20), np.linspace(0, 0.2, 20)]] * 3),
         np.stack([np.c_[np.full(20, 0.3), np.zeros(20), np.linspace(0, 0.2, 20)]] * 3)], axis=1))), V,
     "two.npz")
E = "smooth"
case(E, "degree str", lambda c: o.smooth(o.synthetic_reach(n_frames=10, n_points=20), degree="best"), T,
     "degree")
E = "sweep"
case(E, "grid int", lambda c: o.sweep(5), T, "grid")
case(E, "grid values not a list", lambda c: o.sweep({"dsgmr.kp": 5.0}), T, "grid")
case(E, "grid unknown stage", lambda c: o.sweep({"gmm.kp": [1.0]}), V, "grid")
case(E, "grid unknown argument", lambda c: o.sweep({"dsgmr.kpp": [1.0]}), V, "grid")
case(E, "grid value a list of strings", lambda c: o.sweep([{"dsgmr.kp": ["a", "b"]}]), T, "grid")
case(E, "recordings missing file", lambda c: o.sweep({"dsgmr.kp": [600.0]}, recordings=[c.path("none.npz")]),
     (FileNotFoundError,), "recordings")
case(E, "recordings int", lambda c: o.sweep({"dsgmr.kp": [600.0]}, recordings=[3]), T, "recordings")
case(E, "seeds negative", lambda c: o.sweep({"dsgmr.kp": [600.0]}, seeds=[-1]), V, "seeds")
case(E, "until unknown", lambda c: o.sweep({"dsgmr.kp": [600.0]}, until="report"), V, "until")
case(E, "n_jobs 0", lambda c: o.sweep({"dsgmr.kp": [600.0]}, n_jobs=0), V, "n_jobs")
case(E, "overwrite str", lambda c: o.sweep({"dsgmr.kp": [600.0]}, overwrite="yes"), T, "overwrite")
case(E, "out is a file", lambda c: o.sweep({"dsgmr.kp": [600.0]}, out=c.write("f.txt", "x")), V, "out")
E = "run_demo"
case(E, "robot str", lambda c: run_demo(out=c.path("demo-robot"), robot="StiffFlop(3)"), T, "robot")

CASE_COUNTS = dict(collections.Counter(c.entry for c in CASES))
BUG_COUNT = sum(c.bug is not None for c in CASES)


# ---------------------------------------------------------------------------
# Running a case


def outcome(case: Case, ctx: Ctx) -> str:
    """``"ok"`` if the case raised as required, else a description of what happened."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            result = case.call(ctx)
        except case.exc as exc:
            msg = f"{exc} {getattr(exc, 'filename', '') or ''}"
            if not re.search(rf"(?<![A-Za-z0-9_]){re.escape(case.names)}(?![A-Za-z0-9_])", msg, re.I):
                return f"{type(exc).__name__} without {case.names!r}: {exc}"
            return "ok"
        except Exception as exc:  # noqa: BLE001 - reported, not hidden
            return f"wrong exception {type(exc).__name__}: {exc}"
    return f"no exception (returned {type(result).__name__})"


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    return Ctx(str(tmp_path_factory.mktemp("bad_input")))


def _params(cases):
    out = []
    for c in cases:
        marks = [pytest.mark.xfail(strict=True, reason=c.bug)] if c.bug else []
        out.append(pytest.param(c, id=c.id, marks=marks))
    return out


@pytest.mark.parametrize("case", _params([c for c in CASES if not c.isolate]))
def test_bad_input(case, ctx):
    result = outcome(case, ctx)
    assert result == "ok", result


# What the isolated cases guard against is a call that never returns (sub-steps
# or allocations without bound) or aborts the interpreter. The call itself is
# timed in CPU seconds inside the child, which other load on the machine does
# not inflate: a fixed case takes milliseconds, a hang would take minutes. The
# wall-clock timeout only stops a child that is stuck; it covers the
# interpreter's start, the imports and the fixtures of five children at once on
# a loaded 2-core machine.
ISOLATED_CALL_CPU = 2.0
ISOLATED_TIMEOUT = 180.0


@pytest.fixture(scope="module")
def isolated_runs():
    """Start every isolated case in its own interpreter at once; collect exit codes (None: timed out)."""
    procs = {}
    for c in CASES:
        if c.isolate:
            code = (f"import sys; sys.path.insert(0, {HERE!r}); import test_bad_input as t; "
                    f"sys.exit(t.main_one({c.id!r}))")
            procs[c.id] = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                                           stderr=subprocess.PIPE, text=True,
                                           env={**os.environ, "RUST_BACKTRACE": "0"})
    deadline = time.monotonic() + ISOLATED_TIMEOUT
    out = {}
    for cid, p in procs.items():
        try:
            stdout, stderr = p.communicate(timeout=max(0.1, deadline - time.monotonic()))
            out[cid] = (p.returncode, stdout[-500:], stderr[-500:])
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
            out[cid] = (None, "", "")
    return out


@pytest.mark.parametrize("case", _params([c for c in CASES if c.isolate]))
def test_bad_input_isolated(case, isolated_runs):
    """Cases that may abort or hang the interpreter: each in its own subprocess, with a timeout."""
    rc, stdout, stderr = isolated_runs[case.id]
    assert rc is not None, f"still running after {ISOLATED_TIMEOUT} s"
    assert rc == 0, f"exit {rc}: {stdout} {stderr}"
    cpu = float(stdout.split("cpu=")[-1])
    assert cpu < ISOLATED_CALL_CPU, f"the call took {cpu:.2f} s of CPU time"


def test_table_in_subprocess():
    """The whole table (all but the isolated cases) in one fresh interpreter: no abort, every case as expected.

    A case with a known bug counts as expected when it still shows the bug
    (as xfail(strict=True) does in-process).
    """
    code = f"import sys; sys.path.insert(0, {HERE!r}); import test_bad_input as t; sys.exit(t.main())"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "RUST_BACKTRACE": "0"})
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    report = json.loads(res.stdout.strip().splitlines()[-1])
    expected = [c for c in CASES if not c.isolate]
    assert report["ran"] == len(expected)
    assert report["ok"] == sum(c.bug is None for c in expected)
    assert report["known_bugs"] == sum(c.bug is not None for c in expected)
    assert report["unexpected"] == []


def test_case_counts():
    """The table 'entry point: number of bad-input cases' (run with -s to see it)."""
    print("\n" + format_counts())
    public = set(o.__all__) - {"RefinementResult", "Transfer"}  # plain result records, nothing to validate
    covered = {e.split(".")[0] for e in CASE_COUNTS}
    assert public <= covered, public - covered
    assert {"primitives.bend_propagation", "primitives.elongation", "primitives.combine"} <= set(CASE_COUNTS)


def format_counts() -> str:
    width = max(map(len, CASE_COUNTS))
    lines = [f"{e:<{width}}  {n:4d}" for e, n in CASE_COUNTS.items()]
    lines.append(f"{'total':<{width}}  {len(CASES):4d}   (known bugs: {BUG_COUNT})")
    return "\n".join(lines)


def main() -> int:
    """Run the non-isolated table; print one line per case and a JSON summary. Exit 0 if all as expected."""
    tmp = tempfile.mkdtemp()
    try:
        ctx = Ctx(tmp)
        ok, bugs, unexpected = 0, 0, []
        for c in CASES:
            if c.isolate:
                continue
            r = outcome(c, ctx)
            if c.bug is None and r == "ok":
                ok += 1
                print(f"ok    {c.id}")
            elif c.bug is not None and r != "ok":
                bugs += 1
                print(f"xfail {c.id}: {r}")
            else:
                unexpected.append(f"{c.id}: {r}")
                print(f"FAIL  {c.id}: {r}")
        print(json.dumps(dict(ran=ok + bugs + len(unexpected), ok=ok, known_bugs=bugs, unexpected=unexpected,
                              counts=CASE_COUNTS)))
        return 0 if not unexpected else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main_one(case_id: str) -> int:
    """Run one case by id; exit 0 if it raised as required."""
    tmp = tempfile.mkdtemp()
    try:
        c = next(c for c in CASES if c.id == case_id)
        ctx = Ctx(tmp)
        start = time.process_time()
        r = outcome(c, ctx)
        print(f"{r} cpu={time.process_time() - start:.4f}")
        return 0 if r == "ok" else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ---------------------------------------------------------------------------
# Accepted and converted: the same numbers as from the C float64 array


def variants(a: np.ndarray):
    """``a`` (float64, values exact in float32 and, if integral, as ints) in every accepted layout."""
    yield "list", a.tolist()
    yield "float32", a.astype(np.float32)
    if np.array_equal(a, np.round(a)):
        yield "int64", a.astype(np.int64)
        yield "int32 list", a.astype(np.int32).tolist()
    yield "fortran", np.asfortranarray(a)
    big = np.zeros(a.shape + (3,))
    big[..., 1] = a
    yield "strided", big[..., 1]
    if a.ndim >= 1:
        rev = np.ascontiguousarray(a[::-1])[::-1]
        yield "reversed view", rev


def f32exact(a):
    return np.asarray(a, np.float32).astype(np.float64)


def test_gmr_accepts_converted_inputs():
    rng = np.random.default_rng(3)
    k, d = 3, 4
    priors = f32exact(rng.uniform(0.2, 1.0, k))
    means = f32exact(rng.standard_normal((k, d)))
    cov = f32exact(np.round(8 * rng.standard_normal((k, d, d))) / 8)
    cov = cov @ np.swapaxes(cov, 1, 2) + np.eye(d)  # eighths: exact, symmetric
    x = f32exact(rng.standard_normal((50, 2)))
    want = o.gmr(priors, means, cov, x, [0, 1], [2, 3], return_cov=True)
    for name, arr in [("priors", priors), ("means", means), ("covariances", cov), ("x", x)]:
        for kind, v in variants(arr):
            args = dict(priors=priors, means=means, covariances=cov, x=x)
            args[name] = v
            got = o.gmr(args["priors"], args["means"], args["covariances"], args["x"], [0, 1], [2, 3],
                        return_cov=True)
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g, w, err_msg=f"{name} as {kind}")
    # Integer queries and integer dims given as numpy integers or a tuple.
    xi = np.array([[0, 1], [2, -1]])
    np.testing.assert_array_equal(o.gmr(priors, means, cov, xi, (0, 1), np.array([2, 3])),
                                  o.gmr(priors, means, cov, xi.astype(float), [0, 1], [2, 3]))


def test_cc_transform_accepts_converted_inputs():
    rng = np.random.default_rng(4)
    alpha = f32exact(rng.uniform(-3, 3, (6, 5)))
    beta = f32exact(rng.uniform(0, 2, (6, 5)))
    length = f32exact(rng.uniform(0.05, 0.09, (6, 5)))
    want = o.cc_transform(alpha, beta, length)
    for i, arr in enumerate((alpha, beta, length)):
        for kind, v in variants(arr):
            args = [alpha, beta, length]
            args[i] = v
            np.testing.assert_array_equal(o.cc_transform(*args), want, err_msg=f"arg {i} as {kind}")
    ints = np.arange(6).reshape(2, 3)
    for kind, v in variants(ints.astype(float)):
        np.testing.assert_array_equal(o.cc_transform(v, v, v), o.cc_transform(*(ints.astype(float),) * 3),
                                      err_msg=kind)


def test_integrate_accepts_converted_inputs():
    rng = np.random.default_rng(5)
    y = f32exact(rng.standard_normal((20, 3, 2)))
    x0 = f32exact(rng.standard_normal((3, 2)))
    v0 = f32exact(rng.standard_normal((3, 2)))
    want = o.integrate(y, 0.05, 400.0, x0=x0, v0=v0)
    for name, arr in [("y", y), ("x0", x0), ("v0", v0)]:
        for kind, v in variants(arr):
            args = dict(y=y, x0=x0, v0=v0)
            args[name] = v
            np.testing.assert_array_equal(o.integrate(args["y"], 0.05, 400.0, x0=args["x0"], v0=args["v0"]),
                                          want, err_msg=f"{name} as {kind}")
    yi = np.round(4 * y)
    for kind, v in variants(yi):
        np.testing.assert_array_equal(o.integrate(v, 0.05, 400.0), o.integrate(yi, 0.05, 400.0), err_msg=kind)
    # Integer gains and step.
    np.testing.assert_array_equal(o.integrate(y, 1, 400), o.integrate(y, 1.0, 400.0))
    np.testing.assert_array_equal(o.attractor(y, 1, 400, 40), o.attractor(y, 1.0, 400.0, 40.0))


def test_link_chain_positions_accepts_converted_inputs():
    rng = np.random.default_rng(6)
    x = f32exact(np.concatenate([rng.uniform(-0.3, 0.3, (7, 9, 3)), rng.uniform(0.01, 0.02, (7, 9, 1))], axis=2))
    c, s = np.cos(0.5), np.sin(0.5)
    base = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    want = o.LinkChain(x, base).positions(return_frames=True)
    for kind, v in variants(x):
        got = o.LinkChain(v, base).positions(return_frames=True)
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w, err_msg=f"x as {kind}")
    for kind, v in variants(base):
        if kind == "float32":
            continue  # the rotation is not exactly orthonormal in float32
        got = o.LinkChain(x, v).positions(return_frames=True)
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w, err_msg=f"base_rotation as {kind}")
    xi = np.zeros((3, 4, 4), dtype=np.int64)
    xi[..., 3] = 1
    np.testing.assert_array_equal(o.LinkChain(xi).positions(), o.LinkChain(xi.astype(float)).positions())


if __name__ == "__main__":
    print(format_counts())
