"""The figures and the HTML report: every file written, valid, embedded, no leftovers."""

import base64
import re

import numpy as np
import octoskill as o
import pytest
from octoskill.pipeline import imitation_errors

PIL = pytest.importorskip("PIL.Image")

PNGS = ["smoothing.png", "surfaces.png", "arm_poses.png", "primitives.png", "robot_surfaces.png",
        "module_parameters.png", "tips.png", "tip_error.png"]


@pytest.fixture(scope="module")
def run():
    demo = o.synthetic_reach(seed=0)
    arm = o.smooth(demo)
    chain = o.decompose(arm)
    model = o.DSGMR(random_state=0).fit(chain)
    rep = model.reproduce()
    tr = o.transfer(chain, o.StiffFlop())
    exp = o.run_experiment(tr.problem, n_runs=2, n_iter=5, random_state=0)
    summary = exp.summary()
    metrics = {
        "arm_length_m": arm.arm_length,
        "data": {"name": demo.name, "n_frames": demo.n_frames,
                 "points_per_frame": [int(np.min(demo.n_points)), int(np.max(demo.n_points))],
                 "duration_s": demo.duration},
        "smoothing": {"rms_pct": arm.residual_rms_pct, "max_pct": arm.residual_max_pct,
                      "degree": arm.degree, "base": arm.base},
        "chain_roundtrip_max_m": float(np.abs(chain.positions() - arm.positions).max()),
        "imitation": {**imitation_errors(chain, rep), "n_components": model.n_components_,
                      "kp": model.kp},
        "transfer": {"initial_tip_error_pct": tr.initial_tip_error_pct,
                     "extraction_tip_error_pct": tr.extraction_error_pct, "shape_error_pct": tr.shape_error_pct,
                     "reach_floor_pct": tr.reach_floor_pct, "method": tr.method,
                     "scale": tr.scale, "length_scale": tr.length_scale, "mount_deg": tr.mount_deg,
                     "projected_time_steps": tr.n_projected},
        "refinement": {m: {k: v for k, v in s.items() if k != "violations"}
                       for m, s in summary.items()},
        "constraint_violations": int(sum(s["violations"] for s in summary.values())),
        "robot": tr.robot.settings(),
        "n_runs": 2, "n_iterations": 5, "seed": 0,
        "versions": {"octoskill": o.__version__, "note": "<b>escaped</b>"},
    }
    objects = {"demo": demo, "arm": arm, "chain": chain, "model": model, "reproduction": rep,
               "transfer": tr, "experiment": exp}
    return objects, metrics


