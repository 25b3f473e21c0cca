"""Sweeps (octoskill.sweep, ``octoskill sweep CONFIG``) and joblib backends, locally and on a Dask cluster."""

from __future__ import annotations

import csv
import io
import json

import joblib
import numpy as np
import octoskill as o
import pytest
from octoskill.cli import main
from octoskill.experiment import parallel_jobs
from octoskill.sweeps import METRICS, SOURCES, load_config, sweep

# A coarse grid keeps every run cheap (DS-GMR on 12 x 15 points).
SMALL = {"smooth.n_s": [12], "smooth.n_t": [15]}
# Two settings x two seeds on the small reach: 4 runs.
GRID = {**SMALL, "dsgmr.n_components": [3, 6]}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "small.npz"
    o.save_demonstration(o.synthetic_reach(seed=2, n_frames=30, n_points=40), path)
    return str(path)


@pytest.fixture(scope="module")
def local(recording):
    return sweep(GRID, recordings=[recording], seeds=[0, 1])


def test_table_is_tidy(local, recording):
    assert local.settings == ["smooth.n_s", "smooth.n_t", "dsgmr.n_components"]
    assert local.columns == ["recording", "seed", *local.settings, *METRICS]
    assert [(r["dsgmr.n_components"], r["seed"]) for r in local.rows] == [(3, 0), (3, 1), (6, 0), (6, 1)]
    assert all(r["recording"] == recording for r in local.rows)
    imit = local.column("imitation.rms_pct")
    assert np.isfinite(imit).all() and (imit > 0).all()
    # A sweep that stops at DS-GMR leaves the later stages' metrics empty.
    assert np.isnan(local.column("refine.tip_error_pct")).all()
    # The same numbers as the pipeline called by hand.
    demo = o.load_demonstration(recording)
    chain = o.decompose(o.smooth(demo, n_s=12, n_t=15))
    model = o.DSGMR(n_components=6, random_state=1).fit(chain)
    e = np.linalg.norm(model.reproduce().positions() - chain.positions(), axis=-1)
    assert local.rows[3]["imitation.rms_pct"] == pytest.approx(100 * np.sqrt((e**2).mean()) / chain.arm_length,
                                                                rel=1e-12)


def test_settings_reach_their_function(recording):
    """Each stage's setting changes what that stage reports (so it was passed on)."""
    r = sweep({**SMALL, "smooth.degree": [4, 7], "refine.n_iter": [1, 4], "refine.n_init": [5]},
              recordings=[recording], seeds=[0])
    assert r.column("smoothing.degree").tolist() == [4, 4, 7, 7]
    rms = r.column("smoothing.rms_pct")
    assert rms[0] > rms[2]  # degree 4 fits worse than degree 7
    tip = r.column("refine.tip_error_pct")
    assert np.isfinite(tip).all() and np.isfinite(r.column("transfer.tip_error_pct")).all()
    assert tip[1] <= tip[0] and tip[3] <= tip[2]  # best so far: more iterations never worse


def test_continuity_reaches_the_transfer_and_costs_the_shape(recording):
    """``transfer.continuity`` reaches the extraction: a pull between time steps moves the module ends
    off the arm (``transfer.shape_error_pct``), which the default keeps on it where the limits allow
    (measured on this reach: 3e-15 and 6.8 %)."""
    r = sweep({**SMALL, "transfer.continuity": [0.0, 0.1]}, recordings=[recording], until="transfer")
    shape = r.column("transfer.shape_error_pct")
    assert shape[1] > shape[0] + 1.0, shape
    assert (r.column("transfer.reach_floor_pct") == 0).all()  # the pull changes the motion, not the targets


def test_sweep_reports_the_floor_where_targets_are_beyond_reach(recording):
    """``transfer.reach_floor_pct``: at a third of the arm's scale the targets are beyond the robot's
    reach with its base fixed (measured 28.7 %), and within it with the base turned."""
    r = sweep({**SMALL, "transfer.scale": [0.3], "transfer.mount": ["fixed", "auto"]}, recordings=[recording],
              until="transfer")
    floor = r.column("transfer.reach_floor_pct")
    assert floor[0] > 10 and floor[1] == 0, floor
    assert (r.column("transfer.tip_error_pct") >= floor - 1e-9).all()


def test_robot_settings_reach_the_transfer(recording):
    """``robot.*`` builds the robot the transfer goes to, and runs the sweep as far as the transfer."""
    r = sweep({**SMALL, "robot.n_modules": [2, 3], "robot.module_length": [0.04]}, recordings=[recording])
    tip = r.column("transfer.tip_error_pct")
    assert np.isfinite(tip).all() and np.isnan(r.column("refine.tip_error_pct")).all()
    chain = o.decompose(o.smooth(o.load_demonstration(recording), n_s=12, n_t=15))
    for row, n in zip(r.rows, (2, 3)):
        by_hand = o.transfer(chain, o.StiffFlop(n, 0.04), random_state=0)
        assert row["transfer.tip_error_pct"] == pytest.approx(by_hand.initial_tip_error_pct, rel=1e-12)
        assert row["transfer.shape_error_pct"] == pytest.approx(by_hand.shape_error_pct, rel=1e-12, abs=1e-12)
        assert row["transfer.reach_floor_pct"] == by_hand.reach_floor_pct
    assert tip[0] != tip[1]
    with pytest.raises(ValueError, match="robot.bogus"):
        sweep({**SMALL, "robot.bogus": [1]}, recordings=[recording])


