"""The fair comparison's reporting: the settling time of the exact surface dynamics, ρ against the plant,
the model-use and bandwidth columns, Theorem 3's premise measured both ways."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pdtilc_pin as p
from pdtilc_pin.laws import LAWS, PDTypeILC, RealisablePTILC
from pdtilc_pin.laws.base import generalised_eigenvalues
from pdtilc_pin.metrics import rho_against_plant
from pdtilc_pin.sim import plant_robot

TOL = 1e-3


@pytest.fixture(scope="module")
def surface() -> p.PredefinedTimeSurface:
    return p.PredefinedTimeSurface.paper()


@pytest.mark.parametrize("e0", [1e-2, 0.3, 1.0, -2.0, 40.0])
def test_surface_settling_without_s0_is_theorem_2(surface, e0):
    """ė(0) = −φ(e(0)) makes S0 = 0: then S ≡ 0 is ė = −φ(e) and the time to tol is t_s(e0) − t_s(tol)."""
    edot0 = -float(surface.phi(e0))
    expected = float(surface.settling_time(e0) - surface.settling_time(TOL))
    assert float(surface.surface_settling_time(e0, edot0, TOL)) == pytest.approx(expected, abs=1e-9)


def _reference(surface, e0: float, edot0: float, tol: float) -> float:
    """A fine-step DOP853 integration of ė = −φ(e) + S0·exp(−α·t) to the last entry into |e| ≤ tol.

    It stops at the first entry after which the exponential can no longer push e out (|S0·w| < φ(tol)).
    """
    s0 = edot0 + float(surface.phi(e0))
    quiet = max(0.0, math.log(max(abs(s0), 1e-300) / float(surface.phi(tol))) / surface.alpha)

    def inside(t, y):
        return abs(y[0]) - tol if t > quiet else 1.0

    inside.terminal = True
    inside.direction = -1
    if abs(e0) <= tol and abs(s0) <= float(surface.phi(tol)):
        return 0.0
    sol = solve_ivp(
        lambda t, y: -surface.phi(y) + s0 * np.exp(-surface.alpha * t),
        (0.0, 3 * surface.Ts),
        [e0],
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
        max_step=1e-3,
        events=inside,
        dense_output=True,
    )
    assert sol.status == 1
    if abs(float(sol.sol(quiet)[0])) <= tol:  # inside at the quiet time: the last exit came before it
        grid = np.linspace(0.0, quiet, 200001)
        above = np.flatnonzero(np.abs(sol.sol(grid)[0]) > tol)
        return float(grid[above[-1]]) if len(above) else 0.0
    return float(sol.t_events[0][0])


@pytest.mark.parametrize("e0, edot0", [(1.0, 0.0), (2.0, -5.0), (-3.0, 4.0), (5e-4, 3.0), (0.0, 50.0)])
def test_surface_settling_matches_a_fine_step_reference(surface, e0, edot0):
    ours = float(surface.surface_settling_time(e0, edot0, TOL))
    assert ours == pytest.approx(_reference(surface, e0, edot0, TOL), abs=2e-5)


def test_surface_settling_can_exceed_ts(surface):
    """ė(0) = 1e12 rad/s from e(0) = 0: e = 0 (to 1e-12 rad) arrives at 8.117 s > Ts = 8 s."""
    late = float(surface.surface_settling_time(0.0, 1e12, 1e-12))
    assert late == pytest.approx(8.117, abs=1e-3) and late > surface.Ts
    assert np.all(surface.settling_time(np.array([0.0, 1e3, 1e8])) < surface.Ts)  # Theorem 2's t_s stays below


def test_surface_settling_is_vectorised_and_checks_tol(surface):
    e0, edot0 = np.array([1.0, -2.0, 0.5]), np.array([0.0, 3.0, -1.0])
    both = surface.surface_settling_time(e0, edot0, TOL)
    one = [float(surface.surface_settling_time(a, b, TOL)) for a, b in zip(e0, edot0)]
    np.testing.assert_allclose(both, one, atol=1e-6)
    with pytest.raises(p.ParameterError, match=r"tol must be a number > 0 \[rad\], got 0\.0"):
        surface.surface_settling_time(1.0, 0.0, 0.0)
    with pytest.raises(p.ParameterError, match="one shape"):
        surface.surface_settling_time([1.0, 2.0], [0.0], TOL)


def test_trial_metrics_report_the_surface_settling_time():
    result = p.run_ilc(
        p.load_robot("two_link"),
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=1.0),
        PDTypeILC.paper(),
        trials=1,
        duration=1.5,
        seed=3,
    )
    trial, surface = result.trials[0], result.surface
    expected = surface.surface_settling_time(trial.e[0], trial.edot[0], result.metrics[0].settle_tol)
    np.testing.assert_allclose(result.settling_bound[0], expected)


# -- ρ against the plant ---------------------------------------------------------------


@pytest.fixture(scope="module")
def arm() -> p.Robot:
    return p.load_robot("two_link")


def _trial_at(q: np.ndarray) -> p.Trial:
    n, m = q.shape[1], len(q)
    z = np.zeros((m, n))
    return p.Trial(
        t=np.linspace(0, 1, m), q=q, v=z, qdd=z, u=z, e=z, edot=z, s=z, sdot=z, rho=np.zeros(m),
        x0=np.zeros(2 * n), s0=np.zeros(n),
    )  # fmt: skip


@pytest.mark.parametrize("scale, gamma", [(1.2, 1.0), (1.25, 0.5), (0.8, 1.5)])
def test_realisable_plant_rho_for_a_mass_scale_is_closed_form(arm, scale, gamma):
    """M = s·M̂ (every link s times heavier): ρ(I − γ·M̂·M⁻¹) = |1 − γ/s| at every configuration."""
    law = RealisablePTILC(arm, Ks=[100.0, 20.0], gamma=gamma)
    q = np.c_[np.linspace(-2, 2, 25), np.linspace(3, -3, 25)]
    rho = rho_against_plant(law, arm, plant_robot(arm, mass_scale=scale), _trial_at(q), stride=1)
    np.testing.assert_allclose(rho, abs(1.0 - gamma / scale), rtol=1e-9)
    assert float(law.contraction(np.ones((1, 2)))[0]) == pytest.approx(abs(1 - gamma))  # the model's: blind to s


def test_paper_law_plant_rho_uses_the_plants_mass(arm):
    """A model-free factor, ρ((I − M⁻¹·H2)⁻¹) = max 1/|1 − μ|: with M = s·M̂, μ_plant = μ_model / s."""
    law = PDTypeILC.paper()
    q = np.c_[np.linspace(-1, 1, 7), np.linspace(0.5, 2.5, 7)]
    masses = np.array([arm.mass_matrix(x) for x in q])
    mu = p.laws.base.eigenvalues_minv_times(masses, law.H2)
    rho = rho_against_plant(law, arm, plant_robot(arm, mass_scale=1.5), _trial_at(q), stride=1)
    np.testing.assert_allclose(rho, np.max(1.0 / np.abs(1.0 - mu / 1.5), axis=-1), rtol=1e-9)


def test_plant_rho_is_the_trials_own_without_mismatch(arm):
    trial = _trial_at(np.zeros((4, 2)))
    trial.rho[:] = [0.1, 0.3, 0.2, 0.0]
    law = PDTypeILC.paper()
    np.testing.assert_array_equal(rho_against_plant(law, arm, None, trial), trial.rho)
    np.testing.assert_array_equal(rho_against_plant(law, arm, arm, trial), trial.rho)
    assert LAWS["pd"].from_params({}, _ctx(arm)).plant_contraction(np.eye(2)[None], np.eye(2)[None]) is None


def _ctx(arm):
    return p.laws.LawContext(arm, np.zeros((3, 2)))


def test_realisable_plant_rho_with_a_payload_on_the_paper_arm(arm):
    """20 % of the arm's mass at the tip: ρ(I − M̂·M⁻¹) = 1 − min ν(M⁻¹·M̂) ≈ 0.55 along q_d = [sin 3t, cos 3t]."""
    law = RealisablePTILC(arm, Ks=[100.0, 20.0])
    t = np.linspace(0.0, 2 * np.pi / 3, 61)
    q = np.c_[np.sin(3 * t), np.cos(3 * t)]
    plant = plant_robot(arm, payload=0.2 * arm.total_mass)
    rho = rho_against_plant(law, arm, plant, _trial_at(q), stride=1)
    nu = generalised_eigenvalues(np.array([arm.mass_matrix(x) for x in q]), np.array([plant.mass_matrix(x) for x in q]))
    np.testing.assert_allclose(rho, 1.0 - nu[:, 0], rtol=1e-12)
    assert 0.54 < rho.min() and rho.max() < 0.56


