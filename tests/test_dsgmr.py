"""DS-GMR imitation: exact attractor, initial states, layouts, estimator API, contexts, saved models."""

import warnings

import numpy as np
import octoskill as o
import pytest
from conftest import pct_errors
from octoskill.dsgmr import GRID_SIZES, ExtrapolationWarning
from octoskill.dynamics import attractor, initial_velocity, integrate
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.mixture import GaussianMixture


def test_chain_roundtrip(arm, chain):
    # Forward kinematics of the decomposition gives the smoothed points back
    # (measured 1.1e-15 of the arm length at most; 1e-13 leaves a margin of 100).
    assert np.abs(chain.positions() - arm.positions).max() <= 1e-13 * arm.arm_length


@pytest.mark.parametrize("kp", [100.0, 600.0, 2000.0])
def test_exact_attractor_reproduces_demo_from_its_own_state(chain, kp):
    # The attractor inverts the integrator (sub-steps included at kP = 2000):
    # from the demonstration's first pose and velocity only round-off remains
    # (measured below 1e-15 m).
    dt = 1 / (chain.n_t - 1)
    v0 = initial_velocity(chain.x, dt)
    x = integrate(attractor(chain.x, dt, kp, v0=v0), dt, kp, x0=chain.x[0], v0=v0)
    rep = o.LinkChain(x, chain.base_rotation)
    assert np.abs(rep.positions() - chain.positions()).max() <= 1e-12 * chain.arm_length


def test_default_imitation_meets_targets(chain, model):
    # Measured 0.10 % RMS / 0.47 % max on this reach; the goal is 1 % / 3 %.
    rms, mx = pct_errors(model.reproduce().positions(), chain.positions(), chain.arm_length)
    assert rms <= 0.3 and mx <= 1.0, (rms, mx)


def test_the_three_starts(chain, model):
    pts = chain.positions()
    first = {init: np.linalg.norm(model.reproduce(initial=init).positions()[0] - pts[0], axis=-1).max()
             for init in ("demonstration", "attractor", "integrate-s")}
    # The demonstration's own first pose is where the default starts...
    assert first["demonstration"] <= 1e-12 * chain.arm_length
    # ...while the attractor at t = 0 is off by what the start-up acceleration
    # needs, and the paper's integration along s lags behind it further.
    assert first["attractor"] > 1e-4 * chain.arm_length
    assert first["integrate-s"] > first["attractor"]


def test_given_initial_state(chain, model):
    x0 = chain.x[0].copy()
    x0[:, 2] += 0.01                                  # start bent a little more
    rep = model.reproduce(x0=x0)
    np.testing.assert_array_equal(rep.x[0], x0)
    # Started at rest, the arm moves towards the same attractor: by the end it
    # has (nearly) forgotten where it started.
    end = np.abs(rep.x[-1] - model.reproduce().x[-1]).max()
    assert end < 0.05 * np.abs(x0 - chain.x[0]).max()


def test_grid_layout_is_exact_on_linear_surfaces():
    # Each cell fits y on (s, t) by weighted least squares, and GMR blends the
    # cells' predictions with weights summing to one: a linear attractor is
    # reproduced exactly (to round-off), whatever the cells. EM is not.
    n_t, n_s = 40, 20
    tt, ss = np.meshgrid(np.linspace(0, 1, n_t), np.linspace(0, 1, n_s), indexing="ij")
    x = np.stack([0.3 * ss + 0.1 * tt + 0.2, 0.05 * tt, 0.01 + 0.02 * ss], axis=-1)
    # One Euler step per grid step (sqrt(kP) dt = 0.44), started at the motion's
    # own velocity: the attractor of this linear motion is linear too.
    m = o.SurfaceDSGMR((3, 4), kp=300.0).fit(x)
    y = m.training_data(x)[:, 2:].reshape(n_t, n_s, 3)
    assert np.abs(np.diff(y, 2, axis=0)).max() < 1e-12
    np.testing.assert_allclose(m.attractor_surfaces(), y, rtol=0, atol=1e-12)
    em = o.SurfaceDSGMR(12, layout="em", random_state=0).fit(x)
    assert np.abs(em.attractor_surfaces() - y).max() > 1e-6


