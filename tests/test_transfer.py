"""Transfer to STIFF-FLOP and self-refinement."""

import pickle

import numpy as np
import octoskill as o
import pytest
from octoskill.defaults import ROBOT_MODEL, TRANSFER
from octoskill.extraction import extract_modules, from_uve, to_uve
from octoskill.problem import EVAL_TIMES, RefinementProblem
from reference import (
    from_uve_reference,
    rollout_motion_reference,
    rollout_uve_reference,
    tips_between_steps_reference,
    to_uve_reference,
)


def test_chord_extraction_puts_the_tip_on_the_arm(chain):
    tr = o.transfer(chain, method="chord")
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


def test_uve_jacobian_matches_central_differences():
    """The derivatives of to_uve the tip extraction's least squares is given, against central
    differences of the Rust map (step 1e-6: truncation error ~1e-12; measured 3e-10 at most, the
    round-off of a difference of step 1e-6)."""
    from octoskill.extraction import _uve_jacobian

    rng = np.random.default_rng(0)
    p = np.stack([rng.uniform(-4, 4, 50), rng.uniform(0, 2.1, 50), rng.uniform(0.05, 0.09, 50)], axis=1)
    h = 1e-6
    numeric = np.stack([(to_uve(p + h * np.eye(3)[j], 0.05) - to_uve(p - h * np.eye(3)[j], 0.05)) / (2 * h)
                        for j in range(3)], axis=-1)
    np.testing.assert_allclose(_uve_jacobian(p, 0.05), numeric, rtol=0, atol=1e-8)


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


def _one_substep(prob):
    """Whether the integrator takes one Euler step per grid step: max(sqrt(kP), kV / 2) dt <= 0.5
    (the rule of octoskill.dynamics.integrate); so it does for the transferred policy (0.41)."""
    return max(np.sqrt(prob.kp), prob.kv / 2) / (prob.n_t - 1) <= 0.5


def _reference_motion(prob, policy, x0=None, v0=None):
    r = prob.robot
    assert _one_substep(prob)
    return rollout_motion_reference(prob.priors, prob.residual_cov, prob.s, prob.module_of_link, prob.n_t,
                                    prob.kp, prob.kv, 1, r.module_length, r.max_stretch, r.max_bending,
                                    policy, x0, v0)


def test_rollout_from_a_given_state_starts_exactly_there(transferred):
    """An initial-value problem: the module parameters at t = 0 are x0 projected onto the limits,
    and the whole motion is the reference integrator's from (x0, v0).

    The reference regresses, averages and integrates in numpy: measured 4.4e-16 apart at most
    (angles in rad, lengths in m); 1e-13 leaves room for round-off through 49 integration steps.
    """
    # The mechanism, from the attractor at rest as the base case (the transfer
    # itself starts from the demonstration: test_transfer_starts_where_the_demonstration_starts).
    base = transferred.problem._replace(x0=None, v0=None)
    l0 = base.robot.module_length
    pol = base.policy0
    x0 = np.array([[0.4, -0.3, 0.2], [2.5, 0.5, 0.9]])        # module 2 bends and stretches too far
    v0 = np.array([[1.0, 0.5, -0.2], [-0.4, 0.0, 0.3]])
    rest = base.motion(pol)
    np.testing.assert_allclose(rest, _reference_motion(base, pol), rtol=0, atol=1e-13)
    for x, v in [(x0, None), (x0, v0), (None, v0)]:
        prob = base._replace(x0=x, v0=v)
        motion = prob.motion(pol)
        np.testing.assert_allclose(motion, _reference_motion(prob, pol, x, v), rtol=0, atol=1e-13)
        if x is not None:
            start, moved = base.robot.clip_modules(from_uve(x, l0))
            np.testing.assert_array_equal(motion[0], start)
            assert moved.tolist() == [False, True]
        else:
            np.testing.assert_array_equal(motion[0], rest[0])
        # The start matters (measured: 2.2 rad with x0, 4.9e-3 rad with v0 alone).
        assert np.abs(motion - rest).max() > 1e-3
        out = prob.rollouts(pol)
        assert out["violations"][0] == 0 and out["projected"][0] == (x is not None)
    # v0 = 0 is the default, bit for bit.
    np.testing.assert_array_equal(base._replace(v0=np.zeros((2, 3))).motion(pol), rest)
    # v0 is the integrator's velocity: one Euler step per grid step here, so the motion's own
    # first difference is (x1 - x0) / dt = v0 + dt (kP (y0 - x0) - kV v0), with y0 the attractor
    # at t = 0, which is where the default rollout starts (inside the limits, so unprojected).
    dt = 1 / (base.n_t - 1)
    assert _one_substep(base)
    y0 = to_uve(rest[0], l0)
    inside = np.array([[0.4, -0.3, 0.2], [0.5, 0.2, 0.3]])
    x = to_uve(base._replace(x0=inside, v0=v0).motion(pol), l0)
    np.testing.assert_allclose(x[0], inside, rtol=0, atol=1e-15)
    # Measured 8.8e-15 apart: round-off of (u, v, e) -> (alpha, beta, L) and back, over dt.
    np.testing.assert_allclose((x[1] - x[0]) / dt, v0 + dt * (base.kp * (y0 - inside) - base.kv * v0),
                               rtol=0, atol=1e-13)


