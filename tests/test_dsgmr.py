"""DS-GMR imitation: exact attractor, reproduction quality, estimator API, saved models."""

import numpy as np
import octoskill as o
import pytest
from conftest import pct_errors
from octoskill.dynamics import attractor, integrate
from sklearn.mixture import GaussianMixture


def test_chain_roundtrip(arm, chain):
    # Forward kinematics of the decomposition gives the smoothed points back.
    assert np.abs(chain.positions() - arm.positions).max() <= 1e-9 * arm.arm_length


def test_exact_attractor_reproduces_demo(chain):
    # The attractor uses the integrator's own differences: only round-off remains.
    for kp in (100.0, 400.0):
        y = attractor(chain.x, 1 / (chain.n_t - 1), kp)
        x = integrate(y, 1 / (chain.n_t - 1), kp, x0=chain.x[0])
        rep = o.LinkChain(x, chain.base_rotation)
        assert np.abs(rep.positions() - chain.positions()).max() <= 1e-9 * chain.arm_length


def test_default_imitation_meets_targets(chain, model):
    rms, mx = pct_errors(model.reproduce().positions(), chain.positions(), chain.arm_length)
    assert rms <= 1.0 and mx <= 3.0, (rms, mx)


def test_integrate_s_option_runs_and_is_worse_at_the_base(chain, model):
    # The paper's spring-damper along s lags behind the attractor at t = 0.
    rep_s = model.reproduce(initial="integrate-s")
    rep_a = model.reproduce()
    e_s = np.linalg.norm(rep_s.positions()[0] - chain.positions()[0], axis=-1).max()
    e_a = np.linalg.norm(rep_a.positions()[0] - chain.positions()[0], axis=-1).max()
    assert np.isfinite(rep_s.x).all() and e_a < e_s


def test_same_seed_same_model(chain):
    a = o.DSGMR(5, random_state=3).fit(chain)
    b = o.DSGMR(5, random_state=3).fit(chain)
    assert np.array_equal(a.means_, b.means_) and np.array_equal(a.reproduce().x, b.reproduce().x)


def test_em_is_scikit_learn_on_standardised_data(chain):
    m = o.DSGMR(4, n_init=1, random_state=1).fit(chain)
    data = m.training_data(chain.x)
    c, s = data.mean(0), data.std(0)
    gm = GaussianMixture(4, covariance_type="full", init_params="kmeans", reg_covar=1e-6,
                         max_iter=500, random_state=1).fit((data - c) / s)
    np.testing.assert_allclose(m.means_, gm.means_ * s + c, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m.covariances_, gm.covariances_ * np.outer(s, s), rtol=1e-10,
                               atol=1e-18)


def test_attractor_method_matches_gmr(model):
    s, t = np.meshgrid(np.linspace(0, 1, 7), np.linspace(0, 1, 5))
    mean, cov = model.attractor(s, t, return_cov=True)
    assert mean.shape == (5, 7, 4) and cov.shape == (5, 7, 4, 4)
    ref = o.gmr(model.priors_, model.means_, model.covariances_,
                np.column_stack([s.ravel(), t.ravel()]), [0, 1], [2, 3, 4, 5])
    np.testing.assert_array_equal(mean.reshape(-1, 4), ref)
    assert (np.linalg.eigvalsh(cov) > -1e-15).all()


def test_bic_chooses_a_k(chain):
    m = o.DSGMR("bic", max_components=4, random_state=0).fit(chain)
    assert m.n_components_ == min(m.bic_, key=m.bic_.get)
    assert set(m.bic_) == {1, 2, 3, 4}


@pytest.mark.parametrize("kwargs, match", [
    (dict(n_components=0), "n_components"),
    (dict(n_components="many"), "n_components"),
    (dict(kp=0.0), "kp"),
    (dict(kp=-1.0), "kp"),
    (dict(kv=-1.0), "kv"),
    (dict(initial="paper"), "initial"),
])
def test_bad_parameters(chain, kwargs, match):
    with pytest.raises(ValueError, match=match):
        o.DSGMR(**kwargs).fit(chain)


def test_bad_data(chain):
    with pytest.raises(ValueError, match="n_components"):
        o.DSGMR(n_components=10_000).fit(chain)
    with pytest.raises(TypeError, match="chain"):
        o.DSGMR().fit("chain.csv")
    x = chain.x.copy()
    x[3, 4, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        o.DSGMR().fit(x)
    with pytest.raises(ValueError, match="chain"):
        o.DSGMR().fit(chain.x[:2])
    with pytest.raises(RuntimeError, match="not fitted"):
        o.DSGMR().reproduce()


def test_save_load_roundtrip(tmp_path, model):
    path = model.save(tmp_path / "model.npz")
    back = o.DSGMR.load(path)
    np.testing.assert_array_equal(back.reproduce().x, model.reproduce().x)
    np.testing.assert_array_equal(back.base_rotation_, model.base_rotation_)
    with pytest.raises(FileExistsError):
        model.save(path)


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
