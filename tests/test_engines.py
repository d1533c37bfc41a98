"""The compiled kernel computes the same trials as the Python reference implementation."""

from __future__ import annotations

import os

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin import kernel
from pdtilc_pin.laws import LAWS, LawContext, law_from_params
from pdtilc_pin.sim import TimeGrid, simulate_trial


def _short_paper_run(**kwargs):
    """One 0.2 s trial of the paper's arm and law (Ts = 0.1 s), with run_ilc keyword overrides."""
    return p.run_ilc(
        p.load_robot("two_link"),
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=0.1),
        p.PDTypeILC.paper(),
        **{"trials": 1, "duration": 0.2, "seed": 0, **kwargs},
    )


requires_kernel = pytest.mark.skipif(kernel.kernel_status() != "compiled", reason=kernel.kernel_status())


def _gains_for(robot: p.Robot) -> p.PDTypeILC:
    # H2 = 10·max eigenvalue of M along a few configurations: ρ < 1 comfortably.
    top = max(np.linalg.eigvalsh(robot.mass_matrix(robot.neutral() + 0.1 * k)).max() for k in range(3))
    return p.PDTypeILC(np.full(robot.nv, 20.0 * top), np.full(robot.nv, 10.0 * top))


@requires_kernel
# kinova (4.4 kg, H2 = 10·max eig M) drifted apart to ~1e-6 relative in q̈ while φ' was frozen only
# below 1e-9 rad; with ε tied to dt (docs/numerics.md) it agrees like the others.
@pytest.mark.parametrize("name", ["two_link", "ur5", "panda", "kinova"])
def test_compiled_matches_python(name):
    robot = p.load_robot(name)
    n = robot.nv
    law = p.PDTypeILC.paper() if name == "two_link" else _gains_for(robot)
    ref = p.SinusoidReference(amplitude=np.full(n, 0.3), omega=np.linspace(1.0, 2.0, n), offset=0.1)
    surface = p.PredefinedTimeSurface(Ts=0.2, alpha=50.0)
    grid = TimeGrid(0.3, 1e-3)
    rng = np.random.default_rng(8)
    disturbance = (lambda t: np.sin(t) * np.ones(n)) if name != "two_link" else p.paper_disturbance
    mem_c = mem_p = None
    for _ in range(2):
        x0 = np.concatenate([rng.uniform(-0.5, 0.5, n), rng.uniform(-1, 1, n)])
        tc = simulate_trial(robot, ref, surface, law, x0, mem_c, grid, disturbance=disturbance, engine="compiled")
        tp = simulate_trial(robot, ref, surface, law, x0, mem_p, grid, disturbance=disturbance, engine="python")
        for field in p.Trial.ARRAYS:
            a, b = getattr(tc, field), getattr(tp, field)
            scale = max(1.0, float(np.abs(b).max()))
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale, err_msg=field)
        assert np.all(tc.s[0] == 0.0) and np.all(tp.s[0] == 0.0)
        mem_c, mem_p = tc.u, tp.u


@requires_kernel
def test_compiled_divergence_is_reported():
    with pytest.raises(p.DivergenceError, match=r"trial 1 diverged at t = "):
        _short_paper_run(initial_states=[[0, 0, 0, 2e4]], seed=None, engine="compiled")


def test_compiled_refuses_state_disturbance():
    with pytest.raises(p.ParameterError, match=r"engine='compiled' cannot run this trial: .*d\(t, q, v\)"):
        _short_paper_run(disturbance=lambda t, q, v: 0 * q, engine="compiled")


def test_unknown_engine():
    with pytest.raises(p.ParameterError, match=r"engine must be one of \('auto', 'compiled', 'python'\), got 'gpu'"):
        _short_paper_run(engine="gpu")


def test_model_arrays_rebuild_the_same_dynamics():
    """The joint-by-joint description carries every inertia and placement (checked in Python)."""
    robot = p.load_robot("panda")
    arrays = kernel.model_arrays(robot.model)
    assert arrays["njoints"] == robot.model.njoints
    masses = arrays["inertias"][1:, 0]
    np.testing.assert_allclose(masses.sum(), robot.total_mass, rtol=1e-12)


@requires_kernel
def test_paper_case_engines_agree():
    """Case 2 with the paper's parameters (T = 10 s, two trials): agreement to 1e-9 relative."""
    x0 = p.paper_initial_states(2, 2, seed=0)
    runs = [
        p.run_ilc(
            p.load_robot("two_link"),
            p.SinusoidReference.paper(),
            p.PredefinedTimeSurface.paper(),
            p.PDTypeILC.paper(),
            trials=2,
            duration=10.0,
            initial_states=x0,
            disturbance=p.paper_disturbance,
            engine=engine,
        )
        for engine in ("compiled", "python")
    ]
    for tc, tp in zip(runs[0].trials, runs[1].trials):
        for field in ("q", "v", "u", "e", "s"):
            a, b = getattr(tc, field), getattr(tp, field)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, float(np.abs(b).max())), err_msg=field)
    np.testing.assert_allclose(runs[0].mae_after_ts, runs[1].mae_after_ts, rtol=1e-6)


