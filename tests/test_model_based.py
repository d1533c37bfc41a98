"""Model-based ILC: the trial's linearisation, the lifted operators, the gradient and norm-optimal laws."""

from __future__ import annotations

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin import kernel
from pdtilc_pin.laws import GradientILC, LawContext, NormOptimalILC, law_from_params
from pdtilc_pin.laws.base import TrialModel
from pdtilc_pin.learning import run_setup, trial_model
from pdtilc_pin.linearise import LiftedSystem, Linearisation, linearise_digital, linearise_ideal
from pdtilc_pin.references import sample_reference
from pdtilc_pin.references.sinusoid import default_reference
from pdtilc_pin.sim import DigitalSettings, TimeGrid, TrialSetup, simulate_trial
from pdtilc_pin.sim.plant import PinocchioPlant, plant_robot

SURFACE = p.PredefinedTimeSurface.paper(Ts=2.0)


def _arm(name: str) -> tuple[p.Robot, object]:
    robot = p.load_robot(name)
    if name == "two_link":
        return robot, p.SinusoidReference.paper()
    return robot, default_reference(robot)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def _pd(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return np.diag(rng.uniform(5.0, 20.0, n)), np.diag(rng.uniform(1.0, 5.0, n))


ENGINES = ["python"] + (["compiled"] if kernel.kernel_status() == "compiled" else [])
"""The linearisation's numpy reference, and the compiled kernel's when it is built."""


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", ["two_link", "ur5"])
def test_ideal_linearisation_matches_finite_differences_of_the_simulated_trial(name, engine):
    """A_i, B_i, B'_i against central differences of the numpy engine's trial (RK4, memory interpolated)."""
    robot, ref = _arm(name)
    n, dt, steps = robot.nv, 1e-3, 3
    rng = np.random.default_rng(7)
    Kp, Kd = _pd(n, rng)
    law = GradientILC(Kp, Kd, np.eye(n))
    grid = TimeGrid(steps * dt, dt)
    qd, _, _ = sample_reference(ref, grid.times, n)
    x0 = np.concatenate([qd[0] + rng.normal(0.0, 0.1, n), rng.normal(0.0, 0.5, n)])
    mem = rng.normal(0.0, 2.0, (steps + 1, n))
    run = lambda x, m: simulate_trial(robot, ref, SURFACE, law, x, m, grid, engine="python")  # noqa: E731
    trial = run(x0, mem)
    qh, vh, _ = sample_reference(ref, grid.half_times, n)
    lin = linearise_ideal(robot, trial.q, trial.v, mem, qh, vh, -Kp, -Kd, dt, engine=engine)

    def state(x: np.ndarray, m: np.ndarray) -> np.ndarray:
        """x_2 of the simulated trial: two steps, so the time index and the replayed state both matter."""
        t = run(x, m)
        return np.concatenate([t.q[2], t.v[2]])

    h = 1e-6
    # ∂x_2/∂x_0 = A_1·A_0 and ∂x_2/∂u_2 = B'_1 (u_2 enters only the step 1 → 2).
    J = np.column_stack([(state(x0 + h * c, mem) - state(x0 - h * c, mem)) / (2 * h) for c in np.eye(2 * n)])
    assert _rel(lin.A[1] @ lin.A[0], J) < 1e-6
    hu = 1e-4
    for row, expected in ((2, lin.B1[1]), (0, lin.A[1] @ lin.B[0])):
        cols = []
        for c in np.eye(n):
            dm = np.zeros_like(mem)
            dm[row] = hu * c
            cols.append((state(x0, mem + dm) - state(x0, mem - dm)) / (2 * hu))
        assert _rel(expected, np.column_stack(cols)) < 1e-6
    # ∂x_2/∂u_1 = B_1 + A_1·B'_0 (u_1 enters both steps).
    cols = []
    for c in np.eye(n):
        dm = np.zeros_like(mem)
        dm[1] = hu * c
        cols.append((state(x0, mem + dm) - state(x0, mem - dm)) / (2 * hu))
    assert _rel(lin.B[1] + lin.A[1] @ lin.B1[0], np.column_stack(cols)) < 1e-6


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", ["two_link", "ur5"])
def test_digital_linearisation_matches_finite_differences_of_the_plant_step(name, engine):
    """One control period: τ = u + Gp·e + Gd·ė held, the Pinocchio plant's RK4 substeps."""
    robot, ref = _arm(name)
    n, tc, sub = robot.nv, 1e-3, 2
    rng = np.random.default_rng(11)
    Kp, Kd = _pd(n, rng)
    qd, vd, _ = sample_reference(ref, np.array([0.0]), n)
    advance = PinocchioPlant(robot).start_trial(tc, sub)
    d = np.zeros((2 * sub + 1, n))
    for _ in range(3):  # seeded random states
        x = np.concatenate([qd[0] + rng.normal(0.0, 0.3, n), rng.normal(0.0, 1.0, n)])
        u = rng.normal(0.0, 3.0, n)

        def step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
            tau = u - Kp @ (x[:n] - qd[0]) - Kd @ (x[n:] - vd[0])
            return np.concatenate(advance(x[:n].copy(), x[n:].copy(), tau, d))

        tau = u - Kp @ (x[:n] - qd[0]) - Kd @ (x[n:] - vd[0])
        lin = linearise_digital(
            robot, np.array([x[:n]] * 2), np.array([x[n:]] * 2), np.array([tau] * 2), -Kp, -Kd, tc, sub, engine=engine
        )
        h, hu = 1e-6, 1e-4
        A = np.column_stack([(step(x + h * c, u) - step(x - h * c, u)) / (2 * h) for c in np.eye(2 * n)])
        B = np.column_stack([(step(x, u + hu * c) - step(x, u - hu * c)) / (2 * hu) for c in np.eye(n)])
        assert lin.B1 is None
        assert _rel(lin.A[0], A) < 1e-6 and _rel(lin.B[0], B) < 1e-6


@pytest.mark.skipif(kernel.kernel_status() != "compiled", reason="needs the compiled kernel")
@pytest.mark.parametrize("name", ["two_link", "panda"])
def test_the_compiled_linearisation_and_passes_equal_the_numpy_reference(name):
    """_kernel/linearise.cpp against linearise.py on seeded random samples (full gains, a disturbance): 1e-10."""
    robot = p.load_robot(name)
    n, N, sub = robot.nv, 40, 2
    rng = np.random.default_rng(5)
    q, v, u = rng.normal(0.0, 0.5, (N + 1, n)), rng.normal(0.0, 1.0, (N + 1, n)), rng.normal(0.0, 3.0, (N + 1, n))
    Gp, Gd = -rng.uniform(5.0, 20.0, (n, n)), -rng.uniform(1.0, 5.0, (n, n))
    ref = linearise_digital(robot, q, v, u, Gp, Gd, 1e-3, sub, rng.normal(0.0, 0.1, (2 * N * sub + 1, n)))
    args = (robot, q, v, u, Gp, Gd, 1e-3, sub, rng.normal(0.0, 0.1, (2 * N * sub + 1, n)))
    pairs = [(linearise_digital(*args, engine="python"), linearise_digital(*args, engine="compiled"))]
    half = (rng.normal(0.0, 0.5, (2 * N + 1, n)), rng.normal(0.0, 1.0, (2 * N + 1, n)))
    args_i = (robot, q, v, u, *half, Gp, Gd, 1e-3, rng.normal(0.0, 0.1, (2 * N + 1, n)))
    pairs.append((linearise_ideal(*args_i, engine="python"), linearise_ideal(*args_i, engine="compiled")))
    assert ref.A.shape == (N, 2 * n, 2 * n)
    for want, got in pairs:
        assert _rel(got.A, want.A) < 1e-10 and _rel(got.B, want.B) < 1e-10
        if want.B1 is not None:
            assert got.B1 is not None and _rel(got.B1, want.B1) < 1e-10
        for velocities in (False, True):
            system = LiftedSystem.of(got, velocities=velocities)
            du = rng.normal(size=(system.samples, n))
            lam = rng.normal(size=(system.samples, system.outputs))
            assert _rel(system.forward(du), system.forward_numpy(du)) < 1e-10
            assert _rel(system.adjoint(lam), system.adjoint_numpy(lam)) < 1e-10
    with pytest.raises(p.ParameterError, match="linearisation engine must be one of"):
        linearise_digital(*args, engine="fortran")


def _dense(lin: Linearisation, p_out: int) -> np.ndarray:
    """G (samples·p × samples·n) built column by column from A_i, B_i, B'_i (independent of LiftedSystem)."""
    n, N = lin.n, lin.steps
    G = np.zeros(((N + 1) * p_out, (N + 1) * n))
    for col in range((N + 1) * n):
        j, k = divmod(col, n)
        x = np.zeros(2 * n)
        for i in range(N):
            x = lin.A[i] @ x
            if i == j:
                x = x + lin.B[i][:, k]
            if lin.B1 is not None and i + 1 == j:
                x = x + lin.B1[i][:, k]
            G[(i + 1) * p_out : (i + 2) * p_out, col] = x[:p_out]
    return G


@pytest.mark.parametrize("mode", ["ideal", "digital"])
@pytest.mark.parametrize("velocities", [False, True])
def test_riccati_update_equals_the_dense_lifted_solution(mode, velocities):
    """A URDF arm linearised about rest (small motions), 40 samples: the sweep equals the dense solve to 1e-8."""
    robot = p.load_robot("two_link")
    n, N, dt = robot.nv, 40, 1e-3
    rng = np.random.default_rng(5)
    Kp, Kd = _pd(n, rng)
    q = np.zeros((N + 1, n)) + 1e-3 * rng.normal(size=(N + 1, n))
    v = 1e-3 * rng.normal(size=(N + 1, n))
    tau = np.array([robot.inverse_dynamics(q[0], np.zeros(n), np.zeros(n))] * (N + 1))
    if mode == "ideal":
        ref = np.zeros((2 * N + 1, n))
        lin = linearise_ideal(robot, q, v, tau, ref, ref, -Kp, -Kd, dt)
    else:
        lin = linearise_digital(robot, q, v, tau, -Kp, -Kd, dt, 2)
    system = LiftedSystem.of(lin, velocities=velocities)
    p_out = system.outputs
    G = _dense(lin, p_out)
    du, lam = rng.normal(size=(N + 1, n)), rng.normal(size=(N + 1, p_out))
    np.testing.assert_allclose(system.forward(du).ravel(), G @ du.ravel(), rtol=0, atol=1e-12 * np.abs(G).max())
    np.testing.assert_allclose(system.adjoint(lam).ravel(), G.T @ lam.ravel(), rtol=0, atol=1e-12 * np.abs(G).max())
    Q = np.diag(rng.uniform(1.0, 2.0, p_out))
    R = np.diag(rng.uniform(1.0, 2.0, n)) * 1e-12  # small: G ~ dt²/M, so Q·GᵀG and R are comparable
    S = np.diag(rng.uniform(0.0, 1.0, n)) * 1e-13
    e, u = rng.normal(size=(N + 1, p_out)), rng.normal(size=(N + 1, n))
    keep = slice(0, (N + 1) * n if mode == "ideal" else N * n)  # digital: u_N acts on nothing
    Gk = G[:, keep]
    Qb, Rb, Sb = (np.kron(np.eye(N + 1), W) for W in (Q, R, S))
    Rb, Sb = Rb[keep, keep], Sb[keep, keep]
    dense = -np.linalg.solve(Gk.T @ Qb @ Gk + Rb + Sb, Gk.T @ Qb @ e.ravel() + Sb @ u.ravel()[keep])
    sweep = system.norm_optimal(e, u, Q, R, S).ravel()
    assert _rel(sweep[keep], dense) < 1e-8
    assert np.all(sweep[keep.stop :] == 0.0)
    # the kernel's sweep (when built) is the numpy reference's algebra, in another rounding: with R ~ 1e-12 the
    # problem is ill-conditioned, so to the dense tolerance (measured 4.9e-10), sample weights included
    weight = (np.arange(N + 1) >= (N + 1) // 3).astype(float)
    ref_sweep = system.norm_optimal_numpy(e, u, Q, R, S, weight)
    assert _rel(system.norm_optimal(e, u, Q, R, S, weight).ravel(), ref_sweep.ravel()) < 1e-8


def _paper_law(name: str, x0: np.ndarray, **params: object):
    robot, ref = _arm("two_link")
    qd = ref.sample(np.linspace(0.0, 10.0, 200))[0]
    return robot, ref, law_from_params(name, params, LawContext(robot, np.vstack([qd, x0[:, :2]])))


@pytest.mark.parametrize("name", ["norm_optimal", "gradient"])
def test_error_decreases_monotonically_on_the_paper_arm(name):
    """Ideal mode, the same initial state every trial (the paper's seed 3): ‖e‖ falls trial after trial."""
    trials = 4
    x0 = np.tile(p.paper_initial_states(1, 2, seed=3), (trials, 1))
    robot, ref, law = _paper_law(name, x0)
    result = p.run_ilc(robot, ref, SURFACE, law, trials=trials, duration=3.0, initial_states=x0)
    norms = np.array([np.linalg.norm(t.e) for t in result.trials])
    assert np.all(np.diff(norms) < 0), norms
    after = result.mae_after_ts.max(axis=1)
    assert after[-1] < after[0] / 5, after  # both laws minimise ‖e‖ over the whole trial, not after Ts
    if name == "norm_optimal":
        assert np.all(np.diff(after) < 0) and after[-1] < after[0] / 100, after  # measured ≈ 1/600


def test_digital_mode_learns_through_the_controller_binding():
    """Digital mode on a plant with 20 % more mass: norm-optimal cuts the error after Ts tenfold in 2 updates."""
    trials = 3
    x0 = np.tile(np.array([0.1, -0.1, 0.0, 0.0]), (trials, 1))
    robot, ref, law = _paper_law("norm_optimal", x0)
    setup = TrialSetup.build(
        robot, ref, SURFACE, duration=3.0, digital=DigitalSettings(), plant=plant_robot(robot, mass_scale=1.2)
    )
    result = run_setup(setup, law, trials=trials, initial_states=x0)
    assert law.trial_model is not None and law.trial_model.mode == "digital"
    after = result.mae_after_ts.max(axis=1)
    assert after[-1] < after[0] / 10, after


def test_non_positive_weights_name_the_key():
    n = 2
    with pytest.raises(p.ParameterError, match=r"gain r_weight must be positive definite"):
        NormOptimalILC(np.eye(n), np.eye(n), np.eye(n), [-1.0, 1.0])
    with pytest.raises(p.ParameterError, match=r"gain q_weight must be positive definite"):
        GradientILC(np.eye(n), np.eye(n), [0.0, 1.0])
    x0 = np.zeros((1, 4))
    for name, key in (("norm_optimal", "q_weight"), ("norm_optimal", "r_weight"), ("gradient", "q_weight")):
        with pytest.raises(p.ConfigError, match=rf"law\.{key} must be positive definite"):
            _paper_law(name, x0, **{key: [1.0, 0.0]})
    with pytest.raises(p.ConfigError, match=r"law\.bandwidth must be > 0"):
        _paper_law("norm_optimal", x0, bandwidth=0.0)
    with pytest.raises(p.ParameterError, match=r"gradient step must be a number in \(0, 2\)"):
        GradientILC(np.eye(n), np.eye(n), np.eye(n), step=2.0)


def test_an_unbound_law_says_how_to_bind_it():
    x0 = np.zeros((1, 4))
    robot, ref, law = _paper_law("norm_optimal", x0)
    grid = TimeGrid(0.01, 1e-3)
    trial = simulate_trial(robot, ref, SURFACE, law, x0[0], None, grid)
    with pytest.raises(p.ParameterError, match=r"needs its TrialModel: .* law.bind"):
        law.next_memory(np.zeros((11, 2)), trial)
    law.bind(trial_model(TrialSetup(robot, ref, SURFACE, grid)))
    assert law.next_memory(np.zeros((11, 2)), trial).shape == (11, 2)
    with pytest.raises(p.ShapeError, match=r"on the half-step grid"):
        TrialModel(robot, grid, np.zeros((3, 2)), np.zeros((3, 2)))


class _CorruptingNormOptimal(NormOptimalILC):
    """Turns sample 7 of every finished trial non-finite before learning from it."""

    def update(self, memory, trial):
        trial.q[7, 0] = np.nan
        return super().update(memory, trial)


def test_a_non_finite_linearisation_names_the_trial_and_sample_and_keeps_the_trials():
    x0 = np.zeros((3, 4))
    robot, ref, base = _paper_law("norm_optimal", x0)
    law = _CorruptingNormOptimal(base.Kp, base.Kd, base.q_weight, base.r_weight)
    with pytest.raises(p.LinearisationError, match=r"trial 1: the linearisation turned non-finite at sample 7") as info:
        p.run_ilc(robot, ref, SURFACE, law, trials=3, duration=2.5, initial_states=x0)
    assert (info.value.trial, info.value.sample) == (1, 7)
    assert len(info.value.partial.trials) == 1


def test_both_laws_state_how_they_use_the_model():
    x0 = np.zeros((1, 4))
    for name in ("gradient", "norm_optimal"):
        robot, ref, law = _paper_law(name, x0)
        qd = ref.sample(np.linspace(0.0, 10.0, 200))[0]
        masses = np.stack([robot.mass_matrix(q) for q in np.vstack([qd, x0[:, :2]])])
        # The shared budget's PD: its velocity rate max eig(M⁻¹·Kd) over the run is the budget's ω_b = 0.3/Tc.
        rate = float(np.max(np.linalg.eigvals(np.linalg.solve(masses, law.Kd)).real))
        assert law.model_use == "update" and law.feedback_bandwidth == pytest.approx(rate, rel=1e-12)
        assert rate == pytest.approx(300.0, rel=1e-9)
        assert law.needs_linearisation and law.form().n == 2


def test_a_controller_binds_an_unbound_law_for_a_real_robot_loop():
    """The user's loop (Controller.step / end_trial) learns with the controller's own model, digital mode."""
    x0 = np.zeros((1, 4))
    robot, ref, law = _paper_law("norm_optimal", x0, q_filter=20.0)
    ctrl = p.Controller(robot, ref, SURFACE, law, period=1e-3, duration=0.05)
    assert law.trial_model is not None and law.trial_model.mode == "digital" and law.trial_model.substeps == 2
    advance = PinocchioPlant(robot).start_trial(1e-3, 2)
    q, v = np.array([0.1, -0.1]), np.zeros(2)
    ctrl.start_trial()
    for i in range(ctrl.samples):
        tau = ctrl.step(i * ctrl.period, q, v)
        q, v = advance(q, v, tau, np.zeros((5, 2)))
    ctrl.end_trial()
    assert np.all(np.isfinite(ctrl.memory)) and np.any(ctrl.memory != 0.0)


def test_a_horizon_the_memory_estimate_refuses_is_refused_before_any_trial(monkeypatch):
    monkeypatch.setenv("PDTILC_MEMORY_LIMIT_GB", "0.001")
    x0 = np.zeros((1, 4))
    robot, ref, law = _paper_law("norm_optimal", x0)
    setup = TrialSetup.build(robot, ref, SURFACE, duration=3.0)
    with pytest.raises(
        p.MemoryLimitError, match=r"law 'norm_optimal' needs about [\d.e-]+ GiB for one update \(3001 samples"
    ):
        law.bind(trial_model(setup))
    assert law.trial_model is None


@pytest.mark.parametrize("engine", ENGINES)
def test_surface_feedback_and_saturation_in_the_digital_linearisation_match_finite_differences(engine):
    """u = u_k − K_s·S, S = ė + φ(e) − w (Gp_i = −K_s·diag(φ'(e_i)) per sample), clipped: one period against FD."""
    robot, ref = _arm("two_link")
    n, tc, sub = robot.nv, 1e-3, 2
    rng = np.random.default_rng(13)
    Ks = np.diag(rng.uniform(5.0, 20.0, n))
    surface = SURFACE.at_step(tc)
    qd, vd, _ = sample_reference(ref, np.array([0.0]), n)
    advance = PinocchioPlant(robot).start_trial(tc, sub)
    d = np.zeros((2 * sub + 1, n))
    w = rng.normal(0.0, 0.2, n)  # S0·exp(−α·t): fixed by the initial state, not moved by δu
    limit = np.array([np.inf, 4.0])
    for _ in range(3):
        x = np.concatenate([qd[0] + rng.uniform(0.05, 0.3, n) * rng.choice([-1, 1], n), rng.normal(0.0, 1.0, n)])
        u = rng.normal(0.0, 3.0, n) + np.array([0.0, 40.0])  # joint 2 saturates

        def command(x: np.ndarray, u: np.ndarray) -> np.ndarray:
            S = (x[n:] - vd[0]) + surface.phi(x[:n] - qd[0]) - w
            return u - Ks @ S

        def step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
            tau = np.clip(command(x, u), -limit, limit)
            return np.concatenate(advance(x[:n].copy(), x[n:].copy(), tau, d))

        raw = command(x, u)
        tau = np.clip(raw, -limit, limit)
        assert abs(raw[1]) > limit[1]
        gp = -Ks * surface.dphi(x[:n] - qd[0])[None, :]
        lin = linearise_digital(
            robot,
            np.array([x[:n]] * 2),
            np.array([x[n:]] * 2),
            np.array([tau] * 2),
            np.array([gp] * 2),
            -Ks,
            tc,
            sub,
            saturated=np.array([raw != tau] * 2),
            engine=engine,
        )
        h, hu = 1e-7, 1e-4
        A = np.column_stack([(step(x + h * c, u) - step(x - h * c, u)) / (2 * h) for c in np.eye(2 * n)])
        B = np.column_stack([(step(x, u + hu * c) - step(x, u - hu * c)) / (2 * hu) for c in np.eye(n)])
        assert np.all(lin.B[0][:, 1] == 0.0) and np.all(B[:, 1] == 0.0)  # the clipped input moves nothing
        assert _rel(lin.A[0], A) < 1e-6 and _rel(lin.B[0], B) < 1e-6


def test_the_memory_stays_where_the_error_is_not_learned_from():
    """weight_from = 1 s: Δu = 0 before it (the inputs there are frozen), and the memory learns after it."""
    x0 = np.array([[0.1, -0.1, 0.0, 0.0]])
    for name in ("norm_optimal", "gradient"):
        robot, ref, law = _paper_law(name, x0, weight_from=1.0)
        setup = TrialSetup.build(robot, ref, SURFACE, duration=2.5, digital=DigitalSettings())
        law.bind(trial_model(setup))
        trial = run_setup(setup, law, trials=1, initial_states=x0).trials[0]
        memory = law.next_memory(np.zeros_like(trial.u), trial)
        before = trial.t < 1.0 - 1e-12
        assert np.all(memory[before] == 0.0) and np.any(memory[~before] != 0.0), name


def test_surface_feedback_is_digital_only_and_replaces_the_pd():
    x0 = np.zeros((1, 4))
    robot, ref, law = _paper_law("norm_optimal", x0, surface_feedback=1)
    assert law.Ks is not None and law.form().uses_surface and not np.any(law.form().Gp)
    law.bind(trial_model(TrialSetup(robot, ref, SURFACE, TimeGrid(0.01, 1e-3))))
    trial = simulate_trial(robot, ref, SURFACE, law, x0[0], None, TimeGrid(0.01, 1e-3))
    with pytest.raises(p.ParameterError, match=r"surface_feedback linearises the digital loop only"):
        law.next_memory(np.zeros((11, 2)), trial)
    with pytest.raises(p.ConfigError, match=r"law\.surface_feedback replaces the PD"):
        _paper_law("gradient", x0, surface_feedback=1, omega=5.0)