def test_generalised_eigenvalues_are_those_of_b_inverse_a():
    rng = np.random.default_rng(1)
    X, Y = rng.normal(size=(2, 3, 3))
    A, B = X @ X.T + np.eye(3), Y @ Y.T + np.eye(3)
    np.testing.assert_allclose(generalised_eigenvalues(A, B), np.sort(np.linalg.eigvals(np.linalg.solve(B, A)).real))


@pytest.mark.parametrize("law_name", ["ct_ilc", "arimoto_inverse"])
def test_model_update_laws_plant_rho_for_a_mass_scale(arm, law_name):
    """Their docstrings' ρ(I − γ·M̂·M⁻¹): |1 − γ/s| for M = s·M̂."""
    q = np.c_[np.linspace(-2, 2, 9), np.linspace(3, -3, 9)]
    law = LAWS[law_name].from_params({"gamma": 0.8}, p.laws.LawContext(arm, q))
    rho = rho_against_plant(law, arm, plant_robot(arm, mass_scale=1.6), _trial_at(q), stride=1)
    np.testing.assert_allclose(rho, 0.5, rtol=1e-9)


# -- the tables ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def digital_comparison():
    """Digital mode, every link 1.25× heavier than the model, 2 trials: mismatch the model's ρ cannot see."""
    from pdtilc_pin.app.compare import compare_laws
    from pdtilc_pin.app.config import load_config, shipped_configs

    config = load_config(shipped_configs()["paper"]).with_overrides(trials=2, mode="digital", mass_scale=1.25)
    return compare_laws(config, ["realisable", "pd", "paper_consistent"], progress=False)


