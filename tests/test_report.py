"""The figures and the HTML report: every file written, valid, embedded, no leftovers."""

import base64
import re

import numpy as np
import octoskill as o
import pytest
from octoskill.pipeline import DEFAULTS, imitation_errors

PIL = pytest.importorskip("PIL.Image")

PNGS = ["smoothing.png", "surfaces.png", "arm_poses.png", "primitives.png", "robot_surfaces.png",
        "module_parameters.png", "tips.png", "tip_error.png"]


@pytest.fixture(scope="module")
def run():
    demo = o.synthetic_reach(seed=0)
    arm = o.smooth(demo)
    chain = o.decompose(arm)
    model = o.DSGMR(DEFAULTS["n_components"], kp=DEFAULTS["kp"], random_state=0).fit(chain)
    rep = model.reproduce()
    tr = o.transfer(chain, o.StiffFlop(), n_components=3, kp=400.0)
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
                     "extraction_tip_error_pct": tr.extraction_error_pct, "method": tr.method,
                     "scale": tr.scale, "projected_time_steps": tr.n_projected},
        "refinement": {m: {k: v for k, v in s.items() if k != "violations"}
                       for m, s in summary.items()},
        "constraint_violations": int(sum(s["violations"] for s in summary.values())),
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

    for name in PNGS:
        with PIL.open(out / name) as im:
            im.verify()
        with PIL.open(out / name) as im:
            assert im.format == "PNG"
            w, h = im.size
            assert 400 <= w <= 3000 and 250 <= h <= 2500, (name, im.size)
    with PIL.open(out / "animation.gif") as im:
        assert im.format == "GIF"
        assert im.n_frames > 1

    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>")
    # self-contained: every figure embedded, nothing fetched
    for name in PNGS + ["animation.gif"]:
        data = base64.b64encode((out / name).read_bytes()).decode("ascii")
        assert data in html, name
    assert html.count('src="data:image/png;base64,') == len(PNGS)
    assert html.count('src="data:image/gif;base64,') == 1
    assert not re.search(r'(src|href)="(?!data:)', html)
    # the key numbers
    assert f"{metrics['imitation']['rms_pct']:.3g} %" in html
    assert f"{metrics['transfer']['initial_tip_error_pct']:.3g} %" in html
    assert f"{metrics['smoothing']['rms_pct']:.3g} %" in html
    for method in ("rwr", "power", "cmaes"):
        s = metrics["refinement"][method]
        assert f"{s['tip_error_pct_mean'][-1]:.3g} ± {s['tip_error_pct_std'][-1]:.2g} %" in html
    assert "iteration 5" in html
    # text is escaped; no "seconds" in the metrics is fine
    assert "<b>escaped</b>" not in html and "&lt;b&gt;escaped&lt;/b&gt;" in html
