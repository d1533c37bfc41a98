"""The ILC core: one trial against a hand-derived solution, learning on the paper's arm, errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pdtilc_pin as p
from pdtilc_pin.sim import TimeGrid, simulate_trial

# A single link turning about the vertical axis: M = I_zz + m·c² is constant, h = 0.
ONE_LINK = """<robot name="one_link">
  <link name="base"/>
  <link name="arm"><inertial><origin xyz="0.4 0 0"/><mass value="2.0"/>
    <inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-10" upper="10" effort="100" velocity="10"/></joint>
</robot>"""
INERTIA = 0.1 + 2.0 * 0.4**2  # [kg·m²]


def _hand_derived(surface, H1, H2, ref, x0, grid, memory, disturbance=lambda t: 0.0):
    """m·q̈ = u + d with u = u_k + H1·S + H2·Ṡ, the loop solved by hand:
    (m − H2)·q̈ = u_k + d + H1·S + H2·(−q̈_d + φ'(e)·ė + α·S0·e^(−α t))."""
    t_grid = grid.times
    e0, ed0 = x0[0] - ref.position(0.0)[0], x0[1] - ref.velocity(0.0)[0]
    s0 = ed0 + surface.phi(e0)

    def rhs(t, y):
        e, ed = y[0] - ref.position(t)[0], y[1] - ref.velocity(t)[0]
        w = s0 * np.exp(-surface.alpha * t)
        s = ed + surface.phi(e)
        s = s - w
        uk = np.interp(t, t_grid, memory)
        qdd = (
            uk + disturbance(t) + H1 * s + H2 * (-ref.acceleration(t)[0] + surface.dphi(e) * ed + surface.alpha * w)
        ) / (INERTIA - H2)
        return [y[1], qdd]

    sol = solve_ivp(
        rhs, (0, grid.duration), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t_grid, max_step=grid.dt
    )
    return sol.y.T


@pytest.mark.parametrize("with_memory", [False, True], ids=["trial1-u0=0", "trial2-memory"])
def test_one_dof_linear_plant_matches_hand_derived_solution(with_memory):
    robot = p.load_robot(ONE_LINK)
    assert robot.mass_matrix([1.3])[0, 0] == pytest.approx(INERTIA, rel=1e-12)
    surface = p.PredefinedTimeSurface(Ts=8.0, lam=0.5, a=1.4, b=1.0, alpha=10.0)
    H1, H2 = 50.0, 20.0
    law = p.PDTypeILC([H1], [H2])
    ref = p.SinusoidReference(amplitude=0.5, omega=2.0)
    grid = TimeGrid(1.0, 1e-3)
    x0 = np.array([1.0, -0.5])
    memory = 3.0 * np.sin(5 * grid.times) if with_memory else np.zeros(len(grid.times))
    trial = simulate_trial(robot, ref, surface, law, x0, memory[:, None], grid, disturbance=lambda t: [0.7])
    expected = _hand_derived(surface, H1, H2, ref, x0, grid, memory, disturbance=lambda t: 0.7)
    np.testing.assert_allclose(trial.q[:, 0], expected[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(trial.v[:, 0], expected[:, 1], rtol=0, atol=1e-8)
    # The applied torque obeys the plant exactly: m·q̈ = u + d.
    np.testing.assert_allclose(INERTIA * trial.qdd[:, 0], trial.u[:, 0] + 0.7, rtol=1e-12, atol=1e-9)
    # And the law: u = u_k + H1·S + H2·Ṡ at every sample.
    np.testing.assert_allclose(
        trial.u[:, 0], memory + H1 * trial.s[:, 0] + H2 * trial.sdot[:, 0], rtol=1e-10, atol=1e-8
    )
    assert trial.s[0, 0] == 0.0


PAPER_SHORT = {"Ts": 8.0, "duration": 20.0}  # the paper's own horizon: the kernel makes it cheap


def _paper_run(seed, disturbance=None, trials=3):
    robot = p.load_robot("two_link")
    return p.run_ilc(
        robot,
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=PAPER_SHORT["Ts"]),
        p.PDTypeILC.paper(),
        trials=trials,
        duration=PAPER_SHORT["duration"],
        seed=seed,
        disturbance=disturbance,
    )


@pytest.fixture(scope="module")
def paper_runs():
    return {seed: (_paper_run(seed), _paper_run(seed, p.paper_disturbance)) for seed in (1, 2)}


@pytest.mark.parametrize("seed", [1, 2])
def test_paper_arm_learns(paper_runs, seed):
    """Ts = 8 s, T = 20 s: two orders of magnitude from trial 1 to trial 3, then below 1e-5 rad."""
    case1, case2 = paper_runs[seed]
    for result in (case1, case2):
        mae = result.mae_after_ts
        assert np.all(mae[2] <= mae[0] / 100), mae  # every joint, two orders of magnitude
        assert np.all(mae[-1] < 1e-5), mae
        assert np.all(result.rho_max < 1.0)
    # The disturbance changes neither the level nor the convergence.
    ratio = case2.mae_after_ts[-1] / case1.mae_after_ts[-1]
    assert np.all((ratio > 0.1) & (ratio < 10)), ratio


def test_predefined_time_bound_after_learning(paper_runs):
    """From trial 2 on the error settles (|e| ≤ 1e-3 rad for good) before Ts."""
    for case1, case2 in paper_runs.values():
        for result in (case1, case2):
            assert np.all(result.settling_time[1:] < result.surface.Ts)
            assert np.all(result.settling_bound < result.surface.Ts)


def test_surface_is_zero_at_start_of_every_trial(paper_runs):
    for case1, _ in paper_runs.values():
        for trial in case1.trials:
            np.testing.assert_array_equal(trial.s[0], 0.0)


def test_memory_is_the_applied_torque(paper_runs):
    """u_{k+1} − u_k = H1·S_{k+1} + H2·Ṡ_{k+1} at every sample (the law, eq. 20)."""
    case1 = paper_runs[1][0]
    law = p.PDTypeILC.paper()
    for prev, trial in zip(case1.trials, case1.trials[1:]):
        increment = trial.s @ law.H1.T + trial.sdot @ law.H2.T
        np.testing.assert_allclose(trial.u - prev.u, increment, rtol=1e-9, atol=1e-7)


def test_explicit_initial_states_are_reproducible(tmp_path):
    robot = p.load_robot("two_link")
    x0 = np.array([[1.0, -2.0, 0.5, 3.0], [-4.0, 4.5, -1.0, 0.0]])
    args = (robot, p.SinusoidReference.paper(), p.PredefinedTimeSurface.paper(Ts=0.5), p.PDTypeILC.paper())
    a = p.run_ilc(*args, trials=2, duration=1.0, initial_states=x0)
    b = p.run_ilc(*args, trials=2, duration=1.0, initial_states=x0)
    for ta, tb in zip(a.trials, b.trials):
        for name in p.Trial.ARRAYS:
            np.testing.assert_array_equal(getattr(ta, name), getattr(tb, name))
    np.testing.assert_array_equal(a.trials[1].x0, x0[1])
    # Saved and loaded: identical arrays, metrics and metadata.
    loaded = p.ILCResult.load(a.save(tmp_path / "run"))
    # to_dict spells NaN as "nan" so that equal metrics compare equal.
    assert [m.to_dict() for m in loaded.metrics] == [m.to_dict() for m in a.metrics]
    assert loaded.meta == a.meta
    for ta, tl in zip(a.trials, loaded.trials):
        for name in p.Trial.ARRAYS:
            np.testing.assert_array_equal(getattr(ta, name), getattr(tl, name))
    doc = (tmp_path / "run" / "metrics.json").read_text()
    assert '"trials"' in doc and '"mae_after_ts"' in doc


def test_seeded_initial_states_follow_the_paper():
    x0 = p.paper_initial_states(10, 2, seed=4)
    expected = (np.random.default_rng(4).random((10, 4)) - 0.5) * 10
    np.testing.assert_array_equal(x0, expected)
    assert np.all(np.abs(x0) <= 5)


def test_user_reference_object_gives_same_result():
    class Mine:
        def position(self, t):
            return np.array([np.sin(3 * t), np.cos(3 * t)])

        def velocity(self, t):
            return np.array([3 * np.cos(3 * t), -3 * np.sin(3 * t)])

        def acceleration(self, t):
            return np.array([-9 * np.sin(3 * t), -9 * np.cos(3 * t)])

    robot = p.load_robot("two_link")
    args = (p.PredefinedTimeSurface.paper(Ts=0.2), p.PDTypeILC.paper())
    a = p.run_ilc(robot, Mine(), *args, trials=1, duration=0.3, seed=3)
    b = p.run_ilc(robot, p.SinusoidReference.paper(), *args, trials=1, duration=0.3, seed=3)
    np.testing.assert_allclose(a.trials[0].q, b.trials[0].q, rtol=0, atol=1e-12)


def test_sinusoid_reference_derivatives():
    ref = p.SinusoidReference(amplitude=[0.3, 1.0], omega=[2.0, 0.5], phase=[0.1, 1.0], offset=[0.2, -1.0])
    h = 1e-6
    for t in np.linspace(0, 5, 11):
        np.testing.assert_allclose(ref.velocity(t), (ref.position(t + h) - ref.position(t - h)) / (2 * h), rtol=1e-7)
        np.testing.assert_allclose(
            ref.acceleration(t), (ref.velocity(t + h) - ref.velocity(t - h)) / (2 * h), rtol=1e-6, atol=1e-8
        )
    qd, vd, ad = ref.sample(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(qd[1], ref.position(1.0))
    paper = p.SinusoidReference.paper()
    np.testing.assert_allclose(paper.position(0.4), [np.sin(1.2), np.cos(1.2)], atol=1e-15)


def test_rho_formula_matches_direct_eigenvalues():
    rng = np.random.default_rng(5)
    law = p.PDTypeILC([[3.0, 0.5], [0.5, 2.0]], [[40.0, 3.0], [3.0, 5.0]])
    for _ in range(50):
        a = rng.normal(size=(2, 2))
        m = a @ a.T + 0.5 * np.eye(2)
        minv = np.linalg.inv(m)
        direct = np.max(np.abs(np.linalg.eigvals(np.linalg.inv(np.eye(2) - minv @ law.H2))))
        assert law.rho(minv) == pytest.approx(direct, rel=1e-9)


def test_weak_h2_raises_the_convergence_warning():
    """H2 = 1.5·M on the one-link plant: μ = 1.5, so ρ = 1/|1 − μ| = 2 (stable, but Theorem 3 fails)."""
    robot = p.load_robot(ONE_LINK)
    law = p.PDTypeILC([1.0], [1.5 * INERTIA])
    with pytest.warns(p.ConvergenceConditionWarning, match=r"trial 1: ρ.* = 2 ≥ 1 at t = 0 s"):
        result = p.run_ilc(
            robot,
            p.SinusoidReference(0.5, 2.0),
            p.PredefinedTimeSurface.paper(Ts=0.1),
            law,
            trials=1,
            duration=0.2,
            seed=0,
        )
    assert result.rho_max[0] == pytest.approx(2.0, rel=1e-9)


def test_paper_gains_satisfy_theorem_3_without_warning():
    robot = p.load_robot("two_link")
    with warnings.catch_warnings():
        warnings.simplefilter("error", p.ConvergenceConditionWarning)
        result = p.run_ilc(
            robot,
            p.SinusoidReference.paper(),
            p.PredefinedTimeSurface.paper(Ts=0.5),
            p.PDTypeILC.paper(),
            trials=1,
            duration=1.0,
            seed=0,
        )
    assert np.all(result.trials[0].rho < 1.0)


def test_divergence_names_trial_and_time_and_keeps_finished_trials():
    robot = p.load_robot("two_link")
    state = {"trial": 1}

    def disturbance(t, q, v):
        # A finite but huge torque: the state leaves the bound within one step (NaN is a DisturbanceError).
        return np.array([1e12 if (state["trial"] == 2 and t > 0.25) else 0.0, 0.0])

    def progress(k, total, result):
        state["trial"] = k + 1

    with pytest.raises(p.DivergenceError, match=r"trial 2 diverged at t = 0\.25") as info:
        p.run_ilc(
            robot,
            p.SinusoidReference.paper(),
            p.PredefinedTimeSurface.paper(Ts=0.2),
            p.PDTypeILC.paper(),
            trials=3,
            duration=0.5,
            seed=0,
            disturbance=disturbance,
            progress=progress,
        )
    err = info.value
    assert err.trial == 2 and err.time == pytest.approx(0.251, abs=1e-9)
    assert len(err.partial) == 1 and np.all(np.isfinite(err.partial.trials[0].q))


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        ({"trials": 0}, p.ParameterError, r"trials must be an integer >= 1, got 0"),
        ({"duration": 8.0}, p.ParameterError, r"Ts = 8\.0 s must be shorter than the trial duration 8\.0 s"),
        ({"duration": 5.0}, p.ParameterError, r"Ts = 8\.0 s must be shorter .* 5\.0 s"),
        ({"dt": -1e-3}, p.ParameterError, r"dt must be > 0 \[s\], got -0\.001"),
        ({"dt": 3e-3, "duration": 10.0}, p.ParameterError, r"whole number of steps"),
        (
            {"initial_states": np.zeros((2, 3))},
            p.ShapeError,
            r"initial_states must have shape \(2, 4\).*got shape \(2, 3\)",
        ),
    ],
)
def test_bad_run_arguments(kwargs, exc, match):
    robot = p.load_robot("two_link")
    base = {"trials": 2, "duration": 10.0, "seed": 0}
    base.update(kwargs)
    with pytest.raises(exc, match=match):
        p.run_ilc(robot, p.SinusoidReference.paper(), p.PredefinedTimeSurface.paper(), p.PDTypeILC.paper(), **base)


@pytest.mark.parametrize(
    "H1, H2, exc, match",
    [
        (
            [[1.0, 2.0, 3.0]],
            [1.0, 1.0],
            p.ShapeError,
            r"H1 must be a vector \(diagonal\) or a square n×n matrix, got shape \(1, 3\)",
        ),
        ([1.0, 1.0], [1.0, 1.0, 1.0], p.ShapeError, r"H1 \(2, 2\) and H2 \(3, 3\)"),
        ([[1.0, 2.0], [0.0, 1.0]], [1.0, 1.0], p.ParameterError, r"H1 must be symmetric"),
        (
            [1.0, -1.0],
            [1.0, 1.0],
            p.ParameterError,
            r"H1 must be positive definite; its smallest eigenvalue is -1",
        ),
        ([1.0, 1.0], [0.0, 1.0], p.ParameterError, r"H2 must be positive definite"),
    ],
)
def test_bad_gains(H1, H2, exc, match):
    with pytest.raises(exc, match=match):
        p.PDTypeILC(H1, H2)


def test_gains_sized_for_another_robot():
    robot = p.load_robot("two_link")
    with pytest.raises(p.ShapeError, match="sized for 3 joints; robot 'two_link' has 2"):
        p.run_ilc(
            robot,
            p.SinusoidReference.paper(),
            p.PredefinedTimeSurface.paper(),
            p.PDTypeILC([1, 1, 1], [1, 1, 1]),
            trials=1,
            duration=10.0,
        )


def test_reference_of_wrong_size():
    robot = p.load_robot("two_link")
    with pytest.raises(p.ShapeError, match=r"robot has 2 joints, so \(2,\) is expected"):
        p.run_ilc(
            robot,
            p.SinusoidReference(amplitude=[1, 1, 1], omega=1.0),
            p.PredefinedTimeSurface.paper(Ts=0.1),
            p.PDTypeILC.paper(),
            trials=1,
            duration=0.2,
        )


def test_load_refuses_non_result_folder(tmp_path):
    with pytest.raises(p.ResultFormatError, match="metrics.json is missing"):
        p.ILCResult.load(tmp_path)