def test_transfer_starts_where_the_demonstration_starts(transferred):
    """The transferred policy's rollouts start at the extracted modules' first state, moving as they do."""
    prob, params = transferred.problem, transferred.params
    l0 = prob.robot.module_length
    uve = to_uve(params, l0)
    np.testing.assert_allclose(prob.x0, uve[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(prob.v0, (uve[1] - uve[0]) * (prob.n_t - 1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(prob.motion(prob.policy0)[0], params[0], rtol=0, atol=1e-12)


def _with_outputs(prob, outputs):
    """prob.policy0 with the centres' (u, v, e) replaced by outputs (K, 3)."""
    p = prob.policy0.copy()
    p[:prob.n_components * 5].reshape(-1, 5)[:, 2:] = outputs
    return p


def test_basis_is_the_motion_before_the_limits(transferred):
    """h + g @ outputs is the numpy reference's motion before the limits, for any outputs, from rest on
    the attractor and from a moving state; and rollouts of policies that share a basis (one call)
    give what each gives alone.

    The reference regresses, averages and integrates in numpy; the basis sums the same terms in
    another order (measured 8.9e-16 apart at most, for motions up to 1.9): 1e-12 leaves room for
    round-off through 49 steps. A basis that dropped the attractor's share of the start (x0 = None) is off
    by the size of the motion."""
    base = transferred.problem
    k = base.n_components
    rng = np.random.default_rng(3)
    for x0, v0 in [(None, None), (base.x0, base.v0)]:
        prob = base._replace(x0=x0, v0=v0)
        assert _one_substep(prob)
        g, h = prob.basis()
        assert g.shape == (prob.n_t, prob.n_modules, k) and h.shape == (prob.n_t, prob.n_modules, 3)
        outputs = prob.policy0[:k * 5].reshape(k, 5)[:, 2:] + rng.normal(0, 0.3, (4, k, 3))
        policies = np.stack([_with_outputs(prob, y) for y in outputs])
        for y, pol in zip(outputs, policies):
            want = rollout_uve_reference(prob.priors, prob.residual_cov, prob.s, prob.module_of_link, prob.n_t,
                                         prob.kp, prob.kv, 1, pol, x0, v0)
            np.testing.assert_allclose(h + g @ y, want, rtol=0, atol=1e-12)
        together = prob.rollouts(policies)
        for i, pol in enumerate(policies):
            alone = prob.rollouts(pol)
            np.testing.assert_allclose(together["tips"][i], alone["tips"][0], rtol=0, atol=1e-14)
            assert together["projected"][i] == alone["projected"][0]
    with pytest.raises(ValueError, match="policy"):
        base.basis(np.zeros(3))


def test_transfer_imitates_the_extracted_motion(transferred):
    """A grid policy's outputs are the least-squares fit of its own motion to the extracted one:
    the normal equations hold, and the motion follows the extraction more closely than with the
    cells fitted to the attractor (the model's own outputs)."""
    prob, model = transferred.problem, transferred.model
    uve = to_uve(transferred.params, prob.robot.module_length)
    g, h = prob.basis()
    k = prob.n_components
    gm = g.reshape(-1, k)

    def residual(outputs):
        return (h + g @ outputs - uve).reshape(-1, 3)

    own = prob.policy0[:k * 5].reshape(k, 5)[:, 2:]
    # Normal equations, relative to their terms' size (round-off of a 98 x 32 least squares).
    np.testing.assert_allclose(gm.T @ residual(own), 0, atol=1e-10 * np.abs(gm).sum() * np.abs(uve).max())
    fitted = model.means_[:, 2:]
    assert not np.allclose(own, fitted)
    rms = {name: np.sqrt((residual(y) ** 2).mean()) for name, y in (("policy", own), ("attractor fit", fitted))}
    assert rms["policy"] < 0.7 * rms["attractor fit"], rms
    # Only the outputs moved; the cells' place and shape are the model's.
    np.testing.assert_array_equal(prob.policy0[~prob.refined], _with_outputs(prob, fitted)[~prob.refined])
    np.testing.assert_allclose(transferred.initial_tip_error_pct, prob.rollouts(prob.policy0)["error_pct"][0],
                               rtol=1e-12)


def test_tip_extraction_puts_the_tip_on_the_octopus_where_it_can(transferred, chain):
    """The "tip" extraction (the default) within the limits: the tip lands on the octopus tip at every
    time step of the synthetic reach (measured 2e-9 m at most: the solver's tolerance), where the
    chord extraction, module by module, reaches it too on this reach but not beyond the limits."""
    tr = transferred
    assert tr.method == "tip" and tr.n_projected == 0
    err = np.linalg.norm(tr.robot.tip(tr.params) - tr.octopus_tips, axis=1)
    assert err.max() < 1e-6 * tr.octopus.arm_length
    assert tr.robot.within_limits(tr.params).all()
    # A reach whose arm bends further than two modules may: the chord clips module by module and
    # misses the tip by more than "tip", which spends the limits where the tip needs them.
    bent = o.LinkChain(tr.octopus.x * np.array([1, 1, 2.2, 1]), tr.octopus.base_rotation)
    robot = tr.robot
    tip_err = {m: np.linalg.norm(robot.tip(extract_modules(bent, 2, m, robot)) - bent.tip() @ bent.base_rotation,
                                 axis=1).mean() for m in ("chord", "tip")}
    assert tip_err["tip"] < 0.5 * tip_err["chord"], tip_err


def _module_ends_off_the_arm_pct(tr, params):
    """Mean distance of the robot's module ends (its tip left out) from the arm's points at the module
    boundaries, % of the arm length."""
    from octoskill.extraction import module_of_link

    n_m = tr.robot.n_modules
    mol = module_of_link(tr.octopus.n_links, n_m)
    ends = [np.flatnonzero(mol == m)[-1] + 1 for m in range(n_m - 1)]
    off = tr.robot.module_frames(params)[:, :-1, :3, 3] - tr.octopus.base_positions()[:, ends]
    return 100 * float(np.linalg.norm(off, axis=-1).mean()) / tr.octopus.arm_length


def test_tip_extraction_pull_trades_the_arm_shape_for_the_tip_between_time_steps(transferred, simulated):
    """A pull towards the previous time step's (u, v, e) (``continuity``, 0 by default) takes,
    of the robot's redundant configurations that put its tip on the arm's, one nearer the previous
    step's: the robot moves between steps along the line between theirs (as a rollout places it),
    so the tip between two steps comes closer to the arm's path. Measured without / with a pull of
    0.1, E of the extracted motion (the tip between time steps): synthetic reach, two modules, 0.0128
    -> 0.0082 %; sim-09 on three modules, 3.94 -> 2.70 %. At every time step the tip stays on the
    arm's where it reaches it (the pull's last, weak step; 2e-9 of the arm length measured) and no
    further from it where it does not. The price is the shape the default keeps: the module ends
    lie farther from the arm's points (measured 0.00 -> 7.1 % and 3.6 -> 14.5 % of the arm length)."""
    assert TRANSFER["continuity"] == 0.0
    three = o.transfer(simulated["sim-09"], o.StiffFlop(n_modules=3), random_state=0)
    for tr in (transferred, three):
        octopus, robot = tr.octopus, tr.robot
        free = extract_modules(octopus, robot.n_modules, "tip", robot)
        pulled = extract_modules(octopus, robot.n_modules, "tip", robot, continuity=0.1)
        np.testing.assert_array_equal(free, tr.params)
        e = {k: np.linalg.norm(tips_between_steps_reference(p, robot.module_length, EVAL_TIMES) - tr.targets,
                               axis=1).mean() for k, p in (("pulled", pulled), ("free", free))}
        assert e["pulled"] < 0.8 * e["free"], e  # measured 0.64 and 0.68
        at_steps = [np.linalg.norm(robot.tip(p) - tr.octopus_tips, axis=1) for p in (pulled, free)]
        reached = at_steps[1] < 1e-6 * octopus.arm_length
        assert reached.sum() > 0.5 * len(reached)
        assert at_steps[0][reached].max() < 1e-6 * octopus.arm_length
        assert (at_steps[0][~reached] <= at_steps[1][~reached] + 1e-6 * octopus.arm_length).all()
        shape = {k: _module_ends_off_the_arm_pct(tr, p) for k, p in (("pulled", pulled), ("free", free))}
        assert shape["pulled"] > 1.2 * shape["free"], shape


def test_shape_error_is_the_module_ends_distance_from_the_arm(transferred, simulated, chain):
    """``Transfer.shape_error_pct`` against a numpy measure written here: the synthetic reach's module
    ends lie on the arm (measured 2e-15 %), three-module sim-09's do not (measured 3.6 %), and the
    paper's "journal" extraction, which measures module 1 from the arm's swinging first link, is
    farther from the arm's shape than the default (a pull, which raises it, is checked above)."""
    three = o.transfer(simulated["sim-09"], o.StiffFlop(n_modules=3), random_state=0)
    journal = o.transfer(chain, method="journal", random_state=0)
    for tr in (transferred, three, journal):
        np.testing.assert_allclose(tr.shape_error_pct, _module_ends_off_the_arm_pct(tr, tr.params), rtol=1e-12)
    assert transferred.shape_error_pct < 1e-6 < three.shape_error_pct
    assert journal.shape_error_pct > 1.0 + transferred.shape_error_pct
    single = o.transfer(chain, o.StiffFlop(n_modules=1), random_state=0)
    assert single.shape_error_pct is None


def test_initial_state_bad_input(transferred):
    prob = transferred.problem
    with pytest.raises(ValueError, match="x0"):
        prob._replace(x0=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="v0"):
        prob._replace(v0=np.full((2, 3), np.nan))
    with pytest.raises(TypeError, match="x0"):
        prob._replace(x0="start")


def test_rollout_problem_exposes_and_pickles_what_it_holds(transferred):
    """The native problem reads back every constructor argument, pickles, and rebuilds cleanly."""
    prob = transferred.problem._replace(x0=np.full((2, 3), 0.1), v0=np.full((2, 3), -0.2))
    assert not hasattr(prob, "_args")
    core = prob._core
    k = 2 * transferred.model.grid_cells_[1]  # one cell per module in s
    assert core.n_components == prob.n_components == k and core.n_modules == prob.n_modules == 2
    assert core.limits == (0.05, 1.8, 2 * np.pi / 3) == (core.l0, core.max_stretch, core.max_beta)
    assert core.eval_times == list(EVAL_TIMES) and core.gamma == prob.gamma
    assert prob.residual_cov.shape == (k, 5, 5) and prob.targets.shape == (3, 3)
    np.testing.assert_array_equal(prob.refined, transferred.problem.refined)  # _replace keeps it
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(prob)).refined, prob.refined)
    assert len(prob.module_of_link) == len(prob.s) == 49 and prob.n_t == 50
    np.testing.assert_array_equal(prob.x0, np.full((2, 3), 0.1))
    back = pickle.loads(pickle.dumps(core))
    for name in ("priors", "residual_cov", "s", "module_of_link", "n_t", "kp", "kv", "limits",
                 "eval_times", "targets", "gamma", "x0", "v0"):
        np.testing.assert_array_equal(getattr(back, name), getattr(core, name), err_msg=name)
    policies = prob.policy0 + 0.05 * np.random.default_rng(0).normal(size=(20, prob.n_params)) * prob.scale
    a, b = prob.rollouts(policies), pickle.loads(pickle.dumps(prob)).rollouts(policies)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    plain = transferred.problem._replace(x0=None, v0=None)
    assert plain.x0 is None and pickle.loads(pickle.dumps(plain)).x0 is None
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(transferred.problem)).x0, transferred.problem.x0)
    # with_gamma is a rebuild: only gamma (and so the reward) changes.
    g = prob.with_gamma(10.0)
    assert isinstance(g, RefinementProblem) and g.gamma == 10.0 and prob.gamma == transferred.problem.gamma
    np.testing.assert_array_equal(g.x0, prob.x0)
    r = g.rollouts(policies)
    np.testing.assert_array_equal(r["error"], a["error"])
    np.testing.assert_allclose(r["reward"], np.exp(-10.0 * np.linalg.norm(a["tips"] - prob.targets, axis=-1))
                               .mean(axis=1), rtol=1e-12)