def test_write_report(run, tmp_path):
    from octoskill.report import write_report

    objects, metrics = run
    out = tmp_path / "report"
    prims = {"bend": o.primitives.bend_propagation(), "stretch": o.primitives.elongation()}
    paths = write_report(out, metrics, primitives=prims, **objects)

    names = [p.name for p in paths]
    assert set(PNGS + ["animation.gif", "report.html"]) <= set(names)
    assert names[-1] == "report.html"
    assert all(p.parent == out and p.is_file() and p.stat().st_size > 0 for p in paths)
    # nothing else left behind: no temporary files
    assert sorted(p.name for p in out.iterdir()) == sorted(names)

    from octoskill.plots import SHOWN_WIDTH

    for name in PNGS:
        with PIL.open(out / name) as im:
            im.verify()
        with PIL.open(out / name) as im:
            assert im.format == "PNG"
            w, h = im.size
            # drawn no wider than the report shows it (it was 1,760 pixels for 1,160 shown)
            assert 600 <= w <= SHOWN_WIDTH and 250 <= h <= 2500, (name, im.size)
    with PIL.open(out / "animation.gif") as im:
        assert im.format == "GIF"
        assert im.n_frames > 1

    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>")
    # self-contained: every figure embedded, nothing fetched
    for name in PNGS + ["animation.gif"]:
        data = base64.b64encode((out / name).read_bytes()).decode("ascii")
        assert data in html, name
    # the page without its scripts' text (plotly.js holds such strings itself)
    page = re.sub(r"<script\b[^>]*>.*?</script>", "<script></script>", html, flags=re.S)
    assert page.count('src="data:image/png;base64,') == len(PNGS)
    assert page.count('src="data:image/gif;base64,') == 1
    # the interactive view, with plotly's JavaScript inlined: no script, image
    # or style sheet from anywhere else
    assert 'id="view3d"' in html and "Plotly.newPlot" in html
    assert len(html) > 3_000_000  # plotly.js itself is about 4.6 MB
    assert page.count("<script></script>") >= 2  # plotly.js, the figure
    assert not re.search(r'(src|href)="(?!data:)', page)
    assert not re.search(r"<script\b[^>]*\bsrc=", html)
    # the key numbers
    assert f"{metrics['imitation']['rms_pct']:.3g} %" in html
    assert f"{metrics['transfer']['initial_tip_error_pct']:.3g} %" in html
    assert f"{metrics['smoothing']['rms_pct']:.3g} %" in html
    for method in ("rwr", "power", "cmaes"):
        s = metrics["refinement"][method]
        assert f"{s['tip_error_pct_mean'][-1]:.3g} ± {s['tip_error_pct_std'][-1]:.2g} %" in html
    assert "iteration 5" in html
    assert "<th>robot modules</th><td>2</td>" in html and "<td>50 mm</td>" in html and "β ≤ 120°" in html
    # the synthetic reach is within reach at the scale that centres its module lengths
    assert f"{metrics['transfer']['scale']:.4g} (the scale that centres the module lengths" in html
    assert "<th>robot base turned by</th><td>0° (mounted along the arm's base frame)</td>" in html
    # text is escaped; no "seconds" in the metrics is fine
    assert "<b>escaped</b>" not in html and "&lt;b&gt;escaped&lt;/b&gt;" in html


def test_a_robot_of_many_modules_is_drawn_legibly(run):
    """Every module its own colour (the palette holds six), named once in the legend."""
    from matplotlib.colors import to_hex
    from octoskill import plots

    objects, _ = run
    tr = o.transfer(objects["chain"], o.StiffFlop(8))
    fig = plots.plot_module_parameters(tr, tr.problem.policy0)
    legend = fig.legends[0]
    modules = {t.get_text(): to_hex(h.get_color()) for t, h in zip(legend.get_texts(), legend.legend_handles)
               if t.get_text().startswith("module")}
    assert sorted(modules) == sorted(f"module {m}" for m in range(1, 9))
    assert len(set(modules.values())) == 8
    # each module's curves in its legend colour: 3 panels x 3 sources (extracted, policy, refined)
    for ax in fig.axes:
        drawn = [to_hex(line.get_color()) for line in ax.get_lines() if not line.get_label().startswith("limit")]
        assert all(drawn.count(c) >= 3 for c in modules.values())
    plots.plt.close(fig)


def test_tip_errors_in_the_tips_figure_are_the_rollouts(run):
    """At t = 0.2, 0.5, 1 the tips figure gives the errors E averages: the rollout's tips at those
    instants, not those of the frames drawn (0.20, 0.49, 1.00 of the 50)."""
    from octoskill import plots

    tr = run[0]["transfer"]
    prob = tr.problem
    # A policy well off the octopus, so that the frame nearest t = 0.5 (measured: 27.8 mm) and t =
    # 0.5 itself (30.9 mm) tell apart.
    off = prob.policy0 + 0.5 * np.random.default_rng(0).normal(size=prob.n_params) * prob.scale
    fig = plots.plot_tips(tr, off)
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    shown = np.array([[float(v) for v in re.findall(r"(\d+\.\d+) mm", title)] for title in titles])
    want = np.stack([np.linalg.norm(prob.rollouts(p)["tips"][0] - prob.targets, axis=1) for p in (prob.policy0, off)],
                    axis=1) * 1000
    np.testing.assert_allclose(shown, want, rtol=0, atol=0.005 + 1e-9)   # printed to 0.01 mm
    assert "t = 0.50 (arms drawn at t = 0.49)" in titles[1]
    plots.plt.close(fig)


