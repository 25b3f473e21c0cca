"""Saved robot policies and the commands on saved files: fit, transfer, plot (and demo's files)."""

import io
import json
import subprocess
import sys

import numpy as np
import octoskill as o
import pytest
from octoskill import persistence
from octoskill.cli import main


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "octoskill", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def one_error_line(stderr):
    lines = stderr.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("octoskill: error:") and "Traceback" not in stderr


@pytest.fixture(scope="module")
def refined(transferred):
    return o.refine(transferred.problem, "rwr", n_iter=5, random_state=3)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return o.save_demonstration(o.synthetic_reach(seed=0), tmp_path_factory.mktemp("rec") / "arm.npz")


def assert_same_rollouts(a, b):
    rng = np.random.default_rng(0)
    pols = a.policy + rng.normal(0, 0.5, (40, a.problem.n_params)) * a.problem.scale
    for x, y in ((a.problem.rollouts(pols), b.problem.rollouts(pols)), (a.rollout(), b.rollout())):
        assert x.keys() == y.keys()
        for k in x:
            np.testing.assert_array_equal(x[k], y[k], err_msg=k)
    np.testing.assert_array_equal(a.motion(), b.motion())
    np.testing.assert_array_equal(a.tips(), b.tips())


# -- the saved robot policy -------------------------------------------------


def test_policy_roundtrip_is_bit_identical(tmp_path, transferred, refined):
    pol = o.RobotPolicy.from_transfer(transferred, refined)
    assert pol.meta["method"] == "rwr" and pol.meta["n_iter"] == 5 and pol.meta["random_state"] == refined.random_state and pol.meta["run"] == refined.run
    assert pol.rollout()["error_pct"] == pol.meta["error_pct"] == refined.error_pct[-1]
    path = pol.save(tmp_path / "policy.npz")
    back = o.RobotPolicy.load(path)
    assert_same_rollouts(pol, back)
    np.testing.assert_array_equal(back.policy, refined.policy)
    np.testing.assert_array_equal(back.problem.policy0, transferred.problem.policy0)
    np.testing.assert_array_equal(back.problem.scale, transferred.problem.scale)
    assert back.problem.arm_length == transferred.problem.arm_length
    assert back.problem.gamma == transferred.problem.gamma
    assert back.meta == json.loads(json.dumps(pol.meta))
    assert repr(back.robot) == repr(transferred.robot) and back.robot.diameter == transferred.robot.diameter
    np.testing.assert_array_equal(back.octopus.x, transferred.octopus.x)
    np.testing.assert_array_equal(back.params, transferred.params)
    view = back.as_transfer()
    np.testing.assert_array_equal(view.octopus_tips, transferred.octopus_tips)
    np.testing.assert_array_equal(view.link_surfaces, transferred.link_surfaces)
    assert view.initial_tip_error_pct == transferred.initial_tip_error_pct
    # What the view says of the transfer comes back: how it extracted, and what the robot cannot reach.
    assert (view.method, view.continuity, view.scale) == (transferred.method, 0.0, transferred.scale)
    assert view.reach_floor_pct == transferred.reach_floor_pct
    np.testing.assert_array_equal(view.shape_error_pct, transferred.shape_error_pct)
    # A reloaded problem refines like the original.
    again = o.refine(back.problem, "rwr", n_iter=5, random_state=3)
    np.testing.assert_array_equal(again.policy, refined.policy)
    with pytest.raises(FileExistsError):
        pol.save(path)
    o.RobotPolicy.from_transfer(transferred).save(path, overwrite=True)
    assert o.RobotPolicy.load(path).meta["method"] is None


def test_bare_policy_without_octopus(tmp_path, transferred):
    pol = o.RobotPolicy(transferred.problem, meta={"note": "transferred", "k": np.int64(3)})
    back = o.RobotPolicy.load(pol.save(tmp_path / "p.npz"))
    assert_same_rollouts(pol, back)
    np.testing.assert_array_equal(back.policy, transferred.problem.policy0)
    assert back.octopus is None and back.params is None and back.meta == {"note": "transferred", "k": 3}
    view = back.as_transfer()
    assert view.octopus is None and view.params is None
    with pytest.raises(TypeError, match="meta"):
        o.RobotPolicy(transferred.problem, meta={"bad": [1, 2]})
    with pytest.raises(ValueError, match="policy"):
        o.RobotPolicy(transferred.problem, np.zeros(3))
    with pytest.raises(TypeError, match="RefinementProblem"):
        o.RobotPolicy("problem")


def _rewrite(path, dest, **changes):
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    for k, f in changes.items():
        d[k] = f(d[k])
    buf = io.BytesIO()
    np.savez(buf, **d)
    dest.write_bytes(buf.getvalue())
    return dest