def test_auto_falls_back_to_numpy_without_kernel(monkeypatch):
    """With no compiled kernel, engine='auto' warns once and gives the same trial."""
    expected = _short_paper_run(engine="python")
    monkeypatch.delenv("PDTILC_REQUIRE_KERNEL", raising=False)  # CI requires the kernel; this test is about its absence
    monkeypatch.setattr(kernel, "_load", lambda: (None, "the compiled kernel was not built at install time"))
    kernel._warn_once.cache_clear()
    with pytest.warns(p.PdtilcWarning, match="not built at install time; using the pure Python simulator"):
        result = _short_paper_run(engine="auto")
    np.testing.assert_array_equal(result.trials[0].u, expected.trials[0].u)
    with pytest.raises(p.ParameterError, match="engine='compiled' cannot run this trial: the compiled kernel was not"):
        _short_paper_run(engine="compiled")
    kernel._warn_once.cache_clear()


def test_a_required_kernel_is_present():
    """CI sets PDTILC_REQUIRE_KERNEL: there the kernel must have been built and must load."""
    if not os.environ.get("PDTILC_REQUIRE_KERNEL"):
        pytest.skip("PDTILC_REQUIRE_KERNEL is not set (CI sets it)")
    assert kernel.kernel_status() == "compiled"


def test_a_required_but_missing_kernel_is_an_error(monkeypatch):
    monkeypatch.setattr(kernel, "_load", lambda: (None, "the compiled kernel was not built at install time"))
    monkeypatch.setenv("PDTILC_REQUIRE_KERNEL", "1")
    with pytest.raises(p.KernelUnavailableError, match="PDTILC_REQUIRE_KERNEL is set but the compiled kernel was not"):
        _short_paper_run(engine="auto")


def test_kernel_arguments_are_shape_checked():
    if kernel.kernel_status() != "compiled":
        pytest.skip(kernel.kernel_status())
    robot = p.load_robot("two_link")
    compiled = kernel.build_kernel(kernel.load_kernel(), robot.model)
    with pytest.raises(ValueError, match=r"kernel argument q must have shape \(2\), got \(3\)"):
        compiled.bare_calls(np.zeros(3), np.zeros(2), 1)


def _default_run(arm: str, engine: str, **surface: float) -> p.ILCResult:
    """`pdtilc run` defaults for this arm, shortened to 2 trials of 3 s (Ts = 1.2 s)."""
    from pdtilc_pin.app.config import parse_config
    from pdtilc_pin.app.experiment import run_experiment

    doc = {"robot": {"source": arm}, "run": {"trials": 2, "duration": 3.0, "engine": engine}, "surface": surface}
    return run_experiment(parse_config(doc), progress=False)[1]


@requires_kernel
@pytest.mark.parametrize("arm", ["ur5", "panda", "kinova"])
def test_engines_agree_past_ts_with_the_default_regularisation(arm):
    """Past Ts, where |e| reaches 1e-8 rad, the engines still agree: 1e-6 rad in q, 1e-3 N·m in u.

    With φ' frozen only below 1e-9 rad the step meets φ'·dt ≫ 1 there and rounding grows into
    N·m (docs/numerics.md); the step-tied ε keeps the loop contracting.
    """
    compiled, numpy_ = (_default_run(arm, engine) for engine in ("compiled", "python"))
    for tc, tp in zip(compiled.trials, numpy_.trials):
        assert tc.t[-1] > compiled.surface.Ts
        np.testing.assert_allclose(tc.q, tp.q, rtol=0, atol=1e-6, err_msg="q")
        np.testing.assert_allclose(tc.u, tp.u, rtol=0, atol=1e-3, err_msg="u")
        assert np.all(tc.s[0] == 0.0) and np.all(tp.s[0] == 0.0)


def _capture(monkeypatch, name: str) -> list:
    """Every KernelRun that kernel.<name> returns during the test, as (calls, arrays) before the caller pops any."""
    runs: list = []
    real = getattr(kernel, name)

    def spy(*args, **kwargs):
        run = real(*args, **kwargs)
        runs.append((run.calls, dict(run.arrays)))
        return run

    monkeypatch.setattr(kernel, name, spy)
    return runs