def test_markdown_table(local):
    text = local.table("imitation.rms_pct", rows="dsgmr.n_components")
    lines = text.splitlines()
    assert lines[0] == "| dsgmr.n_components | imitation.rms_pct |"
    assert len(lines) == 4
    mean3 = np.mean([r["imitation.rms_pct"] for r in local.rows if r["dsgmr.n_components"] == 3])
    assert lines[2] == f"| 3 | {mean3:.3g} |"


def test_files_and_no_clobbering(tmp_path, recording):
    out = tmp_path / "sw"
    r = sweep({**SMALL, "dsgmr.kp": [300.0]}, recordings=[recording], out=out)
    assert set(r.files) >= {"csv", "png"}
    rows = list(csv.DictReader(io.StringIO((out / "sweep.csv").read_text())))
    assert len(rows) == 1 and float(rows[0]["dsgmr.kp"]) == 300.0
    assert float(rows[0]["imitation.rms_pct"]) == pytest.approx(r.rows[0]["imitation.rms_pct"], rel=1e-15)
    before = (out / "sweep.csv").read_bytes()
    with pytest.raises(FileExistsError, match="sweep.csv"):
        sweep({**SMALL, "dsgmr.kp": [500.0]}, recordings=[recording], out=out)
    assert (out / "sweep.csv").read_bytes() == before
    sweep({**SMALL, "dsgmr.kp": [500.0]}, recordings=[recording], out=out, overwrite=True)
    assert (out / "sweep.csv").read_bytes() != before


@pytest.mark.parametrize("grid, match", [
    ({"dsgmr.n_component": [3]}, "'n_component' is not an argument.*n_components"),
    ({"gmm.n_components": [3]}, "stage must be one of"),
    ({"n_components": [3]}, "'stage.argument'"),
    ({"dsgmr.random_state": [3]}, "not an argument a sweep can set"),
    ({"dsgmr.kp": []}, "at least one value"),
])
def test_bad_grid(grid, match):
    with pytest.raises(ValueError, match=match):
        sweep(grid)


def test_bad_arguments(recording):
    with pytest.raises(TypeError, match="grid"):
        sweep({"dsgmr.kp": 5})
    with pytest.raises(FileNotFoundError, match="nope.npz"):
        sweep(GRID, recordings=["nope.npz"])
    with pytest.raises(ValueError, match="synthetic:x"):
        sweep(GRID, recordings=["synthetic:x"])
    with pytest.raises(ValueError, match="until"):
        sweep({"refine.n_iter": [2]}, recordings=[recording], until="dsgmr")
    with pytest.raises(TypeError, match="seeds"):
        sweep(GRID, seeds=[0.5])


def test_builtin_sources():
    """Built-in names: one entry per source; datasets members by name."""
    assert set(SOURCES) == {"synthetic", "datasets"}
    assert SOURCES["synthetic"]("4").name == o.synthetic_reach(seed=4).name
    pytest.importorskip("octoskill.datasets")
    assert SOURCES["datasets"]("sim-03").name == "sim-03"
    with pytest.raises(ValueError, match="sim-99"):
        SOURCES["datasets"]("sim-99")