def test_auto_keeps_the_smallest_candidate_close_to_the_best(chain, model):
    sel = model.selection_
    cells = [tuple(c["cells"]) for c in sel]
    # Smallest first, stopping at the first candidate within 0.05 % (or at the last).
    assert cells == list(GRID_SIZES[:len(cells)])
    rms = [c["rms_pct"] for c in sel]
    assert min(rms[:-1]) > 0.05 and (rms[-1] <= 0.05 or len(cells) == len(GRID_SIZES))
    best = min(rms)
    close = [c for c in sel if c["rms_pct"] <= max(1.1 * best, best + 0.05)]
    chosen = min(close, key=lambda c: c["n_components"])
    assert model.n_components_ == chosen["n_components"] and model.grid_cells_ == tuple(chosen["cells"])
    # More cells did help on the way (the rule is not picking the first blindly).
    assert rms[0] > 5 * best


def test_em_layout_sklearn_is_scikit_learn_on_standardised_data(chain):
    m = o.DSGMR(4, layout="em", em="sklearn", n_init=1, random_state=1).fit(chain)
    data = m.training_data(chain)
    c, s = data.mean(0), data.std(0)
    gm = GaussianMixture(4, covariance_type="full", init_params="kmeans", reg_covar=1e-6,
                         max_iter=500, random_state=1).fit((data - c) / s)
    np.testing.assert_allclose(m.means_, gm.means_ * s + c, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m.covariances_, gm.covariances_ * np.outer(s, s), rtol=1e-10, atol=1e-18)


def test_em_layout_octoskill_agrees_with_sklearn(chain):
    # Same initialisation (scikit-learn's k-means), E and M steps in Rust: the
    # same optimum to well within EM's own tolerance.
    a = o.DSGMR(6, layout="em", em="octoskill", n_init=1, random_state=2).fit(chain)
    b = o.DSGMR(6, layout="em", em="sklearn", n_init=1, random_state=2).fit(chain)
    np.testing.assert_allclose(a.means_, b.means_, rtol=1e-6, atol=1e-9)


def test_same_seed_same_model(chain):
    a = o.DSGMR(5, layout="em", n_init=2, random_state=3).fit(chain)
    b = o.DSGMR(5, layout="em", n_init=2, random_state=3).fit(chain)
    assert np.array_equal(a.means_, b.means_) and np.array_equal(a.reproduce().x, b.reproduce().x)


def test_attractor_method_matches_gmr(model):
    s, t = np.meshgrid(np.linspace(0, 1, 7), np.linspace(0, 1, 5))
    mean, cov = model.attractor(s, t, return_cov=True)
    assert mean.shape == (5, 7, 4) and cov.shape == (5, 7, 4, 4)
    ref = o.gmr(model.priors_, model.means_, model.covariances_,
                np.column_stack([s.ravel(), t.ravel()]), [0, 1], [2, 3, 4, 5])
    np.testing.assert_array_equal(mean.reshape(-1, 4), ref)
    assert (np.linalg.eigvalsh(cov) > -1e-15).all()


def test_bic_chooses_a_k(chain):
    m = o.DSGMR("bic", layout="em", max_components=4, random_state=0).fit(chain)
    assert m.n_components_ == min(m.bic_, key=m.bic_.get)
    assert set(m.bic_) == {1, 2, 3, 4}


def test_scikit_learn_estimator(chain):
    m = o.DSGMR(n_components=(4, 6), kp=300.0)
    assert m.get_params()["n_components"] == (4, 6)
    c = clone(m)
    assert c.get_params() == m.get_params() and not hasattr(c, "means_")
    with pytest.raises(NotFittedError):
        c.reproduce()
    c.set_params(kp=600.0).fit(chain)
    assert c.kp_ == 600.0


def test_failed_fit_leaves_no_fitted_state(chain):
    m = o.DSGMR(n_components=(4, 6))
    with pytest.raises(ValueError):
        m.fit([chain, o.LinkChain(chain.x, np.eye(3))])
    with pytest.raises(NotFittedError):
        m.reproduce()


def test_from_gmm_reproduces_the_fitted_model(model):
    m = o.DSGMR.from_gmm(model.priors_, model.means_, model.covariances_, kp=model.kp_,
                         grid_shape=model.grid_shape_, x0=model.x0_, v0=model.v0_,
                         base_rotation=model.base_rotation_)
    np.testing.assert_array_equal(m.reproduce().x, model.reproduce().x)
    with pytest.raises(ValueError, match="4 outputs"):
        o.DSGMR.from_gmm([1.0], np.zeros((1, 5)), np.eye(5)[None], kp=100.0, grid_shape=(5, 5))


