"""A fair comparison (issue 18, laws side): the sign-consistent paper law, the shared feedback budget,
the exact sampled S-loop conditions, the model-use labels and the delayed-loop update."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.exceptions import DivergenceError
from pdtilc_pin.laws import LAWS, MODEL_USES, LawContext, law_from_params
from pdtilc_pin.laws.budget import effective_inertia
from pdtilc_pin.laws.sampled_loop import (
    chatter_threshold,
    default_loop_gain,
    loop_gain_bound,
    loop_polynomial,
    max_root,
)
from pdtilc_pin.references import sample_reference
from pdtilc_pin.references.sinusoid import default_reference
from pdtilc_pin.sim import DigitalSettings

REF = p.SinusoidReference.paper()


def _ctx(robot: p.Robot, **kw) -> LawContext:
    qd = sample_reference(REF if robot.nv == 2 else default_reference(robot), np.linspace(0, 5, 100), robot.nv)[0]
    return LawContext(robot, qd, **kw)


# -- the interface the reports read ----------------------------------------------------------
def test_every_law_states_its_model_use_and_every_fair_law_gets_the_same_bandwidth(two_link):
    ctx = _ctx(two_link)
    laws = {name: law_from_params(name, {}, ctx) for name in LAWS}
    assert MODEL_USES == ("none", "gains", "update", "feedforward")
    assert {name: law.model_use for name, law in laws.items()} == {
        "paper": "none",
        "arimoto": "none",
        "pd": "none",
        "computed_torque": "feedforward",
        "realisable": "feedforward",
        "paper_consistent": "gains",
        "arimoto_inverse": "update",
        "ct_ilc": "feedforward",
        "gradient": "update",
        "norm_optimal": "update",
    }
    # One budget: Tc·max eig(M⁻¹·K_v) = 0.3 at Tc = 1 ms for every law but the paper's own gains (the
    # model-based laws included: their in-trial PD is the budget's, laws/model_based.py).
    weak = ("paper",)
    fair = {name: law.feedback_bandwidth for name, law in laws.items() if name not in weak}
    assert all(laws[name].feedback_bandwidth < 300.0 for name in weak)
    assert all(bw == pytest.approx(300.0, rel=1e-9) for bw in fair.values()), fair
    assert laws["paper"].feedback_bandwidth == pytest.approx(2.0)  # max eig(H2⁻¹·H1) of the derived gains


def test_ablations_change_what_the_law_uses(two_link):
    ctx = _ctx(two_link)
    uses = {
        str(params): law_from_params("realisable", params, ctx).model_use
        for params in ({}, {"gamma": 0.0}, {"feedforward": 0}, {"gamma": 0.0, "feedforward": 0})
    }
    assert list(uses.values()) == ["feedforward", "feedforward", "update", "none"]
    assert law_from_params("arimoto_inverse", {"gamma": 0.0}, ctx).model_use == "none"
    assert law_from_params("paper_consistent", {"coupled": 0}, ctx).model_use == "none"


def test_the_coupled_budget_shape_is_the_harmonic_mean_at_the_same_peak_rate(two_link):
    """K_v ∝ M̄ = (mean M⁻¹)⁻¹ along the reference, max eig((M + Ka)⁻¹·K_v) = ω_b over every configuration."""
    from pdtilc_pin.laws.budget import FeedbackBudget, harmonic_inertia

    ctx = _ctx(two_link)
    masses = ctx.masses()
    mbar = np.linalg.inv(np.mean([np.linalg.inv(m) for m in masses], axis=0))
    np.testing.assert_allclose(harmonic_inertia(masses), mbar, rtol=1e-12)
    for shape in ("diagonal", "matrix"):
        budget = FeedbackBudget.from_context(ctx, shape=shape)
        rates = np.array([np.linalg.eigvals(np.linalg.solve(m, budget.velocity_gain())).real for m in masses])
        assert rates.max() == pytest.approx(budget.bandwidth, rel=1e-9)
        assert rates.min() > (0.6 if shape == "matrix" else 0.15) * budget.bandwidth  # measured 0.64 / 0.17
    with pytest.raises(p.ParameterError, match="shape must be one of"):
        FeedbackBudget.from_context(ctx, shape="round")
    law = law_from_params("paper_consistent", {}, ctx)
    ratio = law.H1 / law.H2  # H1 ∝ H2 ∝ M̄: the S-loop's modes pair exactly
    np.testing.assert_allclose(ratio, ratio[0, 0], rtol=1e-9)


def test_learning_off_keeps_the_memory_at_zero(two_link):
    law = law_from_params("realisable", {"gamma": 0.0}, _ctx(two_link))
    x0 = np.concatenate([REF.sample(np.zeros(1))[0][0] + 0.01, np.zeros(2)])
    result = p.run_ilc(
        two_link, REF, p.PredefinedTimeSurface.paper(Ts=0.2), law, trials=2, duration=0.3,
        initial_states=np.tile(x0, (2, 1)),
    )
    np.testing.assert_array_equal(result.trials[0].u, result.trials[1].u)  # the same trial twice: nothing learned


# -- the exact sampled S-loop ----------------------------------------------------------------
@pytest.mark.parametrize(("d", "a", "bound"), [(1, 0.1, 0.94), (1, 0.3, 0.76), (2, 0.1, 0.54), (2, 0.3, 0.26)])
def test_loop_gain_bounds_match_the_issue_figures(d, a, bound):
    assert loop_gain_bound(a, d) == pytest.approx(bound, abs=0.006)


def test_loop_polynomial_special_cases():
    # Ka = 0, backward difference: z·[(z − 1)²·z^d + g·((z − 1) + (a/2)(z + 1))].
    g, a = 0.4, 0.2
    for d in (0, 1, 2):
        inner = np.polyadd(np.polymul([1, -2, 1], np.r_[1.0, np.zeros(d)]), g * np.array([1 + a / 2, -1 + a / 2]))
        np.testing.assert_allclose(loop_polynomial(g, a, d), np.polymul(inner, [1.0, 0.0]), atol=1e-15)
    # d = 0, a → 0 with Ka: g < 2·(1 − μa), i.e. Tc·eig((M + Ka)⁻¹·Ks) < 2·(1 − μa)/(1 + μa).
    for mu_a in (0.0, 0.25, 0.5, 0.9):
        assert loop_gain_bound(1e-7, 0, mu_a) == pytest.approx(2.0 * (1.0 - mu_a), abs=1e-4)
    # The neutral-type q̈ loop alone (g = 0, a = 0; the double root at z = 1 set aside): μa < 1, μa < 2/β − 1 filtered.
    def neutral(mu_a: float, beta: float = 1.0) -> float:
        roots = np.roots(loop_polynomial(0.0, 0.0, 0, mu_a, beta))
        return float(np.abs(roots[np.abs(roots - 1.0) > 1e-6]).max())

    assert neutral(0.99) < 1.0 < neutral(1.01)
    beta = 1.0 - math.exp(-2.0 * math.pi * 50.0 * 1e-3)
    edge = 2.0 / beta - 1.0
    assert neutral(0.99 * edge, beta) < 1.0 < neutral(1.01 * edge, beta)
    # Small g: the double root at z = 1 stays inside iff a < 2/(2d + 1), whatever the gain.
    for d in (0, 1, 2):
        edge_a = 2.0 / (2 * d + 1)
        assert max_root(1e-4, 0.95 * edge_a, d) < 1.0 < max_root(1e-4, 1.05 * edge_a, d)


def test_chatter_thresholds_of_the_paper_surface_at_the_default_loop_gain():
    """The |e| below which φ'(e)·Tc leaves the stable region (g = 0.3, Tc = 1 ms, Ts = 8 s)."""
    s = p.PredefinedTimeSurface.paper()
    k = s.c * s.a * (1 - s.lam) * 1e-3
    assert chatter_threshold(k, s.lam, 0.3, 1) == pytest.approx(1.7e-7, rel=0.01)
    assert chatter_threshold(k, s.lam, 0.3, 2) == pytest.approx(6.9e-7, rel=0.01)