def test_cli(tmp_path, recording, capsys):
    cfg = tmp_path / "sw.json"
    cfg.write_text(json.dumps({"recordings": [recording], "seeds": [0], "grid": {**SMALL, "dsgmr.kp": [200, 600]},
                               "tables": [{"metric": "imitation.max_pct", "rows": "dsgmr.kp"}]}))
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert f"`octoskill sweep {cfg}`" in out and "| dsgmr.kp | imitation.max_pct |" in out
    assert (tmp_path / "o" / "sweep.csv").is_file() and (tmp_path / "o" / "sweep.png").is_file()
    # Again without --force: refused, one line, exit 2.
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("octoskill: error: ") and "--force" in err[0]
    bad = tmp_path / "bad.json"
    for text, match in [("{\"grid\": {\"dsgmr.kp\": [1]}, \"seed\": [0]}", "unknown key"),
                        ("{\"grid\": ", "line 1: not valid JSON"),
                        ("{\"recordings\": []}", "no 'grid'")]:
        bad.write_text(text)
        assert main(["sweep", str(bad)]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and match in err[0], err


def test_toml_config(tmp_path):
    pytest.importorskip("tomllib")
    cfg = tmp_path / "sw.toml"
    cfg.write_text('seeds = [0, 1]\n[grid]\n"dsgmr.kp" = [200.0, 600.0]\n')
    assert load_config(cfg) == {"seeds": [0, 1], "grid": {"dsgmr.kp": [200.0, 600.0]}}


def test_example_configs_are_valid():
    """Every configuration in examples/ names real settings, recordings and metrics."""
    import pathlib

    from octoskill.sweeps import _check_grid, _check_recordings

    paths = sorted((pathlib.Path(__file__).parent.parent / "examples").glob("sweep_*.json"))
    assert len(paths) >= 5
    for path in paths:
        config = load_config(path)
        settings = _check_grid(config["grid"])
        _check_recordings(config.get("recordings", ["synthetic:0"]))
        assert {t["metric"] for t in config["tables"]} <= set(METRICS), path.name
        assert {t.get("rows") for t in config["tables"]} - {None} <= set(settings[0]), path.name
    assert len(_check_grid(load_config(paths[0].with_name("sweep_defaults.json"))["grid"])) == 24


def test_parallel_jobs_honours_the_backend():
    assert parallel_jobs(None) is None and parallel_jobs(1) is None and parallel_jobs(2) == 2
    with joblib.parallel_config(backend="threading"):
        assert parallel_jobs(None) == -1 and parallel_jobs(1) is None
    with joblib.parallel_config(n_jobs=3):
        assert parallel_jobs(None) == 3


# ---------------------------------------------------------------------------
# A real Dask cluster


class _CountTasks:
    """Worker plugin: tasks this worker process has executed (executing -> memory)."""

    name = "octoskill-test-count"

    def setup(self, worker):
        self.n = 0

    def transition(self, key, start, finish, **kwargs):
        if start == "executing" and finish == "memory":
            self.n += 1


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("dask.distributed")
    # Worker processes, as on a cluster: 2 workers of 1 thread each.
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=40) as lc, \
            distributed.Client(lc) as client:
        plugin = type("CountTasks", (_CountTasks, distributed.WorkerPlugin), {})()
        client.register_plugin(plugin)
        yield client


def _executed(client):
    """Tasks each worker has executed so far, counted in the worker process."""
    return client.run(lambda dask_worker: dask_worker.plugins[_CountTasks.name].n)


def test_experiment_and_sweep_on_dask(cluster, recording, local):
    import time

    problem = o.transfer(o.decompose(o.smooth(o.load_demonstration(recording))), random_state=0).problem
    kw = dict(n_runs=4, n_init=10, n_iter=5, methods=("rwr", "power"), random_state=3)
    t0 = time.perf_counter()
    seq = o.run_experiment(problem, **kw)
    t_seq = time.perf_counter() - t0
    before = _executed(cluster)
    t0 = time.perf_counter()
    with joblib.parallel_config(backend="dask"):
        dist = o.run_experiment(problem, **kw)   # n_jobs=None: the cluster's workers
    t_dask = time.perf_counter() - t0
    after = _executed(cluster)
    ran = {w: after[w] - before.get(w, 0) for w in after}
    # 2 methods x 2 batches of 2 runs: 4 tasks, spread over both workers.
    assert sum(ran.values()) >= 4 and min(ran.values()) >= 1, ran
    for m in kw["methods"]:
        np.testing.assert_array_equal(dist.errors(m), seq.errors(m))

    before = after
    with joblib.parallel_config(backend="dask"):
        on_cluster = sweep(GRID, recordings=[recording], seeds=[1])
    after = _executed(cluster)
    assert sum(after[w] - before.get(w, 0) for w in after) >= 2
    assert len(on_cluster.rows) == 2
    for a, b in zip(on_cluster.rows, [r for r in local.rows if r["seed"] == 1]):
        assert {k: a[k] for k in ("recording", "seed", *GRID)} == {k: b[k] for k in ("recording", "seed", *GRID)}
        # dask's workers run BLAS on one thread (it sets OMP_NUM_THREADS=1),
        # this process perhaps on two, which reorders sums inside a matrix
        # product: the last bit may differ (seen: 6.490639916426394 against
        # ...392). NaN (a stage not run) equals NaN.
        np.testing.assert_allclose([a[m] for m in METRICS if m != "seconds"],
                                   [b[m] for m in METRICS if m != "seconds"], rtol=1e-12, atol=0)
    print(f"\nrun_experiment {kw}: sequential {t_seq:.2f} s, dask (2 workers) {t_dask:.2f} s")


def test_parquet(tmp_path, recording):
    """With pyarrow installed, sweep.parquet holds the same table as sweep.csv (NaN as null)."""
    pq = pytest.importorskip("pyarrow.parquet")
    r = sweep({**SMALL, "dsgmr.kp": [300.0, 600.0]}, recordings=[recording], out=tmp_path)
    assert r.files["parquet"] == str(tmp_path / "sweep.parquet")
    table = pq.read_table(tmp_path / "sweep.parquet")
    assert table.column_names == r.columns
    rows = table.to_pylist()
    assert [row["dsgmr.kp"] for row in rows] == [300.0, 600.0]
    assert [row["imitation.rms_pct"] for row in rows] == [row["imitation.rms_pct"] for row in r.rows]
    assert rows[0]["refine.tip_error_pct"] is None  # a stage that did not run