def test_policy_saves_and_loads_its_initial_state(tmp_path, transferred):
    prob = transferred.problem._replace(x0=np.array([[0.3, 0.1, 0.2], [0.0, -0.4, 0.5]]),
                                        v0=np.array([[0.5, 0.0, 0.1], [0.2, 0.3, -0.1]]))
    tr = o.robot_transfer.Transfer(**{**transferred.__dict__, "problem": prob})
    pol = o.RobotPolicy.from_transfer(tr)
    back = o.RobotPolicy.load(pol.save(tmp_path / "p.npz"))
    np.testing.assert_array_equal(back.problem.x0, prob.x0)
    np.testing.assert_array_equal(back.problem.v0, prob.v0)
    np.testing.assert_array_equal(back.motion(), pol.motion())
    assert back.rollout()["error"] == pol.rollout()["error"]
    # A file without an initial state (as written before there was one) starts from the attractor.
    plain = o.robot_transfer.Transfer(**{**transferred.__dict__,
                                         "problem": transferred.problem._replace(x0=None, v0=None)})
    old = o.RobotPolicy.load(o.RobotPolicy.from_transfer(plain).save(tmp_path / "old.npz"))
    assert old.problem.x0 is None and old.problem.v0 is None
    np.testing.assert_array_equal(old.motion(), plain.problem.motion(plain.problem.policy0))