def test_tip_error_figure_draws_the_floor_only_beyond_reach(run):
    """``plot_errors(experiment, floor_pct)``: a dashed line at the least error any policy reaches,
    named with it, where the targets are beyond the robot's reach; none where it reaches them."""
    from octoskill import plots

    exp = run[0]["experiment"]
    for floor, drawn in ((0.0, False), (None, False), (2.5, True)):
        fig = plots.plot_errors(exp, floor)
        lines = [line for line in fig.axes[0].get_lines() if "beyond the robot's reach" in line.get_label()]
        assert len(lines) == int(drawn)
        if drawn:
            assert set(lines[0].get_ydata()) == {floor} and "no policy below 2.5 %" in lines[0].get_label()
            assert fig.axes[0].get_ylim()[1] > floor
        plots.plt.close(fig)


def test_floor_is_shown_with_the_targets_beyond_reach():
    """The report's floor row names each target beyond the robot's reach (sim-09's gaps) and no other."""
    from octoskill.report import _floor_text

    assert _floor_text(1.64, [4.92, 0.0003, 0.0]) == "1.64 % (beyond reach at t = 0.2: 4.92 %)"
    assert _floor_text(3.0, [4.0, 5.0, 0.0]) == "3 % (beyond reach at t = 0.2: 4 %; t = 0.5: 5 %)"
    assert _floor_text(0.0, [0.0, 0.0, 0.0]) == "0 %"
    assert _floor_text(None, None) == "–"  # a summary from before the floor was recorded


def test_scale_is_shown_against_the_length_scale():
    from octoskill.report import _scale_text

    assert _scale_text(0.6, 0.5) == "0.6 (1.2 × the scale that centres the module lengths)"
    assert _scale_text(0.5, 0.5).endswith("(the scale that centres the module lengths within their limits)")
    assert _scale_text(0.5, None) == "0.5"      # a metrics.json of an older octoskill


def test_policy_is_described_as_chosen():
    from octoskill.report import _policy_text

    grid = dict(layout="grid", n_components=28, grid_cells=[2, 14], cells_t_tried=[6, 10, 14])
    assert _policy_text(grid) == ("a grid of 2 × 14 cells (K = 28), the fewest in t as good as the best of "
                                  "6, 10, 14 by the tip error before refinement")
    assert _policy_text({**grid, "cells_t_tried": None}) == "a grid of 2 × 14 cells (K = 28)"
    assert _policy_text(dict(layout="em", n_components=3, grid_cells=None)) == "EM components, K = 3"
    assert _policy_text(None) == "–"      # a metrics.json of an older octoskill


def test_mount_is_shown_with_why_it_was_turned():
    from octoskill.report import _mount_text

    assert _mount_text(0.0) == "0° (mounted along the arm's base frame)"
    assert _mount_text(8.6123) == "8.61° from the arm's base frame, so that the robot's tip reaches the targets"
    assert _mount_text(None) == "–"      # a metrics.json of an older octoskill


def test_write_report_error_leaves_no_files(run, tmp_path):
    """A figure that fails in a worker: the error reaches the caller; no temporary file stays."""
    from octoskill.report import write_report

    objects, metrics = run
    out = tmp_path / "report"
    with pytest.raises(AttributeError, match="runs"):  # plot_errors(None)
        write_report(out, metrics, **{**objects, "experiment": None})
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name]
    assert not (out / "report.html").exists()


