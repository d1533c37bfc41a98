"""The shipped two-link arm: Pinocchio against the closed (Spong) form, generator, variants."""

from __future__ import annotations

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.resources import shipped_urdf

N_STATES = 250
RTOL = 1e-9


@pytest.fixture(scope="module")
def states() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(20261212)
    q = rng.uniform(-5, 5, (N_STATES, 2))
    v = rng.uniform(-5, 5, (N_STATES, 2))
    tau = rng.uniform(-200, 200, (N_STATES, 2))
    return q, v, tau


def _close(a: np.ndarray, b: np.ndarray) -> None:
    # Relative to the magnitude of the closed-form value (entries can cross zero).
    scale = max(1.0, float(np.max(np.abs(b))))
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * scale)


def test_mass_matrix_matches_closed_form(two_link, states):
    arm = p.TwoLinkArm.paper()
    for q in states[0]:
        m = two_link.mass_matrix(q)
        _close(m, arm.mass_matrix(q))
        assert np.array_equal(m, m.T)


def test_nonlinear_effects_and_gravity_match_closed_form(two_link, states):
    arm = p.TwoLinkArm.paper()
    for q, v in zip(states[0], states[1]):
        _close(two_link.nonlinear_effects(q, v), arm.nonlinear_effects(q, v))
        _close(two_link.gravity_torque(q), arm.gravity_torque(q))
        # C·q̇ from Pinocchio's Coriolis matrix equals the closed form's C·q̇.
        _close(two_link.coriolis_matrix(q, v) @ v, arm.coriolis_matrix(q, v) @ v)


def test_aba_and_rnea_match_closed_form(two_link, states):
    arm = p.TwoLinkArm.paper()
    for q, v, tau in zip(*states):
        _close(two_link.forward_dynamics(q, v, tau), arm.forward_dynamics(q, v, tau))
        a = arm.forward_dynamics(q, v, tau)
        _close(two_link.inverse_dynamics(q, v, a), tau)
        _close(two_link.inverse_mass_matrix(q), np.linalg.inv(arm.mass_matrix(q)))
        _close(two_link.drift(q, v), -np.linalg.solve(arm.mass_matrix(q), arm.nonlinear_effects(q, v)))


def test_closed_form_is_physical(states):
    """Ḋ − 2C is skew-symmetric (passivity) and D is positive definite: checks the typo fixes."""
    arm = p.TwoLinkArm.paper()
    h = 1e-6
    for q, v in zip(states[0][:50], states[1][:50]):
        d_dot = (arm.mass_matrix(q + h * v) - arm.mass_matrix(q - h * v)) / (2 * h)
        n = d_dot - 2 * arm.coriolis_matrix(q, v)
        np.testing.assert_allclose(n, -n.T, atol=1e-6)
        assert np.all(np.linalg.eigvalsh(arm.mass_matrix(q)) > 0)


def test_gravity_is_gradient_of_potential():
    """g(q) = ∂P/∂q with P the closed-form potential energy (angles from the horizontal)."""
    arm = p.TwoLinkArm.paper()

    def potential(q: np.ndarray) -> float:
        z1 = arm.lc1 * np.sin(q[0])
        z2 = arm.l1 * np.sin(q[0]) + arm.lc2 * np.sin(q[0] + q[1])
        return arm.g * (arm.m1 * z1 + arm.m2 * z2)

    rng = np.random.default_rng(3)
    for q in rng.uniform(-5, 5, (20, 2)):
        grad = [(potential(q + e) - potential(q - e)) / 2e-6 for e in np.eye(2) * 1e-6]
        np.testing.assert_allclose(arm.gravity_torque(q), grad, rtol=1e-6, atol=1e-6)


def test_shipped_urdf_is_what_the_generator_writes():
    assert shipped_urdf("two_link").read_text(encoding="utf-8") == p.TwoLinkArm.paper().urdf_string()


def test_shipped_arm_identity(two_link):
    assert two_link.joint_names == ["joint1", "joint2"]
    assert two_link.nq == two_link.nv == 2
    assert two_link.total_mass == pytest.approx(15.0, abs=1e-12)
    lower, upper = two_link.position_limits
    assert np.all(lower <= -5) and np.all(upper >= 5)
    np.testing.assert_allclose(two_link.gravity, [0, 0, -9.81])


@pytest.mark.parametrize(
    "changes",
    [{"m2": 8.0}, {"l1": 1.3, "lc1": 0.6}, {"payload": 2.0}, {"I2": 0.5, "lc2": 0.3}],
    ids=["heavier-m2", "longer-upper-arm", "payload", "other-link2"],
)
def test_variant_changes_mass_matrix_as_closed_form_says(tmp_path, changes):
    paper = p.TwoLinkArm.paper()
    variant = paper.variant(**changes)
    path = variant.write_urdf(tmp_path / "variant.urdf")
    robot = p.load_robot(path)
    rng = np.random.default_rng(7)
    for q in rng.uniform(-5, 5, (30, 2)):
        _close(robot.mass_matrix(q), variant.mass_matrix(q))
        v = rng.uniform(-5, 5, 2)
        _close(robot.nonlinear_effects(q, v), variant.nonlinear_effects(q, v))
    assert robot.total_mass == pytest.approx(variant.total_mass, rel=1e-12)
    # And it really is a different arm.
    assert not np.allclose(variant.mass_matrix([0.1, 0.2]), paper.mass_matrix([0.1, 0.2]))


def test_heavier_m2_formula():
    """D22 grows by Δm2·lc2² exactly: a check of the variant against the printed formula."""
    base, heavy = p.TwoLinkArm.paper(), p.TwoLinkArm.paper().variant(m2=8.0)
    delta = heavy.mass_matrix([0.0, 0.7])[1, 1] - base.mass_matrix([0.0, 0.7])[1, 1]
    assert delta == pytest.approx(3.0 * 0.25**2, rel=1e-12)


@pytest.mark.parametrize("bad", [{"m1": -1.0}, {"lc2": 0.9}, {"g": float("nan")}, {"I1": 0.0}])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(p.ParameterError, match=next(iter(bad))):
        p.TwoLinkArm(**bad)


def test_closed_form_shape_errors():
    with pytest.raises(p.ShapeError, match=r"q must have shape \(2,\), got shape \(3,\)"):
        p.TwoLinkArm.paper().mass_matrix([1.0, 2.0, 3.0])