def test_grid_policy_refines_what_its_cells_output(tmp_path, transferred):
    """One cell per module in s; refinement moves the cells' (u, v, e) and nothing else."""
    prob, model = transferred.problem, transferred.model
    assert tuple(model.grid_cells_)[0] == prob.n_modules
    assert prob.n_components == np.prod(model.grid_cells_)
    k = prob.n_components
    want = np.zeros((2, k, 5), dtype=bool)
    want[0, :, 2:] = True  # the centres' outputs; not their (s, t), not the eigencomponents
    np.testing.assert_array_equal(prob.refined, want.ravel())
    # From outputs moved off the transfer's, so that five iterations find a better policy.
    noise = np.random.default_rng(0).normal(0, 0.2, prob.refined.sum()) * prob.scale[prob.refined]
    start = prob.policy0.copy()
    start[prob.refined] += noise
    off = prob._replace(policy0=start)
    for method in ("rwr", "cmaes"):
        r = o.refine(off, method, n_iter=5, random_state=0)
        np.testing.assert_array_equal(r.policy[~prob.refined], prob.policy0[~prob.refined])
        assert not np.array_equal(r.policy[prob.refined], start[prob.refined])
        np.testing.assert_allclose(off.rollouts(r.policy)["error_pct"][0], r.error_pct[-1], rtol=1e-12)
    # Saved and loaded with the policy; a file written before (no mask) refines everything.
    pol = o.RobotPolicy.from_transfer(transferred)
    np.testing.assert_array_equal(o.RobotPolicy.load(pol.save(tmp_path / "p.npz")).problem.refined, prob.refined)
    assert prob._replace(refined=None).refined.all()