def test_comparison_reports_model_use_bandwidth_and_plant_rho(digital_comparison):
    from pdtilc_pin.app.compare import COLUMNS, comparison_table

    by = {o.label: o for o in digital_comparison.outcomes}
    assert list(by) == [
        "realisable",
        "realisable (gamma = 0)",
        "realisable (feedforward = 0)",
        "pd",
        "paper_consistent",
    ]
    assert (
        by["realisable (gamma = 0)"].rho_plant == [] and by["realisable (feedforward = 0)"].model_use == "in the update"
    )
    real = by["realisable"]
    assert real.model_use == "feedforward" and real.feedback_bandwidth is not None and real.feedback_bandwidth > 0
    np.testing.assert_allclose(real.rho_model, 0.0)
    np.testing.assert_allclose(real.rho_plant, abs(1 - 1 / 1.25), rtol=1e-9)  # γ = 1: |1 − γ/s| = 0.2
    assert by["pd"].rho_model == [] and by["pd"].model_use == "none"
    consistent = by["paper_consistent"]
    assert consistent.model_use == "in the gains" and len(consistent.rho_plant) == 2
    assert np.all(np.array(consistent.rho_plant) > np.array(consistent.rho_model))  # heavier plant: smaller μ
    table = comparison_table(digital_comparison)
    head = table.splitlines()[0]
    assert head.count(" | ") == len(COLUMNS) - 1 and "uses the model" in head and "feedback bandwidth [rad/s]" in head
    row = next(line for line in table.splitlines() if line.startswith("| realisable |"))
    assert "| feedforward |" in row and row.endswith("| 0.0000 | 0.2000 |")
    assert "| — | — |" in next(line for line in table.splitlines() if line.startswith("| pd |"))
    saved = digital_comparison.to_dict()["laws"][0]
    assert {"model_use", "feedback_bandwidth", "rho_model", "rho_plant", "label"} <= set(saved)