@pytest.mark.parametrize("kwargs, match", [
    (dict(n_components=0), "n_components"),
    (dict(n_components="many"), "n_components"),
    (dict(n_components="bic"), "n_components"),          # BIC needs EM
    (dict(kp=0.0), "kp"),
    (dict(kp=-1.0), "kp"),
    (dict(kv=-1.0), "kv"),
    (dict(initial="paper"), "initial"),
    (dict(layout="lattice"), "layout"),
    (dict(width=0.0), "width"),
    (dict(em="gmr"), "em"),
    (dict(context_kernel=0.0), "context_kernel"),
    (dict(context_kernel="wide"), "context_kernel"),
])
def test_bad_parameters(chain, kwargs, match):
    with pytest.raises(ValueError, match=match):
        o.DSGMR(**kwargs).fit(chain)


def test_bad_data(chain):
    with pytest.raises(ValueError, match="n_components"):
        o.DSGMR(n_components=10_000).fit(chain)
    with pytest.raises(TypeError, match="LinkChain"):
        o.DSGMR().fit("chain.csv")
    with pytest.raises(TypeError, match="LinkChain"):
        o.DSGMR().fit(chain.x)
    x = chain.x.copy()
    x[3, 4, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        o.SurfaceDSGMR().fit(x)
    with pytest.raises(ValueError, match="chain"):
        o.SurfaceDSGMR().fit(chain.x[:2])
    with pytest.raises(NotFittedError, match="not fitted"):
        o.DSGMR().reproduce()


# ---------------------------------------------------------------------------
# Several demonstrations and a context


@pytest.fixture(scope="module")
def family():
    """Three neighbouring reaches of the shipped target family (one arm, one frame)."""
    import octoskill.datasets

    fam = octoskill.datasets.target_family()
    return [o.decompose(o.smooth(fam.demos[i]), base_rotation=fam.base_rotation) for i in (5, 6, 9)]


def test_context_model_reproduces_each_demonstration(family):
    m = o.DSGMR(n_components=(16, 28)).fit(family, context="target")
    targets = np.stack([o.reach_target(c) for c in family])
    assert m.n_context_ == 3
    np.testing.assert_allclose(m.context_range_, [targets.min(0), targets.max(0)])
    for c, target in zip(family, targets):
        rms, _ = pct_errors(m.reproduce(context=target).positions(), c.positions(), c.arm_length)
        # Measured 0.19-0.34 %, fitted on three demonstrations. The other
        # demonstrations are 7-13 % away, and one model of all three without
        # the context is 6-15 % off.
        assert rms < 0.5, rms
    with pytest.raises(ValueError, match="context"):
        m.reproduce()
    outside = targets.mean(axis=0)
    outside[0] = targets[:, 0].max() + 1e-3                 # 1 mm beyond the demonstrated targets
    with pytest.warns(ExtrapolationWarning):
        m.reproduce(context=outside)


def test_context_kernel_inputs(family):
    from octoskill.dsgmr import _feature_map

    m = o.DSGMR(n_components=(4, 6)).fit(family, context="target")
    targets = np.stack([o.reach_target(c) for c in family])
    # "auto": the median distance to the nearest other target (here 31.7 mm).
    gaps = [min(np.linalg.norm(a - b) for j, b in enumerate(targets) if j != i) for i, a in enumerate(targets)]
    assert m.context_width_ == pytest.approx(np.median(gaps), rel=1e-12)
    # The inputs of a target: z, the 6 products z_i z_j, then one kernel per
    # demonstration, written out here independently.
    c = targets.mean(axis=0) + [1e-3, -2e-3, 0.0]
    z = (c - m.context_mean_) / m.context_scale_
    kernels = [np.exp(-np.sum((c - cn) ** 2) / (2 * m.context_width_**2)) for cn in targets]
    want = np.concatenate([z, [z[i] * z[j] for i in range(3) for j in range(i, 3)], kernels])
    np.testing.assert_allclose(_feature_map(c[None], m.context_mean_, m.context_scale_, 2, m.contexts_,
                                            m.context_width_)[0], want, rtol=1e-13)
    assert m.means_.shape[1] == 2 + len(want) + 4
    assert o.DSGMR(n_components=(4, 6), context_kernel=None).fit(family, context="target").context_width_ is None


def test_context_initial_state_is_interpolated(family):
    m = o.DSGMR(n_components=(4, 6)).fit(family, context="target")
    targets = np.stack([o.reach_target(c) for c in family])
    # Three demonstrations, an affine fit on the target: through each of them
    # (measured 5e-16 rad), though their first frames differ (by 0.07 rad).
    for c, target in zip(family, targets):
        x0, _ = m.initial_state(target)
        np.testing.assert_allclose(x0, c.x[0], atol=1e-12)
    assert np.abs(family[0].x[0] - family[1].x[0]).max() > 0.02
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m.initial_state(targets.mean(axis=0))


def test_save_load_roundtrip(tmp_path, model, family):
    path = model.save(tmp_path / "model.npz")
    back = o.DSGMR.load(path)
    np.testing.assert_array_equal(back.reproduce().x, model.reproduce().x)
    np.testing.assert_array_equal(back.base_rotation_, model.base_rotation_)
    assert back.get_params() == model.get_params() and back.grid_cells_ == model.grid_cells_
    with pytest.raises(FileExistsError):
        model.save(path)
    ctx = o.DSGMR(n_components=(4, 6)).fit(family, context="target")
    back = o.DSGMR.load(ctx.save(tmp_path / "ctx.npz"))
    target = o.reach_target(family[0])
    np.testing.assert_array_equal(back.reproduce(context=target).x, ctx.reproduce(context=target).x)
    np.testing.assert_array_equal(back.context_range_, ctx.context_range_)


def test_tampered_truncated_and_newer_files_are_refused(tmp_path, model):
    import io

    from octoskill import persistence

    path = model.save(tmp_path / "m.npz")
    raw = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="trunc.npz"):
        o.DSGMR.load(tmp_path / "trunc.npz")
    # Edit one array but keep the old checksum.
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    d["means"] = d["means"] + 1e-9
    buf = io.BytesIO()
    np.savez(buf, **d)
    (tmp_path / "edit.npz").write_bytes(buf.getvalue())
    with pytest.raises(ValueError, match="modified"):
        o.DSGMR.load(tmp_path / "edit.npz")
    d["__version__"] = np.array(persistence.FORMAT_VERSION + 1)
    buf = io.BytesIO()
    np.savez(buf, **d)
    (tmp_path / "new.npz").write_bytes(buf.getvalue())
    with pytest.raises(ValueError, match="newer"):
        o.DSGMR.load(tmp_path / "new.npz")
    with pytest.raises(FileNotFoundError):
        o.DSGMR.load(tmp_path / "missing.npz")