def test_policy_rollout_matches_python_kinematics(transferred):
    prob = transferred.problem
    motion = prob.motion(prob.policy0)
    out = prob.rollouts(prob.policy0)
    # Tips at the evaluation times from the Rust motion, interpolated in (u, v, L).
    tips = tips_between_steps_reference(motion, prob.robot.module_length, EVAL_TIMES)
    np.testing.assert_allclose(out["tips"][0], tips, atol=1e-12)
    err = np.linalg.norm(tips - prob.targets, axis=1)
    np.testing.assert_allclose(out["error"][0], err.mean(), rtol=1e-12)
    np.testing.assert_allclose(out["reward"][0], np.exp(-prob.gamma * err).mean(), rtol=1e-12)
    # The extraction's own E is measured as a rollout measures it.
    tr = transferred
    between = tips_between_steps_reference(tr.params, tr.robot.module_length, EVAL_TIMES)
    np.testing.assert_allclose(tr.extraction_error_pct,
                               100 * np.linalg.norm(between - tr.targets, axis=1).mean() / tr.octopus.arm_length,
                               rtol=1e-9)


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


def test_rwr_improves_and_beats_cmaes(transferred):
    prob = transferred.problem
    exp = o.run_experiment(prob, n_runs=8, n_iter=40, random_state=0)
    start = {m: exp.errors(m)[:, 0].mean() for m in exp.runs}
    final = {m: exp.errors(m)[:, -1].mean() for m in exp.runs}
    # Measured: RWR 0.0276 % after the initial rollouts (the transfer itself is the best of them)
    # -> 0.0047 % after 40 iterations; PoWER and CMA-ES find nothing better than the transfer
    # (0.0276 %). The bound asks for a 4-fold improvement (the spread over 30 runs is 0.0009 %).
    assert final["rwr"] <= start["rwr"] / 4, (start, final)
    # Every method rolls out the transfer first, so none reports a start worse than it (CMA-ES,
    # drawing only its own generations, started at 0.075 % here).
    for m in exp.runs:
        assert start[m] <= transferred.initial_tip_error_pct * (1 + 1e-12), (m, start[m])
    assert final["rwr"] < final["cmaes"] and final["rwr"] < final["power"]
    for runs in exp.runs.values():
        for r in runs:
            # The policy a run reports is the one that achieved its final error...
            np.testing.assert_allclose(prob.rollouts(r.policy)["error_pct"][0], r.error_pct[-1], rtol=1e-12)
            # ...and what it executes stays within the limits, checked here in numpy, not by the
            # rollout's own count (which reads the projection it has just applied).
            m = prob.motion(r.policy)
            assert (m[..., 1] >= 0).all() and (m[..., 1] <= prob.robot.max_bending * (1 + 1e-12)).all()
            assert (m[..., 2] >= prob.robot.module_length * (1 - 1e-12)).all()
            assert (m[..., 2] <= prob.robot.max_stretch * prob.robot.module_length * (1 + 1e-12)).all()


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


def test_exploration_scale_is_each_components_own_spread(chain):
    # A policy of EM components: refinement changes their covariances (a grid's only its outputs).
    em = o.transfer(chain, policy_model=o.SurfaceDSGMR(n_components=6, layout="em", kp=400.0), random_state=0)
    prob, model = em.problem, em.model
    assert prob.refined.all()
    k, d = model.covariances_.shape[:2]
    np.testing.assert_array_equal(prob.exploration_scale("data"), prob.scale)
    got = prob.exploration_scale("component")
    np.testing.assert_array_equal(got[:k * d], prob.scale[:k * d])  # the centres keep the data's scale
    # The model's own covariances, not the problem's split of them; the split's
    # remainder carries a ridge of 1e-9 of the trace (relative shift <= 1e-6 here).
    want = np.sqrt(np.diagonal(model.covariances_, axis1=1, axis2=2)).ravel()
    np.testing.assert_allclose(got[k * d:], want, rtol=1e-5)
    assert (want < 0.5 * prob.scale[k * d:]).any()  # the two scales differ, so the choice matters
    a = o.refine(prob, "rwr", n_iter=5, random_state=0, eigen_scale="data")
    b = o.refine(prob, "rwr", n_iter=5, random_state=0, eigen_scale="component")
    assert not np.array_equal(a.rollout_error_pct, b.rollout_error_pct)
    for r in (a, b):  # the policy reported is the one rolled out, on either scale
        np.testing.assert_allclose(prob.rollouts(r.policy)["error_pct"][0], r.error_pct[-1], rtol=1e-12)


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


def test_reach_floor(transferred):
    """The floor no policy can beat: 0 where the robot reaches every target (the synthetic reach:
    the tip extraction itself gets there, measured 1e-5 %); above 0 for a target beyond its reach."""
    prob = transferred.problem
    assert prob.reach_floor_pct() < 1e-3
    far = prob._replace(targets=prob.targets * np.array([1.0, 1.0, 3.0]))   # three times as far along z
    floor = far.reach_floor_pct()
    assert floor > 10.0
    # Nothing refinement finds is below it.
    best = o.refine(far, "rwr", n_iter=10, random_state=0)
    assert best.error_pct[-1] >= floor - 1e-9


