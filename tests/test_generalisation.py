"""Reaching targets never shown: the model against the nearest demonstration and a blend, held out."""

import numpy as np
import octoskill as o
import pytest
from octoskill.generalisation import blend_weights, leave_one_out


@pytest.fixture(scope="module")
def held_out():
    import octoskill.datasets

    fam = octoskill.datasets.target_family()
    # A 3 x 3 block of the 4 x 4 family around member 5, which is held out
    # (and member 6, at the block's edge in one direction): nine smoothings.
    block = [0, 1, 2, 4, 5, 6, 8, 9, 10]
    chains = [o.decompose(o.smooth(fam.demos[i]), base_rotation=fam.base_rotation) for i in block]
    return leave_one_out(chains, [block.index(5), block.index(6)])


def test_model_beats_the_nearest_demonstration(held_out):
    # Measured (median of the two): end tip 2.0 % against 15.9 %, motion RMS 0.95 % against 6.8 %
    # (benches/generalisation.py: the whole family's interior).
    med = {k: np.median([getattr(h, k) for h in held_out]) for k in
           ("model_tip_pct", "model_rms_pct", "nearest_tip_pct", "nearest_rms_pct")}
    assert med["model_tip_pct"] < 0.3 * med["nearest_tip_pct"], med
    assert med["model_rms_pct"] < 0.3 * med["nearest_rms_pct"], med


def test_model_beats_the_blend(held_out):
    # The strong baseline: a blend of the three nearest demonstrations in point
    # space. Measured end tip 1.48 / 2.53 % against 2.33 / 3.15 %, motion RMS
    # 0.66 / 1.23 % against 2.41 / 2.24 %; without the kernel inputs
    # (context_kernel=None) member 6's end tip is 3.26 %, behind the blend.
    for h in held_out:
        assert h.model_tip_pct < h.blend_tip_pct, h
        assert h.model_rms_pct < h.blend_rms_pct, h


def test_blend_weights_reproduce_a_target_in_their_plane():
    rng = np.random.default_rng(0)
    t = rng.normal(size=(3, 3))
    w_true = np.array([0.2, 0.5, 0.3])
    np.testing.assert_allclose(blend_weights(t, w_true @ t), w_true, atol=1e-12)
    assert blend_weights(t, t[1]).round(12).tolist() == [0.0, 1.0, 0.0]


def test_leave_one_out_bad_input(chain):
    with pytest.raises(ValueError, match="at least 4"):
        leave_one_out([chain] * 3)
    with pytest.raises(TypeError, match="model"):
        leave_one_out([chain] * 4, model=o.SurfaceDSGMR())
