"""The predefined-time surface: S(0) = 0, derivatives, regularisation, settling-time bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pdtilc_pin as p
from pdtilc_pin.surface import DEFAULT_STEP_GAIN, MIN_EPS


@pytest.fixture(params=[1 / 7, 0.5, 0.7], ids=["lam=1/7", "lam=0.5", "lam=0.7"])
def surface(request) -> p.PredefinedTimeSurface:
    return p.PredefinedTimeSurface(Ts=8.0, lam=request.param, a=1.4, b=1.0, alpha=100.0)


def test_gain_c(surface):
    assert surface.c == pytest.approx(math.pi / (2 * surface.lam * 8.0 * math.sqrt(1.4)), rel=1e-15)


def test_surface_starts_at_zero_for_any_initial_state(surface):
    rng = np.random.default_rng(0)
    for _ in range(200):
        e0 = rng.uniform(-50, 50, 3) * rng.choice([1e-6, 1.0, 1e2])
        ed0 = rng.uniform(-50, 50, 3)
        s0 = surface.initial_value(e0, ed0)
        np.testing.assert_array_equal(surface.value(0.0, e0, ed0, s0), 0.0)


def test_phi_and_dphi_match_finite_differences(surface):
    rng = np.random.default_rng(1)
    e = np.concatenate([rng.uniform(0.05, 20, 50), -rng.uniform(0.05, 20, 50)])
    h = 1e-6 * np.maximum(1.0, np.abs(e))
    fd = (surface.phi(e + h) - surface.phi(e - h)) / (2 * h)
    np.testing.assert_allclose(surface.dphi(e), fd, rtol=1e-7)
    # φ is odd; φ' even.
    np.testing.assert_allclose(surface.phi(-e), -surface.phi(e), rtol=1e-15)
    np.testing.assert_allclose(surface.dphi(-e), surface.dphi(e), rtol=1e-15)


def test_sdot_is_time_derivative_of_s(surface):
    """Ṡ from derivative() equals dS/dt along a smooth error trajectory e(t)."""
    s0 = np.array([0.7])
    t = np.linspace(0.001, 0.2, 40)
    h = 1e-7
    e = lambda tt: np.array([0.5 + 0.3 * np.sin(4 * tt)])  # noqa: E731
    ed = lambda tt: np.array([1.2 * np.cos(4 * tt)])  # noqa: E731
    edd = lambda tt: np.array([-4.8 * np.sin(4 * tt)])  # noqa: E731
    for tt in t:
        fd = (surface.value(tt + h, e(tt + h), ed(tt + h), s0) - surface.value(tt - h, e(tt - h), ed(tt - h), s0)) / (
            2 * h
        )
        np.testing.assert_allclose(surface.derivative(tt, e(tt), ed(tt), edd(tt), s0), fd, rtol=1e-6)


def test_regularised_dphi_is_finite_at_zero(surface):
    reg = surface.at_step(1e-3)
    c, a, b, lam, eps = reg.c, reg.a, reg.b, reg.lam, reg.eps
    value = reg.dphi(np.array([0.0]))[0]
    assert np.isfinite(value)
    assert value == pytest.approx(c * a * (1 - lam) * eps ** (-lam), rel=1e-12)
    # Below ε the singular term is frozen at ε^(−λ); above it φ' follows the exact formula.
    tiny = np.array([eps / 10, eps / 2])
    np.testing.assert_allclose(
        reg.dphi(tiny), c * (a * (1 - lam) * eps ** (-lam) + b * (1 + lam) * tiny**lam), rtol=1e-12
    )
    bigger = 10 * eps
    exact = c * (a * (1 - lam) * bigger ** (-lam) + b * (1 + lam) * bigger**lam)
    assert reg.dphi(np.array([bigger]))[0] == pytest.approx(exact, rel=1e-12)
    # φ itself is never regularised: the same values with and without ε.
    e = np.array([-1e-3, -eps, -eps / 7, 0.0, eps / 3, 2 * eps])
    np.testing.assert_array_equal(reg.phi(e), surface.phi(e))


@pytest.mark.parametrize("dt", [1e-4, 1e-3, 5e-3])
def test_step_tied_eps_caps_the_step_gain(surface, dt):
    """ε = (c·a·(1−λ)·dt/γ)^(1/λ): the capped low-power term times dt is exactly γ at and below ε."""
    c, b, lam = surface.c, surface.b, surface.lam
    for gamma in (DEFAULT_STEP_GAIN, 0.03, 1.0):
        reg = p.PredefinedTimeSurface(Ts=surface.Ts, lam=lam, eps=surface.step_eps(dt, gamma))
        e = np.concatenate([[0.0], np.logspace(-30, 1, 300)])
        low = (reg.dphi(e) - c * b * (1 + lam) * e**lam) * dt  # the capped term alone
        assert np.all(low <= gamma * (1 + 1e-12))
        np.testing.assert_allclose(low[e <= reg.eps], gamma, rtol=1e-12)
    # A larger step or a smaller γ means a larger ε.
    assert surface.step_eps(2 * dt) > surface.step_eps(dt) > surface.step_eps(dt, gain=10.0)


def test_at_step_resolves_only_an_open_eps():
    open_ = p.PredefinedTimeSurface.paper()
    assert open_.eps is None
    resolved = open_.at_step(1e-3)
    assert resolved.eps == pytest.approx((open_.c * 1.4 * 0.5 * 1e-3 / DEFAULT_STEP_GAIN) ** 2, rel=1e-12)
    assert resolved.at_step(1e-2) is resolved
    fixed = p.PredefinedTimeSurface(Ts=8.0, eps=1e-6)
    assert fixed.at_step(1e-3) is fixed
    # Tiny λ: the rule underflows; ε stays at MIN_EPS so φ' stays finite.
    small = p.PredefinedTimeSurface(Ts=8.0, lam=0.005).at_step(1e-6)
    assert small.eps == MIN_EPS and np.isfinite(small.dphi(0.0))
    with pytest.raises(p.ParameterError, match=r"dt must be > 0 \[s\], got 0\.0"):
        open_.step_eps(0.0)
    with pytest.raises(p.ParameterError, match=r"step gain γ must be > 0, got -1"):
        open_.step_eps(1e-3, gain=-1)


def test_dphi_is_the_derivative_of_phi_down_to_eps(surface):
    """Finite differences near 0: φ' = dφ/de wherever |e| > ε, continuous at ε, frozen below."""
    reg = p.PredefinedTimeSurface(Ts=surface.Ts, lam=surface.lam, eps=1e-9)
    e = np.logspace(-8, -1, 40)
    h = 1e-4 * e
    for sign in (1.0, -1.0):
        x = sign * e
        fd = (reg.phi(x + h) - reg.phi(x - h)) / (2 * h)
        np.testing.assert_allclose(reg.dphi(x), fd, rtol=1e-6)
    below = np.array([0.0, 1e-12, 5e-10, -1e-9])
    high = reg.c * reg.b * (1 + reg.lam) * np.abs(below) ** reg.lam  # the b-term, never regularised
    np.testing.assert_allclose(reg.dphi(below) - high, reg.c * reg.a * (1 - reg.lam) * 1e-9 ** (-reg.lam), rtol=1e-12)
    assert reg.dphi(1e-9 * (1 + 1e-9)) == pytest.approx(reg.dphi(1e-9), rel=1e-8)