def test_default_loop_gain_shrinks_with_the_delay(two_link):
    """Up to d = 1 the budget's 0.3 is inside half the exact bound; beyond, it is half the bound."""
    gains = [default_loop_gain(0.1, d) for d in range(5)]
    assert gains[:2] == [0.3, 0.3]
    assert gains[2] == pytest.approx(0.5 * loop_gain_bound(0.1, 2), rel=1e-3)
    assert all(a > b for a, b in zip(gains[1:], gains[2:]))
    law = law_from_params("realisable", {}, _ctx(two_link, delay=3))
    assert law.feedback_bandwidth == pytest.approx(gains[3] / 1e-3, rel=1e-9)


def test_pre_trial_check_refuses_an_unstable_s_loop_naming_mu_and_the_bound(ur5):
    """Ka = 0.5·D at loop gain 0.3 on UR5: the separate conditions (μa < 1, Tc·μs < 2) hold, the joint one fails."""
    ctx = _ctx(ur5)
    D = effective_inertia(ctx.masses())
    law = law_from_params("realisable", {"Ka": (0.5 * D).tolist(), "loop_gain": 0.3}, ctx)
    ref = default_reference(ur5)
    x0 = np.concatenate([ref.position(0.0), np.zeros(6)])[None]
    with pytest.raises(DivergenceError, match=r"cannot run in digital mode.*μ = eig\(M⁻¹·Ka\) = .*exact bound is"):
        p.run_ilc(ur5, ref, p.PredefinedTimeSurface(Ts=0.1), law, trials=1, duration=0.2, initial_states=x0,
                  digital=DigitalSettings())