def test_tampered_truncated_newer_and_foreign_files_are_refused(tmp_path, transferred, refined, model):
    path = o.RobotPolicy.from_transfer(transferred, refined).save(tmp_path / "p.npz")
    raw = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="trunc.npz"):
        o.RobotPolicy.load(tmp_path / "trunc.npz")
    edited = _rewrite(path, tmp_path / "edit.npz", policy=lambda a: a + 1e-12)
    with pytest.raises(ValueError, match="modified"):
        o.RobotPolicy.load(edited)
    edited = _rewrite(path, tmp_path / "meta.npz", __meta__=lambda a: np.array(str(a).replace('"gamma": 30.0', '"gamma": 31.0')))
    with pytest.raises(ValueError, match="modified"):
        o.RobotPolicy.load(edited)
    newer = _rewrite(path, tmp_path / "new.npz", __version__=lambda a: np.array(persistence.FORMAT_VERSION + 1))
    with pytest.raises(ValueError, match="newer"):
        o.RobotPolicy.load(newer)
    with pytest.raises(ValueError, match="holds a DSGMR"):
        o.RobotPolicy.load(model.save(tmp_path / "model.npz"))
    with pytest.raises(ValueError, match="holds a RobotPolicy"):
        o.DSGMR.load(path)
    with pytest.raises(FileNotFoundError):
        o.RobotPolicy.load(tmp_path / "missing.npz")
    assert persistence.file_kind(path) == "RobotPolicy"
    assert persistence.file_kind(tmp_path / "model.npz") == "DSGMR"


# -- the commands, end to end -------------------------------------------------


