"""Transfer to STIFF-FLOP and self-refinement."""

import numpy as np
import octoskill as o
import pytest
from octoskill.extraction import extract_modules, from_uve, to_uve
from octoskill.problem import EVAL_TIMES
from reference import from_uve_reference, to_uve_reference


def test_chord_extraction_puts_the_tip_on_the_arm(transferred):
    tr = transferred
    assert tr.n_projected == 0
    tips = tr.robot.tip(tr.params)
    # The chord method makes every module end on the arm: only round-off remains.
    assert np.abs(tips - tr.octopus_tips).max() <= 1e-9 * tr.octopus.arm_length
    assert tr.robot.within_limits(tr.params).all()


def test_frame_methods_are_consistent(transferred):
    oct_ = transferred.octopus
    j = extract_modules(oct_, 2, "journal")
    b = extract_modules(oct_, 2, "base")
    np.testing.assert_array_equal(j[:, 1], b[:, 1])   # module 2 measured alike
    np.testing.assert_allclose(j[:, :, 2], b[:, :, 2])  # L = sum dL in both
    assert np.isfinite(j).all()


def test_uve_roundtrip():
    p = np.array([[0.3, 0.7, 0.06], [-2.0, 1e-9, 0.05], [0.0, 0.0, 0.09]])
    np.testing.assert_allclose(to_uve(from_uve(to_uve(p, 0.05), 0.05), 0.05), to_uve(p, 0.05),
                               atol=1e-15)


def test_uve_maps_match_the_numpy_reference():
    """to_uve is numpy's arithmetic exactly; from_uve's arctan2 differs from numpy's by at most
    one ulp of pi (measured 4.4e-16 on 6,000 triples)."""
    rng = np.random.default_rng(2)
    p = np.stack([rng.uniform(-np.pi, np.pi, (50, 4)), rng.uniform(0, 3, (50, 4)),
                  rng.uniform(0.01, 0.2, (50, 4))], axis=-1)
    uve = to_uve(p, 0.05)
    assert uve.shape == (50, 4, 3)
    np.testing.assert_allclose(uve, to_uve_reference(p, 0.05), rtol=0, atol=1e-15)
    np.testing.assert_allclose(from_uve(uve, 0.05), from_uve_reference(uve, 0.05), rtol=0, atol=1e-15)
    np.testing.assert_allclose(from_uve(uve, 0.05), p, rtol=0, atol=1e-14)
    assert from_uve(np.zeros(3), 0.05).tolist() == [0.0, 0.0, 0.05]   # alpha = 0 at beta = 0


@pytest.mark.parametrize("call, exc, name", [
    (lambda: to_uve(np.zeros((2, 4)), 0.05), ValueError, "params"),
    (lambda: to_uve([[np.nan, 0, 0]], 0.05), ValueError, "params"),
    (lambda: from_uve([[0, np.inf, 0]], 0.05), ValueError, "uve"),
    (lambda: from_uve("uve", 0.05), TypeError, "uve"),
    (lambda: to_uve(np.zeros(3), 0.0), ValueError, "l0"),
    (lambda: from_uve(np.zeros(3), "x"), TypeError, "l0"),
])
def test_uve_bad_input(call, exc, name):
    with pytest.raises(exc, match=name):
        call()


def test_policy_rollout_matches_python_kinematics(transferred):
    prob = transferred.problem
    motion = prob.motion(prob.policy0)
    out = prob.rollouts(prob.policy0)
    # Tips at the evaluation times from the Rust motion, interpolated in (u, v, L).
    t = np.linspace(0, 1, motion.shape[0])
    uve = to_uve(motion, prob.robot.module_length)
    tips = []
    for te in EVAL_TIMES:
        q = np.array([[np.interp(te, t, uve[:, m, c]) for c in range(3)] for m in range(2)])
        tips.append(prob.robot.tip(from_uve(q, prob.robot.module_length)))
    np.testing.assert_allclose(out["tips"][0], np.array(tips), atol=1e-12)
    err = np.linalg.norm(np.array(tips) - prob.targets, axis=1)
    np.testing.assert_allclose(out["error"][0], err.mean(), rtol=1e-12)
    np.testing.assert_allclose(out["reward"][0], np.exp(-prob.gamma * err).mean(), rtol=1e-12)


def test_rollouts_never_leave_the_limits(transferred):
    prob = transferred.problem
    rng = np.random.default_rng(0)
    wild = prob.policy0 + rng.normal(0, 2.0, (300, prob.n_params)) * prob.scale
    out = prob.rollouts(wild)
    assert out["projected"].sum() > 0  # the test really exercised the limits
    assert out["violations"].sum() == 0
    for pol in wild[:20]:
        assert prob.robot.within_limits(prob.motion(pol)).all()