def test_paper_consistent_refuses_a_q_ddot_gain_beyond_the_sampled_bound(two_link):
    ctx = _ctx(two_link)
    D = effective_inertia(ctx.masses())
    law = law_from_params("paper_consistent", {"H1": [300.0, 30.0], "H2": (1.5 * D).tolist()}, ctx)
    x0 = np.concatenate([REF.position(0.0), REF.velocity(0.0)])[None]
    with pytest.raises(DivergenceError, match=r"μ = eig\(M⁻¹·Ka\) = 1\.\d+ must be below 1"):
        p.run_ilc(two_link, REF, p.PredefinedTimeSurface(Ts=0.1), law, trials=1, duration=0.2, initial_states=x0,
                  digital=DigitalSettings())
    with pytest.raises(p.ConfigError, match=r"law.mu_a = 1.5 must be below 1"):
        law_from_params("paper_consistent", {"mu_a": 1.5}, ctx)


def test_sign_consistent_theorem_3_factor_is_below_one_for_any_spd_h2(two_link):
    law = law_from_params("paper_consistent", {}, _ctx(two_link))
    for q in ([0.0, 0.0], [1.0, -2.0], [3.0, 2.5]):
        minv = np.linalg.inv(two_link.mass_matrix(np.array(q)))
        mu = np.linalg.eigvals(minv @ law.H2).real
        assert law.rho(minv[None])[0] == pytest.approx(float(np.max(1.0 / (1.0 + mu))), rel=1e-12)
        assert law.rho(minv[None])[0] < 1.0


