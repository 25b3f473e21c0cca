"""octoskill.simulate: physics-level properties of a coarse, short simulated reach."""

import numpy as np
import pytest

pytest.importorskip("elastica")

from octoskill import Demonstration  # noqa: E402
from octoskill import simulate as S  # noqa: E402

# Coarse and short: 30 elements, a 0.5 s wave. The parameters that the
# properties below depend on are fixed; the rest comes from the seed.
COARSE = dict(n_elements=30, n_frames=21, n_points=31, duration=0.5, tail=0.05, start_phase=0.0,
              bend_onset=0.15, reach_extent=1.0, bend_sharpness=8.0, youngs_modulus=1e5,
              elongation_extent=0.6, passive_stiffness=0.5)


@pytest.fixture(scope="module")
def elongating():
    return S.simulate(3, elongation=0.8, **COARSE)


@pytest.fixture(scope="module")
def constant_length():
    return S.simulate(3, elongation=0.0, **COARSE)


def test_rest_shape_is_pyelastica_equilibrium():
    # The initial shape is built by integrating the rest curvature; if its
    # convention differed from PyElastica's, the rod would start out of
    # equilibrium and jump at t = 0.
    p = S.reach_parameters(3, elongation=0.5)
    _, rod, activation = S._build(p, 40, 1e-4, 7, np.array(S.BASE_ROTATION))
    kappa0, _ = activation(0.0)
    assert np.abs(kappa0).max() > 10.0  # 1/m: the start is curled, not trivially straight
    np.testing.assert_allclose(rod.kappa, kappa0, atol=1e-9 * np.abs(kappa0).max())


def test_base_stays_clamped(elongating):
    sim = elongating
    assert np.abs(sim.positions[:, 0]).max() < 1e-12
    # Directors (rows d1, d2, d3) of the clamped element never move.
    np.testing.assert_allclose(sim.base_directors, np.broadcast_to(S.BASE_ROTATION.T, (21, 3, 3)),
                               atol=1e-12)
    chord = sim.positions[:, 1] - sim.positions[:, 0]
    chord /= np.linalg.norm(chord, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(chord @ S.BASE_ROTATION[:, 2], -1.0, 1.0)))
    # The first chord follows the clamped tangent up to the element's shear:
    # at most 0.34 deg was measured here (0.74 deg for seeds 3-5).
    assert angle.max() < 1.5
    # ...while the arm itself turns by far more than that.
    tip = sim.positions[:, -1] / np.linalg.norm(sim.positions[:, -1], axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip(tip[0] @ tip[-1], -1, 1))) > 30.0


def test_bend_travels_from_base_to_tip(elongating):
    sim = elongating
    bend = sim.bend_point()
    # While the muscles' bend is inside the arm (u in 0.2-0.8), the arm's own
    # bend point (largest curvature) follows it: measured correlation 0.9996
    # and at most 0.014 apart here (0.02 for seeds 3-5). (On a 0.3 s wave the
    # soft distal arm, whipped by drag, curls more than the bend late in the
    # reach, so the bound is for this speed.)
    inside = (sim.prescribed_bend > 0.2) & (sim.prescribed_bend < 0.8)
    assert inside.sum() >= 5
    assert np.all(np.diff(bend[inside]) > 0)
    assert bend[inside][-1] - bend[inside][0] > 0.4
    assert np.corrcoef(bend[inside], sim.prescribed_bend[inside])[0, 1] > 0.99
    assert np.abs(bend[inside] - sim.prescribed_bend[inside]).max() < 0.05
    # Proximal to the bend the arm is nearly straight: curvature there is a
    # small fraction of the curvature at the bend.
    k = sim.curvature()
    u = sim.material[1:-1]
    f = int(np.flatnonzero(inside)[-1])
    proximal = u < bend[f] - 0.25
    assert k[f, proximal].max() < 0.35 * k[f].max()


def test_elongates_only_when_asked(elongating, constant_length):
    grow = elongating.lengths() / elongating.arm_length
    same = constant_length.lengths() / constant_length.arm_length
    # Rest strain 0.8 cos^2 over the proximal 0.6 integrates to 0.24 of the
    # arm length once the bend has passed: measured 1.240.
    assert grow[0] == pytest.approx(1.0, abs=1e-6)  # at rest in its rest shape
    assert grow[-1] == pytest.approx(1.24, abs=0.02)
    # Without elongation the rod only stretches elastically under drag and
    # inertia: measured at most 0.4 % here (0.7 % for seeds 3-5).
    assert np.abs(same - 1.0).max() < 0.015


def test_same_seed_same_numbers(constant_length):
    again = S.simulate(3, elongation=0.0, **COARSE)
    np.testing.assert_array_equal(again.positions, constant_length.positions)
    other = S.simulate(4, elongation=0.0, **COARSE)
    assert np.abs(other.positions - constant_length.positions).max() > 1e-3