def test_reachable_goals_are_the_nearest_reachable_points(transferred):
    prob = transferred.problem
    # The synthetic reach is within reach at every instant: the goals are the targets.
    np.testing.assert_array_equal(prob.reachable_goals(), prob.targets)
    np.testing.assert_array_equal(prob.goals, prob.targets)
    far = prob._replace(targets=prob.targets * np.array([1.0, 1.0, 1.5]))
    goals = far.reachable_goals()
    gap = np.linalg.norm(goals - far.targets, axis=1)
    # Measured: t = 0.2 still within reach (kept as it is), 3.5 and 42 mm short at t = 0.5 and 1.
    assert gap[0] == 0.0 and (gap[1:] > 1e-3).all(), gap
    # Independently: of 200,000 configurations drawn within the limits, none
    # puts the tip nearer a target than its goal (the closest came 1.7-5.7 mm
    # farther). A goal from a local minimum of the least squares would fail.
    robot = far.robot
    rng = np.random.default_rng(1)
    n = 200_000
    cfg = np.stack([rng.uniform(-np.pi, np.pi, (n, 2)), rng.uniform(0, robot.max_bending, (n, 2)),
                    rng.uniform(robot.module_length, robot.max_stretch * robot.module_length, (n, 2))], axis=-1)
    tips = robot.tip(cfg)
    nearest = np.linalg.norm(tips[:, None, :] - far.targets[None], axis=-1).min(axis=0)
    assert (nearest >= gap - 1e-9).all(), (nearest, gap)


def test_refinement_aims_at_what_the_robot_can_reach(tmp_path):
    """Where a target is out of reach, the reward aims at the nearest reachable point; E still
    measures the distance to the target."""
    import octoskill.datasets

    named = {d.name: d for d in octoskill.datasets.reaches()}
    # At the scale that centres the module lengths, the base not turned; "auto" scales this arm
    # where the robot reaches it.
    tr = o.transfer(o.decompose(o.smooth(named["sim-12"])), scale="lengths", mount="fixed", random_state=0)
    prob = tr.problem
    floor = prob.reach_floor_pct()
    assert floor > 0.5 and not np.array_equal(prob.goals, prob.targets)
    policies = prob.policy0 + 0.05 * np.random.default_rng(0).normal(size=(10, prob.n_params)) * prob.scale
    out = prob.rollouts(policies)
    np.testing.assert_allclose(out["error"], np.linalg.norm(out["tips"] - prob.targets, axis=-1).mean(axis=1),
                               rtol=1e-13)
    np.testing.assert_allclose(out["reward"], np.exp(-prob.gamma * np.linalg.norm(out["tips"] - prob.goals, axis=-1))
                               .mean(axis=1), rtol=1e-12)
    plain = prob._replace(goals=prob.targets)
    at_targets = o.run_experiment(plain, n_runs=5, methods=("rwr",), random_state=0).errors("rwr")[:, -1]
    at_goals = o.run_experiment(prob, n_runs=5, methods=("rwr",), random_state=0).errors("rwr")[:, -1]
    # Measured (5 runs): 1.37 +- 0.14 % aiming at the targets, 1.054 +- 0.003 % at
    # the goals (worst run 1.060 %), against a floor of 1.04 %. Aiming at the
    # targets instead, the same seeds give the same runs and the second bound fails.
    assert at_goals.mean() < floor + 0.1, (at_goals, floor)
    assert at_goals.max() < at_targets.mean() - 0.1, (at_goals, at_targets)
    # A saved policy keeps both.
    back = o.RobotPolicy.load(o.RobotPolicy.from_transfer(tr).save(tmp_path / "p.npz")).problem
    np.testing.assert_array_equal(back.goals, prob.goals)
    np.testing.assert_array_equal(back.targets, prob.targets)


@pytest.fixture(scope="module")
def simulated():
    import octoskill.datasets

    return {d.name: o.decompose(o.smooth(d)) for d in octoskill.datasets.reaches()
            if d.name in ("sim-00", "sim-03", "sim-04", "sim-09")}


def test_auto_mount_turns_the_base_only_as_far_as_the_targets_need(simulated, transferred, tmp_path):
    """sim-03 coils further than two modules bend at any scale (floor 0.19 %): ``mount="auto"``
    turns the robot's base (8.6 degrees measured) until its tip reaches every target, and the
    targets and the octopus motion are the arm's own, measured from the turned base. sim-09,
    beyond reach however the base is turned, comes closer (5.5 -> 1.6 %); a reach the robot
    reaches as mounted (the synthetic one) keeps the base as it is."""
    from octoskill.robot_transfer import MOUNT_MARGIN, _targets
    from scipy.spatial.transform import Rotation

    chain = simulated["sim-03"]
    fixed = o.transfer(chain, mount="fixed", random_state=0)
    auto = o.transfer(chain, random_state=0)
    assert fixed.mount_deg == 0.0 and fixed.problem.reach_floor_pct() > 0.1
    assert auto.problem.reach_floor_pct() == 0.0
    np.testing.assert_array_equal(auto.problem.goals, auto.problem.targets)
    assert 0 < auto.mount_deg < 30, auto.mount_deg
    # The arm's targets and motion at its scale, in the turned frame: turned back they are the arm's.
    m = auto.mount
    np.testing.assert_allclose(m.T @ m, np.eye(3), rtol=0, atol=1e-14)
    np.testing.assert_allclose(auto.targets @ m.T, _targets(chain, auto.scale, None), rtol=0, atol=1e-15)
    np.testing.assert_allclose(auto.octopus.base_positions() @ m.T, auto.scale * chain.base_positions(),
                               rtol=0, atol=1e-15)
    # The least turn: at the same scale, a turn along the same axis a margin short of the edge
    # (itself MOUNT_MARGIN or less inside) does not reach; the turn given explicitly gives the
    # same transfer.
    w = Rotation.from_matrix(m).as_rotvec()
    short = Rotation.from_rotvec(w * (1 - 2 * MOUNT_MARGIN / np.linalg.norm(w))).as_matrix()
    assert o.transfer(chain, scale=auto.scale, mount=short, random_state=0).problem.reach_floor_pct() > 0.0
    again = o.transfer(chain, scale=auto.scale, mount=m, random_state=0)
    assert again.initial_tip_error_pct == auto.initial_tip_error_pct
    np.testing.assert_array_equal(again.problem.targets, auto.problem.targets)
    # Given a turn and scale="auto", the scale is chosen from the turned base.
    assert (o.transfer(chain, mount=m, random_state=0).scale
            == o.transfer(chain.remounted(m), mount="fixed", random_state=0).scale)
    # A saved policy keeps the turn.
    back = o.RobotPolicy.load(o.RobotPolicy.from_transfer(auto).save(tmp_path / "p.npz"))
    np.testing.assert_array_equal(back.mount, m)
    assert back.as_transfer().mount_deg == auto.mount_deg
    # Beyond reach: closer than without the turn.
    far = simulated["sim-09"]
    assert (o.transfer(far, random_state=0).problem.reach_floor_pct()
            < o.transfer(far, mount="fixed", random_state=0).problem.reach_floor_pct() - 3.0)
    # Within reach as mounted: not turned.
    np.testing.assert_array_equal(transferred.mount, np.eye(3))
    assert transferred.mount_deg == 0.0