def test_transfer_to_a_new_target(family):
    m = o.DSGMR(n_components=(8, 12)).fit(family, context="target")
    targets = np.stack([o.reach_target(c) for c in family])
    target = targets.mean(axis=0)                                 # never demonstrated
    tr = o.transfer(m, context=target, random_state=0)
    np.testing.assert_array_equal(tr.context, target)
    # The goal at t = 1 is the target asked for; at t = 0.2 and 0.5, the generalised motion's tips.
    np.testing.assert_allclose(tr.targets[-1], tr.scale * target, rtol=1e-12)
    rep = m.reproduce(context=target)
    tips = tr.scale * rep.tip() @ rep.base_rotation
    t = np.linspace(0, 1, rep.n_t)
    np.testing.assert_allclose(tr.targets[:2], [[np.interp(e, t, tips[:, k]) for k in range(3)] for e in (0.2, 0.5)],
                               rtol=1e-12)
    # From a turned base the goal turns with the motion: the same targets, seen from it.
    from scipy.spatial.transform import Rotation

    turn = Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
    fixed, turned = (o.transfer(m, context=target, scale=tr.scale, mount=b, random_state=0) for b in ("fixed", turn))
    np.testing.assert_allclose(turned.targets, fixed.targets @ turn, rtol=0, atol=1e-15)
    assert np.abs(turned.targets - fixed.targets).max() > 1e-3
    with pytest.raises(ValueError, match="context"):
        o.transfer(m)
