"""The command line: the demo end to end, file formats, errors as one line and exit code 2."""

import json
import os
import subprocess
import sys

import numpy as np
import octoskill as o
import pytest

SMALL = ["--runs", "2", "--iterations", "3", "--quiet", "--no-figures"]


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "octoskill", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def test_demo_writes_metrics(tmp_path):
    out = tmp_path / "out"
    r = cli("demo", "--out", str(out), *SMALL)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    for key in ("arm_length_m", "chain_roundtrip_max_m", "constraint_violations", "n_runs",
                "n_iterations", "seed"):
        assert key in m
    assert m["smoothing"]["rms_pct"] < 1.0 and m["imitation"]["rms_pct"] <= 1.0
    assert m["chain_roundtrip_max_m"] <= 1e-13 * m["arm_length_m"]  # measured 1.1e-15 of it
    assert m["constraint_violations"] == 0
    for meth in ("rwr", "power", "cmaes"):
        r_ = m["refinement"][meth]
        assert len(r_["tip_error_pct_mean"]) == 4 == len(r_["tip_error_pct_std"])
        assert r_["rollouts_per_run"] == 23
    assert set(m["seconds"]) >= {"data", "smoothing", "dsgmr", "transfer", "refinement", "total"}
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_same_seed_same_metrics(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli("demo", "--out", str(a), "--seed", "4", *SMALL).returncode == 0
    assert cli("demo", "--out", str(b), "--seed", "4", *SMALL).returncode == 0
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    ma.pop("seconds"), mb.pop("seconds")
    assert ma == mb


@pytest.mark.parametrize("suffix", [".npz", ".csv", ".mat"])
def test_demo_on_each_file_format(tmp_path, suffix):
    path = o.save_demonstration(o.synthetic_reach(seed=1, n_frames=60), tmp_path / f"arm{suffix}")
    r = cli("demo", "--data", str(path), "--out", str(tmp_path / "out"), *SMALL)
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["data"]["n_frames"] == 60


def _bad_files(tmp_path):
    (tmp_path / "cols.csv").write_text("t,x,y\n0,1,2\n")
    nan = np.full((10, 20, 3), np.nan)
    np.savez(tmp_path / "nan.npz", t=np.arange(10.0), points=nan)
    one = o.synthetic_reach().to_padded()
    np.savez(tmp_path / "one.npz", t=one[0][:1], points=one[1][:1])
    (tmp_path / "arm.txt").write_text("hello")
    return {"missing": tmp_path / "missing.npz", "columns": tmp_path / "cols.csv",
            "nan": tmp_path / "nan.npz", "one frame": tmp_path / "one.npz",
            "suffix": tmp_path / "arm.txt"}


def test_bad_data_is_one_line_and_exit_2(tmp_path):
    for what, path in _bad_files(tmp_path).items():
        out = tmp_path / f"out-{what.replace(' ', '-')}"
        r = cli("demo", "--data", str(path), "--out", str(out), *SMALL)
        assert r.returncode == 2, (what, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("octoskill: error:"), (what, r.stderr)
        assert "Traceback" not in r.stderr
        assert not (out / "metrics.json").exists()


def test_non_empty_out_is_refused_without_force(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    mine = out / "notes.txt"
    mine.write_text("my notes")
    r = cli("demo", "--out", str(out), *SMALL)
    assert r.returncode == 2 and "--force" in r.stderr
    assert sorted(os.listdir(out)) == ["notes.txt"]
    r = cli("demo", "--out", str(out), "--force", *SMALL)
    assert r.returncode == 0, r.stderr
    assert mine.read_text() == "my notes"  # nothing a user wrote is lost


def test_robot_options_reach_the_metrics_and_the_policy(tmp_path):
    """--modules / --module-length set the robot of demo and transfer (default: two 5 cm modules)."""
    robot = ["--modules", "3", "--module-length", "0.04"]
    r = cli("demo", "--out", str(tmp_path / "d"), *robot, *SMALL)
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "d" / "metrics.json").read_text())
    assert (m["robot"]["n_modules"], m["robot"]["module_length"]) == (3, 0.04)
    r = cli("transfer", "--synthetic", "--out", str(tmp_path / "p.npz"), "--iterations", "2", "--quiet", *robot)
    assert r.returncode == 0, r.stderr
    for path in (tmp_path / "d" / "policy.npz", tmp_path / "p.npz"):
        policy = o.RobotPolicy.load(path)
        assert (policy.robot.n_modules, policy.robot.module_length) == (3, 0.04)
        assert policy.motion().shape[1] == 3
    r = cli("demo", "--out", str(tmp_path / "default"), *SMALL)
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "default" / "metrics.json").read_text())
    assert m["robot"] == o.StiffFlop().settings()