def test_the_paper_law_row_is_labelled_with_the_papers_gains(arm):
    from pdtilc_pin.app.report import law_label

    assert law_label("paper", PDTypeILC.paper()) == "paper (paper's gains)"
    assert law_label("paper", PDTypeILC(H1=[1500.0, 800.0], H2=[1500.0, 401.0])) == "paper"
    assert law_label("pd", None) == "pd"


def test_robustness_rows_carry_the_new_columns():
    from pdtilc_pin.app.config import load_config, shipped_configs
    from pdtilc_pin.app.robustness import SCENARIOS, TABLE_HEAD, robustness_table, run_robustness

    config = load_config(shipped_configs()["paper"]).with_overrides(trials=2)
    payload = tuple(s for s in SCENARIOS if s.name == "+ 20 % payload")
    rows = run_robustness(config, laws=("paper", "realisable"), scenarios=payload, ablations=False)
    paper, real = rows
    assert paper.diverged_at_trial == 1 and paper.label == "paper (paper's gains)" and paper.model_use == "none"
    assert real.rho_model == pytest.approx(0.0) and real.rho_plant == pytest.approx(0.5505, abs=5e-4)
    table = robustness_table(rows)
    assert table.splitlines()[0] == TABLE_HEAD
    assert table.splitlines()[-1].endswith("| 0.0000 | 0.5505 |")


def test_theorem_3s_premise_is_measured_both_ways():
    """Trial 1's x0 repeated: S stays near 0 after 0.1 s from trial 2 on; the paper's random x0: it does not."""
    from pdtilc_pin.app.paper import evaluate_claims, identical_x0_run, run_paper_case, surface_after

    random_x0 = run_paper_case(1, trials=3, duration=9.0)
    same = identical_x0_run(random_x0)
    np.testing.assert_array_equal(same.trials[2].x0, random_x0.trials[0].x0)
    rnd, rep = surface_after(random_x0)[1:], surface_after(same)[1:]
    assert rep.max() < rnd.min() / 10
    claims = evaluate_claims(random_x0, None, case1_identical=same)
    premise = next(c for c in claims if "premise, the same initial state" in c.claim)
    assert premise.verdict == "NOT met" and f"{rnd.min():.2g}–{rnd.max():.2g} rad/s" in premise.measured
    assert not any(
        "premise, the same initial state" in c.claim for c in evaluate_claims(random_x0, None, case1_identical=None)
    )


def test_a_law_that_refuses_a_scenario_is_a_refused_row_not_an_abort():
    """gradient linearises no delay: its '+ 1 sample delay' cell says so; the table goes on."""
    from pdtilc_pin.app.config import load_config, shipped_configs
    from pdtilc_pin.app.robustness import SCENARIOS, robustness_table, run_robustness

    config = load_config(shipped_configs()["paper"]).with_overrides(trials=1, duration=1.0, Ts=0.5)
    delay = tuple(s for s in SCENARIOS if s.name == "+ 1 sample delay")
    rows = run_robustness(config, laws=("gradient", "pd"), scenarios=delay, ablations=False)
    assert [(r.law, r.refused) for r in rows] == [("gradient", True), ("pd", False)]
    assert "sensor_delay = 1" in rows[0].note and rows[0].diverged_at_trial is None
    assert "| + 1 sample delay | gradient | in the update |" in robustness_table(rows)
    assert "refused" in robustness_table(rows).splitlines()[2]


def test_compare_with_trials_shorter_than_the_transient_reports_no_peak_instead_of_crashing():
    """A 1.5 s trial with the 2 s transient window: nothing after it, NaN (as TrialMetrics does), no ValueError."""
    from pdtilc_pin.app.compare import compare_laws
    from pdtilc_pin.app.config import parse_config

    doc = {"robot": {"source": "two_link"}, "run": {"trials": 2, "duration": 1.5}, "surface": {"Ts": 0.8}}
    (outcome,) = compare_laws(parse_config(doc), ["pd"], progress=False, ablations=False).outcomes
    assert np.isnan(outcome.peak_torque).all() and np.isnan(outcome.rms_torque).all()
    assert np.isfinite(outcome.linf_error).all()