def test_moving_start_and_rotated_base(constant_length):
    # A window that opens after the wave began starts with the arm moving;
    # one that opens at the onset starts at rest (the minimum-jerk wave
    # starts with zero speed and acceleration).
    moving = S.simulate(3, elongation=0.0, **dict(COARSE, start_phase=0.3))
    first_step = lambda s: np.linalg.norm(s.positions[1] - s.positions[0], axis=1).max()  # noqa: E731
    assert first_step(moving) > 10 * first_step(constant_length)
    # Without gravity the physics has no preferred direction: a rotated base
    # gives the same reach, rotated.
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) @ S.BASE_ROTATION
    rotated = S.simulate(3, elongation=0.0, base_rotation=turn, **COARSE)
    expected = constant_length.positions @ S.BASE_ROTATION @ turn.T
    assert np.abs(rotated.positions - expected).max() < 1e-9


def test_reach_returns_demonstration():
    demo = S.reach(5, noise=0.001, n_frames=5, n_points=7, n_elements=12, duration=0.2, tail=0.0,
                   start_phase=0.0, youngs_modulus=5e4)
    assert isinstance(demo, Demonstration)
    assert demo.n_frames == 5 and set(demo.n_points) == {7}
    assert demo.times[0] == 0.0 and demo.duration == pytest.approx(0.2)
    assert demo.name == "simulated reach (seed=5)"
    clean = S.reach(5, n_frames=5, n_points=7, n_elements=12, duration=0.2, tail=0.0,
                    start_phase=0.0, youngs_modulus=5e4)
    diff = np.concatenate(demo.frames) - np.concatenate(clean.frames)
    assert 0.0008 < diff.std() < 0.0012  # 105 samples of N(0, 1 mm)
    assert np.abs(clean.frames[0][0]).max() == 0.0  # noise-free by default, base at the origin


@pytest.mark.parametrize("kwargs, name", [
    (dict(arm_length=-0.2), "arm_length"),
    (dict(taper=2.0), "taper"),
    (dict(elongation=3.0), "elongation"),
    (dict(start_phase=0.9), "start_phase"),
    (dict(bend_onset=0.6, reach_extent=0.65), "reach_extent"),
    (dict(youngs_modulus=float("nan")), "youngs_modulus"),
    (dict(n_elements=2), "n_elements"),
    (dict(dt=1.0), "dt"),
    (dict(noise=-1.0), "noise"),
    (dict(base_rotation=np.diag([1.0, 1.0, -1.0])), "base_rotation"),
    (dict(seed=-1), "seed"),
])
def test_bad_parameters_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name) as info:
        S.reach(**kwargs)
    assert "np.float64" not in str(info.value)


def test_unknown_parameter_is_a_type_error():
    with pytest.raises(TypeError, match="stifness"):
        S.reach(stifness=1e5)
    with pytest.raises(TypeError, match="curl"):
        S.reach(curl="strong")


def test_parameters_drawn_within_documented_ranges():
    draws = [S.reach_parameters(seed) for seed in range(200)]
    for name, spec in S.PARAMETERS.items():
        values = np.array([d[name] for d in draws])
        assert values.min() >= spec.low and values.max() <= spec.high, name
    # Fixing one parameter leaves the other draws alone.
    a, b = S.reach_parameters(7), S.reach_parameters(7, curl=1.0)
    assert b["curl"] == 1.0 and all(a[k] == b[k] for k in a if k != "curl")
    # About 40 % of the draws start already moving.
    moving = np.mean([d["start_phase"] > 0 for d in draws])
    assert 0.3 < moving < 0.5


def test_command_line_writes_a_loadable_family(tmp_path, monkeypatch, capsys):
    from octoskill.datasets import _families

    member = _families.Member("m", 1, dict(duration=0.2, tail=0.0, start_phase=0.0, youngs_modulus=5e4))
    monkeypatch.setattr(_families, "FAMILIES", (_families.Family("reaches", "reaches.npz", (member,)),))
    assert S.main(["--quick", "--out", str(tmp_path)]) == 0
    data = _families.read(tmp_path / "reaches.npz")
    assert data["points"].shape == (1, 20, 20, 3) and data["points"].dtype == np.float32
    assert list(data["names"]) == ["m"]
    np.testing.assert_allclose(data["targets"][0], data["points"][0, -1, -1] @ data["base_rotation"], atol=1e-6)
    # Coarse data never lands in the package by accident.
    with pytest.raises(SystemExit) as info:
        S.main(["--quick"])
    assert info.value.code == 2 and "--out" in capsys.readouterr().err