def test_scale_option_reaches_the_transfer(tmp_path):
    """--scale sets the arm's scale on the robot (transfer(scale=...)) of demo and transfer."""
    r = cli("demo", "--out", str(tmp_path / "d"), "--scale", "0.5", *SMALL)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "d" / "metrics.json").read_text())["transfer"]["scale"] == 0.5
    r = cli("transfer", "--synthetic", "--out", str(tmp_path / "p.npz"), "--iterations", "0", "--quiet",
            "--scale", "0.45")
    assert r.returncode == 0, r.stderr
    assert o.RobotPolicy.load(tmp_path / "p.npz").meta["transfer_scale"] == 0.45


def test_mount_option_reaches_the_transfer(tmp_path):
    """--mount: at a scale where the synthetic reach's targets are out of reach as mounted (floor
    28 %), auto turns the robot's base (59 degrees measured) and fixed does not. The one-line
    summary says where no policy can reach the targets, and by how much."""
    said = {}
    for mount in ("auto", "fixed"):
        r = cli("transfer", "--synthetic", "--out", str(tmp_path / f"{mount}.npz"), "--iterations", "0",
                "--scale", "0.3", "--mount", mount)
        assert r.returncode == 0, r.stderr
        said[mount] = r.stderr.strip().splitlines()[-1]
    turned = o.RobotPolicy.load(tmp_path / "auto.npz").as_transfer()
    assert turned.mount_deg > 10 and turned.problem.reach_floor_pct() == 0.0 == turned.reach_floor_pct
    fixed = o.RobotPolicy.load(tmp_path / "fixed.npz").as_transfer()
    assert fixed.mount_deg == 0.0
    assert fixed.reach_floor_pct == pytest.approx(fixed.problem.reach_floor_pct(), rel=1e-9)
    assert f"no policy below {fixed.reach_floor_pct:.2f} %" in said["fixed"] and fixed.reach_floor_pct > 10
    when = ", ".join(f"{t:g}" for t, gap in zip((0.2, 0.5, 1.0), fixed.reach_gaps_pct) if gap >= 0.005)
    assert f"beyond the robot's reach at t = {when}:" in said["fixed"] and when
    assert "beyond the robot's reach" not in said["auto"], said["auto"]


@pytest.mark.parametrize("args, name", [(["--modules", "0"], "--modules"), (["--module-length", "-1"], "--module-length"),
                                        (["--module-length", "nan"], "--module-length"),
                                        (["--modules", "2.5"], "--modules"), (["--scale", "big"], "--scale"),
                                        (["--scale", "-1"], "--scale"), (["--scale", "nan"], "--scale"),
                                        (["--mount", "tilted"], "--mount")])
@pytest.mark.parametrize("command", ["demo", "transfer"])
def test_bad_robot_options_name_the_option(tmp_path, command, args, name):
    out = ["--out", str(tmp_path / "o")] if command == "demo" else ["--synthetic", "--out", str(tmp_path / "p.npz")]
    r = cli(command, *out, *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())  # checked before any work: nothing written


@pytest.mark.parametrize("args", [["demo", "--runs", "0"], ["demo", "--runs", "x"],
                                  ["frobnicate"], ["demo", "--iterations", "-1"]])
def test_bad_arguments(tmp_path, args):
    r = cli(*args, "--out", str(tmp_path / "o")) if args[0] == "demo" else cli(*args)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