# -- evidence ----------------------------------------------------------------------------------
def test_paper_consistent_converges_model_free_in_digital_mode_with_noise(two_link):
    """Paper arm, digital, noise 1e-4, derived gains, 5 trials of 3 s (Ts = 2 s) from the paper's random states."""
    trials = 5
    x0 = p.paper_initial_states(trials, 2, seed=1)
    ctx = LawContext(two_link, np.vstack([sample_reference(REF, np.linspace(0, 3, 100), 2)[0], x0[:, :2]]))
    law = law_from_params("paper_consistent", {}, ctx)
    result = p.run_ilc(
        two_link, REF, p.PredefinedTimeSurface.paper(Ts=2.0), law, trials=trials, duration=3.0, initial_states=x0,
        digital=DigitalSettings(noise_q=1e-4, noise_v=1e-4, torque_limit=tuple(two_link.effort_limits)),
    )
    worst = result.mae_after_ts.max(axis=1)
    assert np.all(worst[2:] <= 1e-4), worst  # the floor is the noise's, 0.8·1e-4
    peak = result.trials[-1].u[result.trials[-1].t > 1.0]
    ref_peak = result.trials[2].u[result.trials[2].t > 1.0]
    assert np.all(np.abs(np.abs(peak).max(axis=0) / np.abs(ref_peak).max(axis=0) - 1.0) <= 0.10)


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_no_chatter_from_a_tiny_initial_error_over_30_trials(two_link, delay):
    """30 noise-free trials from 1e-9 rad with d = 0, 1, 2 periods of delay (realisable defaults).

    Bounds: |S| after 0.1 s ≤ 2·φ((d + 1)·Tc·max|q̇_d|), the surface value of the error that a lag of
    d + 1 periods behind the reference makes (what a delayed loop measures); the torque's deviation
    from the mean of its neighbours ≤ 5 % of the peak torque (the chatter of an unstable loop is
    ≥ 1e4 N·m here). And no growth: trial 30's max |S| within 1.5× trial 2's.
    """
    surface = p.PredefinedTimeSurface.paper(Ts=2.0)
    T = 2.2
    qd, vd, _ = sample_reference(REF, np.linspace(0, T, 200), 2)
    law = law_from_params("realisable", {}, LawContext(two_link, qd, delay=delay))
    x0 = np.concatenate([qd[0] + 1e-9, vd[0]])
    result = p.run_ilc(
        two_link, REF, surface, law, trials=30, duration=T, initial_states=np.tile(x0, (30, 1)),
        digital=DigitalSettings(sensor_delay=delay),
    )
    s_bound = 2.0 * float(surface.phi((delay + 1) * 1e-3 * 3.0))
    s_max, hp = [], []
    for trial in result.trials:
        late = trial.t > 0.1
        u = trial.u[late]
        s_max.append(np.abs(trial.s[late]).max())
        hp.append(np.abs(u[1:-1] - 0.5 * (u[2:] + u[:-2])).max() / np.abs(u).max())
    assert max(s_max) <= s_bound, (max(s_max), s_bound)
    assert max(hp) <= 0.05, max(hp)
    assert s_max[-1] <= 1.5 * s_max[1], s_max


def test_realisable_memory_learns_the_disturbance_only(two_link):
    """Exact model, digital mode (noise-free), d(t) = [3·sin t, 1 − e^(−t)]: the fixed point is m = −G = −d(t).

    (The memory learns the disturbance plus the model error along the trial, not the tracking: S is
    held by the in-trial feedback.) Away from the Q-filter's end transients, after 3 trials; the
    tolerance 0.25 N·m (|d| up to 3 N·m) covers the O(Tc) error of the held torque against the
    central-difference q̈ (measured 0.20 N·m on joint 1, 0.04 on joint 2).
    """
    from pdtilc_pin.disturbance import paper_disturbance

    law = law_from_params("realisable", {}, _ctx(two_link))
    x0 = np.concatenate([REF.position(0.0), REF.velocity(0.0)])
    result = p.run_ilc(
        two_link, REF, p.PredefinedTimeSurface.paper(Ts=2.0), law, trials=3, duration=3.0,
        initial_states=np.tile(x0, (3, 1)), disturbance=paper_disturbance, digital=DigitalSettings(),
    )
    memory = np.zeros_like(result.trials[0].u)
    for trial in result.trials:
        memory = law.next_memory(memory, trial)
    t = result.trials[-1].t
    d = np.array([paper_disturbance(ti) for ti in t])
    middle = (t > 0.5) & (t < 2.5)
    np.testing.assert_allclose(memory[middle], -d[middle], rtol=0, atol=0.25)