@requires_kernel
@pytest.mark.parametrize("name", list(LAWS))
def test_the_kernel_forms_m_only_where_rho_needs_it(name, monkeypatch):
    """One ABA per RK4 stage, one RNEA more for a model-based law, crba + eig(M⁻¹·R) only at the samples of a
    law whose ρ is a function of μ; the others return μ empty (no ρ) or NaN (ρ independent of μ), and their
    ρ is the numpy engine's."""
    robot = p.load_robot("ur5")
    n = robot.nv
    ref = p.SinusoidReference(amplitude=np.full(n, 0.3), omega=np.linspace(1.0, 2.0, n), offset=0.1)
    x0 = np.concatenate([np.full(n, 0.2), np.full(n, -0.3)])
    law = law_from_params(name, {}, LawContext(robot, np.vstack([ref.position(0.0), x0[:n]])))
    grid = TimeGrid(0.05, 1e-3)
    surface = p.PredefinedTimeSurface(Ts=0.2, alpha=50.0, eps=1e-4)
    runs = _capture(monkeypatch, "run_ideal")
    tc = simulate_trial(robot, ref, surface, law, x0, None, grid, engine="compiled")
    tp = simulate_trial(robot, ref, surface, law, x0, None, grid, engine="python")
    ((calls, arrays),) = runs
    form, R, samples = law.form(), law.rho_matrix(), grid.steps + 1
    measured = R is not None and law.rho_uses_mass
    stages = 4 * grid.steps + 1
    k = np.asarray(form.K, dtype=float)
    by_aba = not np.any(k - np.diag(np.diag(k)))  # a full q̈ gain K: (M − K)·q̈ = τ − h by crba + LU per stage
    assert calls["aba"] == (stages if by_aba else 0)
    assert calls["rnea"] == (stages if form.model else 0)
    assert calls["crba"] == (0 if by_aba else stages) + (samples if measured else 0)
    assert calls["eig"] == (samples if measured else 0)
    mu = arrays["mu"]
    if R is None:
        assert mu.shape == (samples, 0) and np.all(np.isnan(tc.rho))
    elif not measured:
        assert mu.shape == (samples, n) and np.all(np.isnan(mu))
    else:
        assert mu.shape == (samples, n) and np.all(np.isfinite(mu))
    np.testing.assert_allclose(tc.rho, tp.rho, rtol=1e-9, atol=0, equal_nan=True)


@requires_kernel
def test_the_digital_kernel_forms_m_only_where_rho_needs_it(monkeypatch):
    """Digital mode, realisable law (ρ = |1 − γ| whatever M): 4·substeps plant ABAs a period, one RNEA a
    sample, no crba."""
    from pdtilc_pin.sim import DigitalSettings

    robot = p.load_robot("two_link")
    ref = p.SinusoidReference(amplitude=np.full(2, 0.3), omega=np.array([1.0, 2.0]), offset=0.1)
    law = law_from_params("realisable", {"gamma": 0.5}, LawContext(robot, np.zeros((1, 2)) + 0.1))
    grid, settings = TimeGrid(0.05, 1e-3), DigitalSettings(substeps=3)
    x0 = np.concatenate([ref.position(0.0) + 0.05, np.zeros(2)])
    runs = _capture(monkeypatch, "run_digital")
    args = (robot, ref, p.PredefinedTimeSurface(Ts=0.2), law, x0, None, grid)
    tc = simulate_trial(*args, engine="compiled", digital=settings)
    tp = simulate_trial(*args, engine="python", digital=settings)
    ((calls, _),) = runs
    assert calls["aba"] == 4 * 3 * grid.steps
    assert calls["rnea"] == grid.steps + 1
    assert calls["crba"] == calls["eig"] == 0
    np.testing.assert_array_equal(tc.rho, np.full(grid.steps + 1, abs(1.0 - law.gamma)))
    np.testing.assert_array_equal(tc.rho, tp.rho)


@requires_kernel
def test_full_gain_matrices_take_the_general_routes():
    """Full (non-diagonal) H1, H2: the kernel's full-matrix gains, the crba + LU algebraic loop and a full
    L = H2^(−1/2) for μ agree with the numpy engine (the shipped laws all have diagonal gains)."""
    robot = p.load_robot("ur5")
    n = robot.nv
    top = max(np.linalg.eigvalsh(robot.mass_matrix(robot.neutral() + 0.1 * k)).max() for k in range(3))
    coupling = np.eye(n) + 0.2 * (np.eye(n, k=1) + np.eye(n, k=-1))  # symmetric positive definite
    law = p.PDTypeILC(20.0 * top * coupling, 10.0 * top * coupling)
    ref = p.SinusoidReference(amplitude=np.full(n, 0.3), omega=np.linspace(1.0, 2.0, n), offset=0.1)
    surface = p.PredefinedTimeSurface(Ts=0.2, alpha=50.0, eps=1e-4)
    x0 = np.concatenate([np.full(n, 0.2), np.full(n, -0.3)])
    grid = TimeGrid(0.05, 1e-3)
    tc = simulate_trial(robot, ref, surface, law, x0, None, grid, engine="compiled")
    tp = simulate_trial(robot, ref, surface, law, x0, None, grid, engine="python")
    for field in p.Trial.ARRAYS:
        a, b = getattr(tc, field), getattr(tp, field)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, float(np.abs(b).max())), err_msg=field)