def test_auto_scale_is_the_nearest_at_which_the_robot_reaches_the_targets(simulated, transferred, chain):
    """sim-00 coils its tip closer to its base than two modules can reach at the scale that centres
    its module lengths (floor 0.46 %); "auto" scales it up until they reach, by a margin."""
    from octoskill.robot_transfer import REACH_MARGIN

    sim = simulated["sim-00"]
    by_lengths = o.transfer(sim, scale="lengths", mount="fixed", random_state=0)
    auto = o.transfer(sim, random_state=0)
    assert auto.mount_deg == 0.0  # reached by the scale alone
    assert by_lengths.problem.reach_floor_pct() > 0.3
    assert auto.problem.reach_floor_pct() == 0.0
    np.testing.assert_array_equal(auto.problem.goals, auto.problem.targets)
    m = auto.scale / by_lengths.scale
    # Measured 1.087: the robot first reaches every target at about 1.034.
    assert 1.0 < m < 1.2, m
    # The nearest such scale, stepped REACH_MARGIN further: a scale a quarter of a per cent
    # short of that boundary is out of reach, one a quarter past it is not.
    inner, outer = (by_lengths.scale * m * np.exp(-REACH_MARGIN + d) for d in (-0.0025, 0.0025))
    assert o.transfer(sim, scale=inner, mount="fixed", random_state=0).problem.reach_floor_pct() > 0.0
    assert o.transfer(sim, scale=outer, mount="fixed", random_state=0).problem.reach_floor_pct() == 0.0
    # Where the length scale reaches every target (the synthetic reach), "auto" is that scale.
    assert transferred.scale == o.transfer(chain, scale="lengths", random_state=0).scale
    # Each transfer knows the length scale, whatever its own; a saved policy keeps it.
    assert auto.length_scale == by_lengths.length_scale == by_lengths.scale
    assert o.transfer(sim, scale=0.3, random_state=0).length_scale == by_lengths.scale
    assert o.RobotPolicy.from_transfer(auto).as_transfer().length_scale == auto.length_scale


def test_auto_scale_comes_closest_where_no_scale_reaches(simulated):
    """sim-09 coils further than two modules bend at any scale: "auto" is the scale at which the
    mean distance of the targets from the robot's reach (the floor of E) is least. (The plain
    least-squares scale, which weighs their squares, is 1.36 times the length scale, floor 7.1 %.)"""
    chain = simulated["sim-09"]
    by_lengths = o.transfer(chain, scale="lengths", mount="fixed", random_state=0)
    prob = o.transfer(chain, mount="fixed", random_state=0).problem
    floor = prob.reach_floor_pct()
    # Measured: 10.19 % at the length scale, 5.50 % at 1.31 times it.
    assert 0.0 < floor < by_lengths.problem.reach_floor_pct() - 4.0
    for d in (-0.03, 0.03):  # the same motion, scaled: only what the robot reaches changes
        near = prob._replace(targets=prob.targets * np.exp(d), arm_length=prob.arm_length * np.exp(d))
        assert near.reach_floor_pct() > floor + 0.05, d