def test_phi_dphi_is_odd_and_even_and_zero_at_zero(surface):
    reg = surface.at_step(1e-3)
    e = np.array([0.0, 1e-300, 1e-20, 3e-7, 0.4, 12.0])
    phi, dphi = reg.phi_dphi(e)
    np.testing.assert_array_equal(reg.phi_dphi(-e)[0], -phi)
    np.testing.assert_array_equal(reg.phi_dphi(-e)[1], dphi)
    assert phi[0] == 0.0 and np.all(phi[1:] > 0.0) and np.all(np.isfinite(dphi))
    np.testing.assert_array_equal(phi, reg.phi(e))
    np.testing.assert_array_equal(dphi, reg.dphi(e))


def test_surface_starts_at_zero_when_regularised(surface):
    reg = surface.at_step(1e-3)
    rng = np.random.default_rng(3)
    e0 = np.concatenate([[0.0, reg.eps, -reg.eps / 3], rng.uniform(-1e-6, 1e-6, 20), rng.uniform(-20, 20, 20)])
    ed0 = rng.uniform(-5, 5, e0.size)
    s0 = reg.initial_value(e0, ed0)
    np.testing.assert_array_equal(reg.value(0.0, e0, ed0, s0), 0.0)


def test_unregularised_dphi_is_singular():
    s = p.PredefinedTimeSurface(Ts=8.0, eps=0.0)
    assert np.isinf(s.dphi(np.array([0.0]))[0])