# -- learning through the sampled loop (item 2 of the review) ---------------------------------------
def test_learning_from_the_feedback_grows_where_the_sampled_sensitivity_exceeds_one():
    """S = 1/(1 + L) of the budget's PD mode: at Nyquist (z = −1) L = −ω_b·Tc/2 exactly, so max|S| = 1/(1 − g/2)."""
    from pdtilc_pin.laws.sampled_loop import pd_sensitivity

    peak, f_peak, f_cross = pd_sensitivity(300.0, 1e-3)
    assert peak == pytest.approx(1.0 / (1.0 - 0.15), rel=1e-6) and f_peak == pytest.approx(500.0)
    assert 60.0 < f_cross < 70.0  # measured 65.3 Hz
    delayed, _, cross_delayed = pd_sensitivity(300.0, 1e-3, delay=1)
    assert delayed > peak and cross_delayed < f_cross  # measured 1.61 above 40.4 Hz
    weak, _, _ = pd_sensitivity(30.0, 1e-3)
    assert 1.0 < weak < peak  # every sampled PD has |S| > 1 somewhere (Bode), less with less bandwidth


def test_the_memory_is_projected_onto_the_torque_limit(two_link):
    law = law_from_params("arimoto", {}, _ctx(two_link))
    law.q_filter = None
    t = np.linspace(0.0, 1.0, 11)
    e = np.tile([[1.0, -1.0]], (11, 1))
    trial = p.Trial(t=t, q=e, v=e, qdd=e, u=e, e=e, edot=e, s=e, sdot=e, rho=t, x0=np.zeros(4), s0=np.zeros(2))
    free = law.next_memory(np.zeros((11, 2)), trial)
    assert np.abs(free).max() > 1e4  # Kp·e with the budget's stiff gains
    bounded = law.next_memory(np.zeros((11, 2)), trial, limit=(50.0, 5.0))
    np.testing.assert_array_equal(bounded, np.clip(free, [-50.0, -5.0], [50.0, 5.0]))
    np.testing.assert_array_equal(law.next_memory(np.zeros((11, 2)), trial, limit=math.inf), free)


@pytest.mark.parametrize("name", ["arimoto", "arimoto_inverse", "pd", "computed_torque", "realisable", "ct_ilc",
                                  "paper_consistent"])
def test_every_budgeted_law_runs_digital_trials_without_divergence_or_saturation(two_link, name):
    """Paper arm, digital, noise 1e-4, the paper's random states (±5 rad, ±5 rad/s), 6 trials of 3 s (Ts = 2 s).

    The budget's 300 rad/s PD saturates in the first samples (Kp·e0 ≫ 1e4 N·m for e0 of radians); after
    1 s no sample may reach the limit, and the error after Ts must not grow (the memory's anti-windup and
    the Q-filter: without them ``arimoto`` went from 7e-8 to 2.96 rad at trial 10 of the paper's config).
    """
    trials = 6
    x0 = p.paper_initial_states(trials, 2, seed=3)
    ctx = LawContext(two_link, np.vstack([sample_reference(REF, np.linspace(0, 3, 100), 2)[0], x0[:, :2]]))
    law = law_from_params(name, {}, ctx)
    limit = tuple(two_link.effort_limits)
    result = p.run_ilc(
        two_link, REF, p.PredefinedTimeSurface.paper(Ts=2.0), law, trials=trials, duration=3.0, initial_states=x0,
        digital=DigitalSettings(noise_q=1e-4, noise_v=1e-4, torque_limit=limit),
    )
    late = max(float(np.abs(trial.u[trial.t >= 1.0]).max()) for trial in result.trials)
    assert late < 0.1 * min(limit), late  # measured ≤ 200 N·m against 1e4
    worst = result.mae_after_ts.max(axis=1)
    learns = name not in ("pd", "computed_torque")
    assert worst[-1] <= (2e-4 if learns else 1e-2) and worst[-1] <= 1.5 * worst[2:].min() + 1e-5, worst