def test_rwr_step_is_the_conditional_gaussian():
    """The RWR step's mean and factor against the textbook conditioning of the
    reward-weighted Gaussian over [outcome; policy] (a 39-D covariance, sliced)."""
    from octoskill.refinement import _conditioned

    rng = np.random.default_rng(4)
    r, m, p = 3, 20, 30
    y = rng.normal(size=(r, m, 9)) * rng.uniform(0.01, 1, 9)
    z = rng.normal(size=(r, m, p)) + y @ rng.normal(size=(9, p))  # policies depend on outcomes
    w = rng.uniform(0.1, 1, (r, m))
    w /= w.sum(axis=1, keepdims=True)
    target = rng.normal(size=9) * 0.1
    mean, e = _conditioned(y, z, w, target)
    for k in range(r):
        x = np.concatenate([y[k], z[k]], axis=1)
        mu = w[k] @ x
        cov = (x - mu).T @ ((x - mu) * w[k][:, None])
        s_yy = cov[:9, :9] + 1e-8 * np.eye(9)  # the step's ridge
        s_yz, s_zz = cov[:9, 9:], cov[9:, 9:]
        want_m = mu[9:] + s_yz.T @ np.linalg.solve(s_yy, target - mu[:9])
        want_c = s_zz - s_yz.T @ np.linalg.solve(s_yy, s_yz)
        # Same quantities by different algebra: round-off of a solve with
        # condition number ~1e4 (smallest eigenvalue of s_yy ~1e-4).
        np.testing.assert_allclose(mean[k], want_m, rtol=0, atol=1e-10 * np.abs(want_m).max())
        np.testing.assert_allclose(e[k].T @ e[k], want_c, rtol=0, atol=1e-10 * np.abs(want_c).max())


def test_rwr_beats_cmaes_and_reaches_two_percent(transferred):
    exp = o.run_experiment(transferred.problem, n_runs=8, n_iter=40, random_state=0)
    final = {m: exp.errors(m)[:, -1].mean() for m in exp.runs}
    assert final["rwr"] <= 2.0
    assert final["rwr"] < final["cmaes"]
    for e in (exp.errors(m) for m in exp.runs):
        assert (np.diff(e, axis=1) <= 0).all()  # best so far never gets worse
    assert all(s["violations"] == 0 for s in exp.summary().values())


def test_same_seed_same_numbers_sequential_or_parallel(transferred):
    a = o.run_experiment(transferred.problem, n_runs=4, n_iter=6, random_state=5)
    b = o.run_experiment(transferred.problem, n_runs=4, n_iter=6, random_state=5, n_jobs=2,
                         batch_size=1)
    c = o.run_experiment(transferred.problem, n_runs=4, n_iter=6, random_state=6)
    for m in a.runs:
        np.testing.assert_array_equal(a.errors(m), b.errors(m))
    assert not np.array_equal(a.errors("rwr"), c.errors("rwr"))


def test_refine_single_run(transferred):
    r = o.refine(transferred.problem, "rwr", n_init=20, n_iter=10, random_state=1)
    assert r.error_pct.shape == (11,) and r.rollout_error_pct.shape == (30,)
    again = o.refine(transferred.problem, "rwr", n_init=20, n_iter=10, random_state=1)
    np.testing.assert_array_equal(r.error_pct, again.error_pct)


@pytest.mark.parametrize("kwargs, exc, match", [
    (dict(method="sgd"), ValueError, "method"),
    (dict(n_init=1), ValueError, "n_init"),
    (dict(n_iter=-1), ValueError, "n_iter"),
    (dict(sigma0=-1.0), ValueError, "sigma0"),
    (dict(n_best=1), ValueError, "n_best"),
])
def test_refine_bad_arguments(transferred, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        o.refine(transferred.problem, **kwargs)


def test_transfer_bad_arguments(chain):
    with pytest.raises(TypeError, match="chain"):
        o.transfer(chain.x)
    with pytest.raises(TypeError, match="robot"):
        o.transfer(chain, robot="stiff-flop")
    with pytest.raises(ValueError, match="method"):
        o.transfer(chain, method="best")
    with pytest.raises(ValueError, match="scale"):
        o.transfer(chain, scale=-1.0)
    with pytest.raises(ValueError, match="n_modules"):
        o.StiffFlop(n_modules=0)
    with pytest.raises(ValueError, match="module_length"):
        o.StiffFlop(module_length=0.0)


def test_three_modules(chain):
    tr = o.transfer(chain, o.StiffFlop(n_modules=3, module_length=0.04), random_state=0)
    assert tr.params.shape == (chain.n_t, 3, 3)
    assert tr.robot.within_limits(tr.params).all()
    assert np.isfinite(tr.initial_tip_error_pct)