def test_interactive_view(run):
    """The 3-D view's frames hold the arm, the robot's modules and tips at each time step."""
    from octoskill.plots import _octopus_points, interactive_view

    objects, _ = run
    tr = objects["transfer"]
    best = min(objects["experiment"].runs["rwr"], key=lambda r: r.error_pct[-1]).policy
    fig = interactive_view(tr, best, per_module=10, max_frames=20)
    n_mod = tr.robot.n_modules
    frames = fig["frames"]
    assert len(frames) == 20
    assert len(fig["layout"]["sliders"][0]["steps"]) == 20
    assert [b["label"] for b in fig["layout"]["updatemenus"][0]["buttons"]] == ["play", "pause"]
    # per frame: the arm and its tip, then per robot (before, after) its modules and tip
    assert all(len(f["data"]) == 2 + 2 * (n_mod + 1) == len(f["traces"]) for f in frames)
    assert max(frames[0]["traces"]) == len(fig["data"]) - 1
    octo = _octopus_points(tr) * 1e3
    last = frames[-1]["data"]
    np.testing.assert_allclose(np.c_[last[0]["x"], last[0]["y"], last[0]["z"]], octo[-1], atol=0.006)
    module = last[2 + n_mod + 1]  # module 1 after refinement, at t = 1
    start = np.c_[module["x"], module["y"], module["z"]][0]
    np.testing.assert_allclose(start, 0, atol=1e-9)  # the robot's base
    assert module["name"] == "robot module 1, after refinement" and len(module["x"]) == 11
    tip = last[-1]
    robot_tip = tr.robot.tip(tr.problem.motion(best))[-1] * 1e3
    np.testing.assert_allclose([tip["x"][0], tip["y"][0], tip["z"][0]], robot_tip, atol=0.006)


def test_figure_processes():
    import joblib
    from octoskill.report import _COST, FigureWork, _processes

    # One process per core, never more than there are files; joblib's -1 is every core.
    assert _processes(None) == min(len(_COST), joblib.cpu_count()) == _processes(-1)
    assert _processes(1) == 1 and _processes(10**6) == len(_COST)
    with pytest.raises(ValueError, match="n_jobs"):
        FigureWork(n_jobs=0)
    with pytest.raises(TypeError, match="n_jobs"):
        FigureWork(n_jobs="2")


def _started_work(run):
    """A FigureWork of one worker, drawing the arm's poses."""
    from octoskill.report import FigureWork

    work = FigureWork(n_jobs=2)
    assert work.submit_ready(chain=run[0]["chain"]) == ["arm_poses.png"]
    return work


def _gone(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_figure_work_block_stops_the_workers(run):
    """A ``with`` block that ends in an error: its workers are gone and its files removed when it ends."""
    with pytest.raises(RuntimeError, match="a step after the figures were handed out"):
        with _started_work(run) as work:
            pids = list(work._executor._processes)
            staging = work._staging
            assert pids and staging.is_dir()
            raise RuntimeError("a step after the figures were handed out")
    assert not staging.exists()
    assert all(_gone(pid) for pid in pids)


def test_figure_work_goes_when_dropped(run):
    """Dropped mid-figure, a FigureWork is freed at once, in the thread that drops it: no cycle
    (its futures' callbacks) leaves it to the garbage collector, which runs in whatever thread
    allocates, loky's own among them, where stopping the executor deadlocks."""
    import gc
    import weakref

    work = _started_work(run)
    staging, pids, ref = work._staging, list(work._executor._processes), weakref.ref(work)
    gc.disable()
    try:
        del work
        assert ref() is None
    finally:
        gc.enable()
    assert not staging.exists() and all(_gone(pid) for pid in pids)


def test_figure_work_stopped_right_after_a_hand_over_stops_cleanly(run, monkeypatch):
    """Stopped the moment a figure is handed out (a Ctrl-C then), loky's manager thread ends without
    an error of its own, whose traceback would follow the interrupt on stderr. Before the wait for
    it to take the job from its queue, 5 in 100 such stops failed there (a KeyError)."""
    import threading

    failed = []
    monkeypatch.setattr(threading, "excepthook", lambda a: failed.append(f"{a.thread.name}: {a.exc_type.__name__}"))
    for _ in range(100):
        with _started_work(run):
            pass
    assert failed == []