# -- the exact multivariable S-loop check (Ka ≠ 0, any delay) ----------------------------------------
def _det_p(G, A, a, d, z):
    n = G.shape[0]
    lead = z**d * (z - 1) ** 2 * (z - 1 + 1.0)
    return np.linalg.det(lead * np.eye(n) + ((z - 1) + 0.5 * a * (z + 1)) * z * G + (z - 1) * ((z - 1) + a * z) * A)


@pytest.mark.parametrize("d", [0, 1, 2])
def test_the_companion_matrix_is_the_per_mode_polynomial_when_the_gains_commute(d):
    from pdtilc_pin.laws.sampled_loop import loop_companion

    G, A = np.diag([0.3, 0.1]), np.diag([0.5, 1.0 / 6.0])
    radius = np.abs(np.linalg.eigvals(loop_companion(G, A, 0.05, d))).max()
    assert radius == pytest.approx(max(max_root(0.3, 0.05, d, 0.5), max_root(0.1, 0.05, d, 1.0 / 6.0)), rel=1e-9)


def test_the_d0_condition_is_tc_eig_of_m_plus_ka_inverse_ks_below_2_1_minus_mu_over_1_plus_mu():
    """Ka ∝ Ks, a → 0: Tc·eig(M⁻¹·Ks) < 2(1 − μa), i.e. Tc·eig((M + Ka)⁻¹·Ks) < 2(1 − μa)/(1 + μa)."""
    for mu_a in (0.0, 0.25, 0.5, 0.8):
        assert loop_gain_bound(1e-6, 0, mu_a) == pytest.approx(2.0 * (1.0 - mu_a), abs=1e-4)


def test_the_exact_check_decides_a_non_commuting_pair_the_per_mode_rule_gets_wrong():
    """M, Ks, Ka with M⁻¹·Ks and M⁻¹·Ka not sharing eigenvectors (found by a seeded search, d = 0, a = 0.05)."""
    from pdtilc_pin.laws.sampled_loop import loop_companion, mode_pairs, s_loop_condition, spectral_radius

    M = np.array([[2.2674686787246254, -0.2950397989574618], [-0.2950397989574618, 3.058417440172652]])
    Ks, Ka = np.diag([1356.606735463113, 545.526842798896]), np.diag([0.6565599942552067, 2.1931308874755])
    G, A = 1e-3 * np.linalg.solve(M, Ks), np.linalg.solve(M, Ka)
    assert not np.allclose(G @ A, A @ G)
    roots = np.linalg.eigvals(loop_companion(G, A, 0.05, 0))
    assert len(roots) == 2 * 3
    for z in roots:  # the companion's eigenvalues are the latent roots of the matrix polynomial
        assert abs(_det_p(G, A, 0.05, 0, z)) < 1e-9 * max(1.0, abs(z) ** 6)
    per_mode = max(max_root(1e-3 * s, 0.05, 0, a) for s, a in mode_pairs(M, Ks, Ka))
    assert per_mode > 1.06 and spectral_radius(M, Ks, Ka, 1e-3, 0.05) < 0.95  # measured 1.066 / 0.946
    assert s_loop_condition(M, Ks, Ka, 1e-3, a_max=0.05) == ""
    message = s_loop_condition(M, 3.0 * Ks, Ka, 1e-3, a_max=0.05)
    assert "unstable" in message and "μ = eig(M⁻¹·Ka)" in message