def test_fit_transfer_plot_end_to_end(tmp_path, recording):
    r = cli("fit", str(recording), "--out", "m.npz", "--components", "5", "--layout", "em", "--kp", "400", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "imitation RMS" in r.stderr
    model = o.DSGMR.load(tmp_path / "m.npz")
    assert model.n_components_ == 5 and model.kp == 400.0 and model.reproduce().x.shape == (50, 49, 4)

    r = cli("transfer", str(recording), "--out", "p.npz", "--iterations", "5", "--seed", "2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "tip error" in r.stderr and "after 5 iterations of rwr" in r.stderr
    pol = o.RobotPolicy.load(tmp_path / "p.npz")
    assert pol.meta["method"] == "rwr" and pol.meta["n_iter"] == 5 and pol.meta["transfer_method"] == "tip"
    assert pol.rollout()["error_pct"] == pol.meta["error_pct"] <= pol.meta["initial_error_pct"]

    r = cli("plot", "m.npz", "--out", "model-figs", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "model-figs").iterdir()) == ["arm_poses.png", "surfaces.png"]
    r = cli("plot", "p.npz", "--out", "policy-figs", "--quiet", cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    figs = tmp_path / "policy-figs"
    assert sorted(p.name for p in figs.iterdir()) == ["module_parameters.png", "robot_surfaces.png", "tips.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in figs.iterdir())

    r = cli("plot", "p.npz", "--out", "model-figs", cwd=tmp_path)  # non-empty, no --force
    assert r.returncode == 2 and one_error_line(r.stderr) and "--force" in r.stderr
    assert sorted(p.name for p in (tmp_path / "model-figs").iterdir()) == ["arm_poses.png", "surfaces.png"]


def test_demo_saves_model_and_policy(tmp_path, model, transferred):
    out = tmp_path / "out"
    r = cli("demo", "--out", str(out), "--runs", "2", "--iterations", "3", "--quiet", "--no-figures")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "model.npz", "policy.npz"]
    back = o.DSGMR.load(out / "model.npz")  # the demo's model is the default fit on seed 0
    np.testing.assert_allclose(back.means_, model.means_, rtol=1e-12, atol=0)
    np.testing.assert_allclose(back.reproduce().x, model.reproduce().x, rtol=1e-9, atol=1e-15)
    pol = o.RobotPolicy.load(out / "policy.npz")
    m = json.loads((out / "metrics.json").read_text())
    assert pol.meta["method"] == "rwr" and pol.meta["n_iter"] == 3
    assert pol.meta["error_pct"] == pytest.approx(min(m["refinement"]["rwr"]["tip_error_pct_mean"][-1]
                                                      + d * m["refinement"]["rwr"]["tip_error_pct_std"][-1]
                                                      for d in (-1, 1)))  # best of 2 runs: mean - std
    assert pol.rollout()["error_pct"] == pol.meta["error_pct"]
    assert pol.meta["initial_error_pct"] == pytest.approx(m["transfer"]["initial_tip_error_pct"], rel=1e-12)
    np.testing.assert_array_equal(pol.problem.policy0, transferred.problem.policy0)


# -- bad input: one line on stderr, exit code 2 --------------------------------


def _run(capsys, *argv):
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    return code, err


def test_bad_inputs_are_one_line_and_exit_2(tmp_path, capsys, transferred, refined, recording):
    (tmp_path / "cols.csv").write_text("t,x,y\n0,1,2\n")
    policy = o.RobotPolicy.from_transfer(transferred, refined).save(tmp_path / "p.npz")
    raw = policy.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 3])
    _rewrite(policy, tmp_path / "edit.npz", policy=lambda a: a * 1.01)
    (tmp_path / "taken.npz").write_bytes(b"mine")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("my notes")
    (tmp_path / "afile").write_text("x")
    rec, d = str(recording), str(tmp_path)
    cases = {
        "fit: missing data": ["fit", f"{d}/missing.npz", "--out", f"{d}/a.npz"],
        "fit: bad columns": ["fit", f"{d}/cols.csv", "--out", f"{d}/a.npz"],
        "fit: no data": ["fit", "--out", f"{d}/a.npz"],
        "fit: data and synthetic": ["fit", rec, "--synthetic", "--out", f"{d}/a.npz"],
        "fit: no --out": ["fit", rec],
        "fit: not .npz": ["fit", rec, "--out", f"{d}/a.txt"],
        "fit: no such directory": ["fit", rec, "--out", f"{d}/nowhere/a.npz"],
        "fit: existing file": ["fit", rec, "--out", f"{d}/taken.npz"],
        "fit: bad K": ["fit", rec, "--out", f"{d}/a.npz", "--components", "many"],
        "fit: K = 0": ["fit", rec, "--out", f"{d}/a.npz", "--components", "0"],
        "fit: negative kP": ["fit", rec, "--out", f"{d}/a.npz", "--kp", "-1"],
        "transfer: bad method": ["transfer", rec, "--out", f"{d}/b.npz", "--method", "magic"],
        "transfer: bad refine": ["transfer", rec, "--out", f"{d}/b.npz", "--refine", "sgd"],
        "transfer: negative iterations": ["transfer", rec, "--out", f"{d}/b.npz", "--iterations", "-1"],
        "transfer: iterations not a number": ["transfer", rec, "--out", f"{d}/b.npz", "--iterations", "x"],
        "transfer: existing file": ["transfer", rec, "--out", f"{d}/taken.npz"],
        "plot: missing file": ["plot", f"{d}/missing.npz", "--out", f"{d}/f1"],
        "plot: a recording": ["plot", rec, "--out", f"{d}/f2"],
        "plot: not an archive": ["plot", f"{d}/taken.npz", "--out", f"{d}/f3"],
        "plot: truncated": ["plot", f"{d}/trunc.npz", "--out", f"{d}/f4"],
        "plot: edited": ["plot", f"{d}/edit.npz", "--out", f"{d}/f5"],
        "plot: non-empty out": ["plot", str(policy), "--out", f"{d}/full"],
        "plot: out is a file": ["plot", str(policy), "--out", f"{d}/afile"],
        "plot: no --out": ["plot", str(policy)],
    }
    for what, argv in cases.items():
        code, err = _run(capsys, *argv)
        assert code == 2 and one_error_line(err), (what, code, err)
    assert (tmp_path / "taken.npz").read_bytes() == b"mine"
    assert sorted(p.name for p in (tmp_path / "full").iterdir()) == ["notes.txt"]
    assert not list(tmp_path.glob("a.*")) and not (tmp_path / "b.npz").exists()
    assert not any((tmp_path / f"f{i}").exists() for i in range(1, 6))
    # The same through a real process: exit code 2 and no traceback.
    r = cli("plot", str(tmp_path / "edit.npz"), "--out", str(tmp_path / "f6"))
    assert r.returncode == 2 and one_error_line(r.stderr) and "modified" in r.stderr