def test_t_delta_drops_the_exponential():
    s = p.PredefinedTimeSurface(Ts=8.0, t_delta=0.05)
    np.testing.assert_allclose(s.decay([0.0, 0.04]), np.exp(-100 * np.array([0.0, 0.04])))
    np.testing.assert_array_equal(s.decay([0.06, 1.0]), 0.0)
    assert p.PredefinedTimeSurface(Ts=8.0).decay(5.0) == pytest.approx(np.exp(-500.0))


@pytest.mark.parametrize("e0", np.logspace(-2, 4, 13).tolist())
def test_scalar_sliding_dynamics_settle_within_the_bound(surface, e0):
    """ė = −φ(e) integrated finely reaches δ at t(δ) with t(δ) + t_s(δ) = t_s(e0) (1e-4 s)."""
    delta = 1e-6

    def hit(_t, y):
        return y[0] - delta

    hit.terminal = True
    bound = float(surface.settling_time(e0))
    sol = solve_ivp(
        lambda _t, y: -surface.phi(y),
        (0.0, 2 * surface.Ts),
        [e0],
        method="LSODA",
        rtol=1e-11,
        atol=1e-13,
        events=hit,
    )
    assert sol.status == 1, "never reached δ"
    t_delta = float(sol.t_events[0][0])
    assert t_delta <= bound + 1e-4
    assert t_delta + float(surface.settling_time(delta)) == pytest.approx(bound, abs=1e-4)
    assert bound < surface.Ts


def test_bound_below_ts_for_huge_errors(surface):
    e0 = np.array([0.0, 1e-3, 1.0, 1e3, 1e8])
    bound = surface.settling_time(e0)
    assert bound[0] == 0.0 and np.all(np.diff(bound) > 0) and np.all(bound < surface.Ts)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"Ts": 8.0, "lam": 1.0}, r"0 < λ < 1, got 1\.0"),
        ({"Ts": 8.0, "lam": 0.0}, r"got 0\.0"),
        ({"Ts": 8.0, "lam": 7}, r"got 7.*1/7 or λ = 0\.7"),
        ({"Ts": 0.0}, r"Ts must be > 0, got 0\.0"),
        ({"Ts": -1.0}, r"Ts must be > 0, got -1\.0"),
        ({"Ts": 8.0, "a": -1.4}, r"a must be > 0, got -1\.4"),
        ({"Ts": 8.0, "alpha": 0.0}, r"alpha must be > 0"),
        ({"Ts": 8.0, "eps": -1e-3}, r"eps \(ε\) must be None \(tied to dt\) or a finite number >= 0, got -0\.001"),
        ({"Ts": float("nan")}, r"Ts must be a finite number, got nan"),
        ({"Ts": 8.0, "t_delta": -1.0}, r"t_delta must be None or > 0"),
    ],
)
def test_bad_surface_parameters(kwargs, match):
    with pytest.raises(p.ParameterError, match=match):
        p.PredefinedTimeSurface(**kwargs)