def test_auto_scale_is_not_caught_in_a_local_minimum():
    """The octopus tips for the held-out target-06 (``benches/generalisation.py --robot``), at the
    length scale. A scan of nearest_reachable finds the robot reaching all three from 1.74 times
    that scale up to 1.80; least squares from the configurations nearest them at 1 alone stopped
    at 1.42 (floor 1.8 %)."""
    from octoskill.problem import REACHED
    from octoskill.robot_transfer import _reach_scale

    robot = o.StiffFlop()
    targets = np.array([[0.04155234685939973, 0.01453206943716827, -0.02003173317248201],
                        [0.0342597006460959, 0.00681597781704758, 0.01490014532380603],
                        [0.04477300248549273, 0.01416771845857627, 0.08799399474541389]])
    length = 0.12678331054491312
    near, start = robot.nearest_reachable(targets, atol=REACHED * length, return_params=True)
    assert np.linalg.norm(near - targets, axis=1).max() > 0.01   # out of reach at 1
    m, reached = _reach_scale(robot, targets, length, start)
    assert reached and 1.7 < m < 1.8, m
    np.testing.assert_array_equal(robot.nearest_reachable(m * targets, atol=REACHED * m * length), m * targets)


def test_modules_that_do_not_stretch(chain):
    """max_stretch = 1 (modules of one length): least squares gets a box of some width in L, and
    the transfer keeps every module at L0 (it failed in scipy's bounds check before)."""
    robot = o.StiffFlop(n_modules=1, max_stretch=1.0)
    by_lengths = o.transfer(chain, robot, scale="lengths", mount="fixed", random_state=0)
    auto = o.transfer(chain, robot, mount="fixed", random_state=0)
    for tr in (by_lengths, auto):
        assert (tr.params[..., 2] == robot.module_length).all()
        assert np.isfinite(tr.initial_tip_error_pct)
    # One arc of fixed length cannot follow the reach (measured: floor 11.5 % at the length scale).
    assert 0 < auto.problem.reach_floor_pct() < by_lengths.problem.reach_floor_pct()


def test_spread_at_round_off_reads_zero():
    """Runs that end within round-off of each other (all keeping the transfer, say) have a spread of
    0 in the summary and the figure; a real spread, however small next to the mean, stays."""
    def result(err):
        return o.RefinementResult(method="power", error_pct=np.array([0.03, err]), rollout_error_pct=np.zeros(2),
                                  rewards=np.zeros(2), policy=np.zeros(1), tips=np.zeros((3, 3)), n_projected=0,
                                  n_violations=0, random_state=0)
    x = 0.02755461801986636
    for ends, zero in [([x, x * (1 + 4e-16), x * (1 - 2e-16)], True), ([x, x * (1 + 1e-9), x], False)]:
        exp = o.ExperimentResult(runs={"power": [result(v) for v in ends]}, n_init=20, n_iter=1, seed=0)
        assert np.asarray(exp.errors("power"))[:, -1].std() > 0
        assert (exp.summary()["power"]["tip_error_pct_std"][-1] == 0.0) is zero


def _robot_model(**changes):
    return o.SurfaceDSGMR(**{**ROBOT_MODEL, **changes})


def test_auto_policy_grid_is_chosen_by_the_error_before_refinement(chain, simulated):
    """``n_components="auto"`` for a grid policy: one cell per module in s (not the octopus model's
    candidates, whose finest is 32 x 56), and the cells in t chosen by the policy's tip error before
    refinement, above the floor no policy beats. Every error it records is that of a transfer given
    that number of cells; it keeps the smallest as good as the best tried (``close_to_best``) and
    stops at the first within ``CLOSE_PCT`` of the arm length, as the octopus model's ``"auto"``
    does. On sim-04 the best (56 cells) is not the smallest as good (36); sim-09, beyond reach
    (floor 1.6 % with its base turned), stops where its error is that close to its floor."""
    from octoskill.dsgmr import CLOSE_PCT, GRID_SIZES

    for c in (chain, simulated["sim-04"], simulated["sim-09"]):
        tr = o.transfer(c, policy_model=_robot_model(n_components="auto"), random_state=0)
        sel = tr.policy_selection
        assert [s["cells"] for s in sel] == [(2, g[1]) for g in GRID_SIZES[:len(sel)]]
        floor = tr.problem.reach_floor_pct()
        assert (floor > 1) == (c is simulated["sim-09"])
        # The transfer's own floor, from the goals it aims at, is the one solved for again.
        assert tr.reach_floor_pct == pytest.approx(floor, rel=1e-9, abs=1e-12)
        err = np.array([s["initial_tip_error_pct"] for s in sel]) - floor
        assert (err[:-1] > CLOSE_PCT).all() and (err[-1] <= CLOSE_PCT or len(sel) == len(GRID_SIZES))
        assert (len(sel) == len(GRID_SIZES)) == (c is simulated["sim-04"])  # none finer than the 50 frames
        close = max(1.1 * err.min(), err.min() + CLOSE_PCT)
        chosen = [s["cells"] for s in sel].index(tr.model.grid_cells_)
        assert err[chosen] <= close and (err[:chosen] > close).all()
        assert (chosen < int(np.argmin(err))) == (c is simulated["sim-04"])
        assert tr.initial_tip_error_pct == sel[chosen]["initial_tip_error_pct"]
        # The recorded errors are those of a transfer given the cells: the smallest and the chosen.
        for i in (0, chosen):
            alone = o.transfer(c, policy_model=_robot_model(n_components=sel[i]["cells"][1]), random_state=0)
            assert alone.model.grid_cells_ == sel[i]["cells"] and alone.policy_selection is None
            np.testing.assert_allclose(alone.initial_tip_error_pct, sel[i]["initial_tip_error_pct"], rtol=1e-12)
        np.testing.assert_array_equal(alone.problem.policy0, tr.problem.policy0)