def test_fit_several_reaches_then_reach_a_new_target(tmp_path):
    import octoskill.datasets

    fam = octoskill.datasets.target_family()
    files = [str(o.save_demonstration(fam.demos[i], tmp_path / f"reach{i}.npz")) for i in (5, 6, 9, 10)]
    r = cli("fit", *files, "--out", "m.npz", "--components", "32", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "4 recordings, context: their targets" in r.stderr
    model = o.DSGMR.load(tmp_path / "m.npz")
    assert model.context_kind_ == "target" and model.contexts_.shape == (4, 3)
    # A target between the four, in the recordings' own axes (relative to the base).
    target = model.contexts_.mean(axis=0) @ model.base_rotation_.T
    r = cli("reach", "m.npz", "--target", *map(str, target), "--out", "new", "--runs", "2", "--iterations", "3",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "robot tip error" in r.stderr
    out = tmp_path / "new"
    assert {p.name for p in out.iterdir()} == {"metrics.json", "policy.npz", "arm_poses.png", "tips.png",
                                              "tip_error.png", "workspace.png"}
    m = json.loads((out / "metrics.json").read_text())
    np.testing.assert_allclose(m["target_base_frame_m"], model.contexts_.mean(axis=0), rtol=1e-12)
    pol = o.RobotPolicy.load(out / "policy.npz")
    assert pol.rollout()["error_pct"] == pytest.approx(m["robot_tip_error_pct_after"], rel=1e-12)
    assert m["robot"] == pol.robot.settings() == o.StiffFlop().settings()
    np.testing.assert_array_equal(m["robot_mount"], pol.as_transfer().mount)
    assert m["robot_mount_deg"] == pol.as_transfer().mount_deg
    # Onto a robot of three modules.
    r = cli("reach", "m.npz", "--target", *map(str, target), "--out", "new3", "--runs", "1", "--iterations", "2",
            "--modules", "3", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    pol = o.RobotPolicy.load(tmp_path / "new3" / "policy.npz")
    assert pol.robot.n_modules == 3 == json.loads((tmp_path / "new3" / "metrics.json").read_text())["robot"]["n_modules"]
    # A model of one reach has no target to condition on: one line, exit 2.
    one = cli("fit", files[0], "--out", "one.npz", "--components", "24", cwd=tmp_path)
    assert one.returncode == 0, one.stderr
    bad = cli("reach", "one.npz", "--target", "0", "0", "0.1", "--out", "x", cwd=tmp_path)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "several reaches" in bad.stderr


def test_heldout_command(tmp_path):
    """Leave-one-out from the command line: the table, the figure and the report, in the recordings' axes."""
    import octoskill.datasets
    from octoskill.generalisation import interior

    fam = octoskill.datasets.target_family()
    members = (1, 4, 5, 6, 9)  # a cross on the family's grid: only reach 5 is surrounded
    files = [str(o.save_demonstration(fam.demos[i], tmp_path / f"reach{i}.npz")) for i in members]
    r = cli("heldout", *files, "--out", "ho", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "1 held out of 5" in r.stderr.strip().splitlines()[-1] and "warning" not in r.stderr
    out = tmp_path / "ho"
    assert {p.name for p in out.iterdir()} == {"metrics.json", "workspace.png", "report.html"}
    m = json.loads((out / "metrics.json").read_text())
    (row,) = m["held_out"]
    assert row["recording"] == "reach5.npz" and m["recordings"] == [f"reach{i}.npz" for i in members]
    # The target in the recordings' own axes: the recorded tip at the end relative to the base,
    # up to the smoothing (0.7 % of the 0.2 m arm at most on this family, measured 0.3 mm here).
    demo = fam.demos[5]
    np.testing.assert_allclose(row["target_m"], demo.frames[-1][-1] - demo.frames[-1][0], atol=3e-3)
    # The model beats the nearest demonstration on both figures, as leave_one_out measures it.
    assert row["model_tip_pct"] < row["nearest_tip_pct"] and row["model_rms_pct"] < row["nearest_rms_pct"]
    assert m["median"]["model_tip_pct"] == m["worst"]["model_tip_pct"] == row["model_tip_pct"]
    page = (out / "report.html").read_text()
    assert "reach5.npz" in page and page.count("<tr>") == 1 + 1 + 2 and "data:image/png;base64," in page
    # Refused: a non-empty directory, too few recordings, a position out of range; one line each.
    for argv in (["heldout", *files, "--out", "ho"], ["heldout", *files[:3], "--out", "few"],
                 ["heldout", *files[:4], "--out", "bad"],  # none surrounded by the others
                 ["heldout", *files, "--out", "bad", "--held-out", "7"],
                 ["heldout", *files, "--out", "bad", "--held-out", "x"]):
        bad = cli(*argv, cwd=tmp_path)
        assert bad.returncode == 2 and one_error_line(bad.stderr), (argv, bad.stderr)
    assert not (tmp_path / "few").exists() and not (tmp_path / "bad").exists()
    # Which recordings are held out by default: those the others' targets surround, on the
    # whole family its four interior members (its targets lie on a curved patch).
    targets = np.stack([d.frames[-1][-1] - d.frames[-1][0] for d in fam.demos])
    np.testing.assert_array_equal(interior(targets), fam.interior)


def test_interior_of_a_planar_grid():
    from octoskill.generalisation import interior

    g = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0), indexing="ij"), axis=-1).reshape(-1, 2)
    rot = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    targets = np.column_stack([g, np.zeros(16)]) @ rot.T + 5.0  # the plane turned and moved in space
    np.testing.assert_array_equal(interior(targets), [5, 6, 9, 10])
    with pytest.raises(ValueError, match="targets"):
        interior(targets[:3])
