"""One learning trial: fixed-step RK4 of the arm under a learning law's feedback.

At every integrator stage, with e = q − q_d and w = S0·exp(−α·t)::

    S      = ė + φ(e) − w,      R = −q̈_d + φ'(e)·ė + α·w      (Ṡ = q̈ + R)
    u0     = law.feedback(u_k(t), signals)                      (the law's feedback, u = u0 + K·q̈)
    (M(q) − K)·q̈ = u0 + d − h(q, q̇)          (the algebraic loop, solved exactly)
    u      = u0 + K·q̈

For the paper's law u0 = u_k + H1·S + H2·R and K = H2. The controller uses only measured
q, q̇, q̈; M and h belong to the true plant. A diagonal K is folded into the
articulated-body algorithm as the armature −diag(K) (the same O(n) solve as the compiled
kernel). u_k is stored on the sample grid and interpolated linearly inside a step; the
law's update turns the finished trial into the next memory (:mod:`pdtilc_pin.learning`).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from . import kernel
from .disturbance import check_state_disturbance, depends_on_state, sample_disturbance
from .exceptions import DivergenceError, ParameterError, PdtilcWarning, ShapeError
from .laws import FeedbackForm, LearningLaw, Signals
from .laws.base import eigenvalues_minv_times, inverse_sqrt
from .references import sample_reference
from .robot import Robot
from .surface import PredefinedTimeSurface

if TYPE_CHECKING:
    from .sampled import DigitalSettings

__all__ = ["DEFAULT_DIVERGENCE_BOUND", "ENGINES", "TimeGrid", "Trial", "simulate_trial"]

DEFAULT_DIVERGENCE_BOUND = 1.0e4
"""A trial diverges when some |q| [rad] or |q̇| [rad/s] exceeds this, or turns non-finite."""


@dataclass(frozen=True)
class TimeGrid:
    """The sample grid t_i = i·dt, i = 0..N, and its half-step grid for RK4 stages."""

    duration: float
    dt: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"dt must be > 0 [s], got {self.dt!r}")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ParameterError(f"duration must be > 0 [s], got {self.duration!r}")
        steps = self.duration / self.dt
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ParameterError(
                f"duration {self.duration!r} s must be a whole number of steps dt = {self.dt!r} s "
                f"(it is {steps:.6g} steps)"
            )

    @property
    def steps(self) -> int:
        """Number of steps N."""
        return int(round(self.duration / self.dt))

    @property
    def times(self) -> np.ndarray:
        """t_i [s], N + 1 samples."""
        return np.arange(self.steps + 1) * self.dt

    @property
    def half_times(self) -> np.ndarray:
        """t_j = j·dt/2 [s], 2N + 1 samples: the RK4 stage times."""
        return np.arange(2 * self.steps + 1) * (0.5 * self.dt)


@dataclass(eq=False)
class Trial:
    """One simulated trial on the sample grid (N + 1 samples, n joints).

    Attributes:
        t: times [s]; q, v, qdd: joint positions, velocities, accelerations
        [rad, rad/s, rad/s²]; u: applied torque [N·m]; e, edot: tracking error and
        its rate; s, sdot: sliding surface S and Ṡ; rho: ρ((I − M⁻¹·H2)⁻¹) at each
        sample; x0: initial state (q then v); s0: S0 = ė(0) + φ(e(0)).

    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    qdd: np.ndarray
    u: np.ndarray
    e: np.ndarray
    edot: np.ndarray
    s: np.ndarray
    sdot: np.ndarray
    rho: np.ndarray
    x0: np.ndarray
    s0: np.ndarray

    ARRAYS = ("t", "q", "v", "qdd", "u", "e", "edot", "s", "sdot", "rho", "x0", "s0")


ENGINES = ("auto", "compiled", "python")
"""``auto``: the compiled kernel when it applies, else Python; ``compiled``/``python``: force one."""


def simulate_trial(
    robot: Robot,
    reference: object,
    surface: PredefinedTimeSurface,
    law: LearningLaw,
    x0: np.ndarray,
    u_memory: np.ndarray | None,
    grid: TimeGrid,
    *,
    disturbance: Callable[..., object] | None = None,
    divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
    trial_index: int = 1,
    engine: str = "auto",
    digital: DigitalSettings | None = None,
    plant: Robot | None = None,
) -> Trial:
    """Run one trial from x0 = (q(0), q̇(0)) with memory u_k (None: u_0 ≡ 0).

    Args:
        engine: ``"auto"`` (compiled kernel when it applies), ``"compiled"`` or ``"python"``.
            Both compute the same trial; the Python one is the reference implementation
            and also serves laws without a generic form and state-dependent disturbances.
        digital: run the sampled-data (digital) mode instead of the ideal one: the
            :class:`~pdtilc_pin.controller.Controller` every ``digital.period`` (= ``grid.dt``),
            against ``plant`` (default: ``robot``, the controller's model); see :mod:`pdtilc_pin.sampled`.

    Raises:
        DivergenceError: the state turned non-finite or left ``divergence_bound``
            (the message gives the trial and the time).

    """
    n = robot.nv
    if engine not in ENGINES:
        raise ParameterError(f"engine must be one of {ENGINES}, got {engine!r}")
    if law.n != n:
        raise ShapeError(f"the learning law is sized for {law.n} joints; robot {robot.name!r} has {n}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (2 * n,):
        raise ShapeError(f"initial state must have shape ({2 * n},) (q then v), got shape {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ParameterError(f"initial state must be finite, got {x0.tolist()}")
    steps = grid.steps
    surface = surface.at_step(grid.dt)  # ε tied to the step where the surface leaves it open
    if u_memory is None:
        u_memory = np.zeros((steps + 1, n))
    if u_memory.shape != (steps + 1, n):
        raise ShapeError(f"u_memory must have shape ({steps + 1}, {n}), got {u_memory.shape}")
    if digital is not None:
        return _run_digital(
            robot,
            reference,
            surface,
            law,
            x0,
            u_memory,
            grid,
            digital,
            plant,
            disturbance,
            divergence_bound,
            trial_index,
            engine,
        )
    if plant is not None and plant is not robot:
        raise ParameterError("a plant other than the model runs in digital mode only (pass digital=DigitalSettings())")

    half = grid.half_times
    qd, vd, ad = sample_reference(reference, half, n)
    u_half = np.empty((2 * steps + 1, n))
    u_half[0::2] = u_memory
    u_half[1::2] = 0.5 * (u_memory[:-1] + u_memory[1:])
    state_dist = disturbance is not None and depends_on_state(disturbance)
    d_half = (
        None
        if state_dist
        else (np.zeros((2 * steps + 1, n)) if disturbance is None else sample_disturbance(disturbance, half, n))
    )
    s0 = surface.initial_value(x0[:n] - qd[0], x0[n:] - vd[0])
    inputs = _StageInputs(half, qd, vd, ad, surface.decay(half), u_half, d_half, s0)

    lib, why_not = _compiled_engine(engine, robot, law, state_dist)
    form = law.form()
    if lib is not None and form is not None:
        rho_matrix = law.rho_matrix()
        out = _run_compiled(lib, robot, surface, form, rho_matrix, inputs, x0, grid, divergence_bound, trial_index)
    else:
        if engine == "compiled":
            raise ParameterError(f"engine='compiled' cannot run this trial: {why_not}")
        out = _run_python(
            robot, surface, law, inputs, x0, grid, disturbance if state_dist else None, divergence_bound, trial_index
        )
    rho = _rho_along(law, out.pop("mass", None), out.pop("mu", None))
    out.setdefault("s0", s0)
    return Trial(t=grid.times, rho=rho, x0=x0.copy(), **out)


def _run_digital(
    robot: Robot,
    reference: object,
    surface: PredefinedTimeSurface,
    law: LearningLaw,
    x0: np.ndarray,
    u_memory: np.ndarray,
    grid: TimeGrid,
    digital: DigitalSettings,
    plant: Robot | None,
    disturbance: Callable[..., object] | None,
    bound: float,
    trial_index: int,
    engine: str,
) -> Trial:
    """The digital mode: the controller every period against the plant (numpy engine)."""
    from .sampled import (
        compiled_digital,
        digital_instability,
        draw_trial_noise,
        run_digital_trial,
        run_digital_trial_compiled,
    )

    if abs(grid.dt - digital.period) > 1e-12 * digital.period:
        raise ParameterError(f"digital mode runs on the control grid: dt = {grid.dt!r} s must equal the period")
    if plant is not None and plant.nv != robot.nv:
        raise ShapeError(f"the plant has {plant.nv} joints; the controller's model has {robot.nv}")
    plant = plant if plant is not None else robot
    why = digital_instability(law, robot, x0[: robot.nv], digital.period, digital) if digital.check_stability else ""
    if why:
        raise DivergenceError(
            f"trial {trial_index} cannot run in digital mode (checked before the trial, at its initial state){why} "
            "(DigitalSettings(check_stability=False), or [controller] check_stability = false, simulates it anyway)",
            trial=trial_index,
            time=0.0,
        )
    ctrl = digital.controller(robot, reference, surface, law, grid.duration)
    ctrl.memory = np.array(u_memory, dtype=float)
    noise = draw_trial_noise(digital, grid.steps + 1, robot.nv, trial_index)
    if engine != "python":
        lib = kernel.load_kernel()
        why_not = compiled_digital(lib, law, robot, plant)
        if not why_not:
            return run_digital_trial_compiled(
                lib,
                plant,
                ctrl,
                x0,
                digital,
                noise,
                disturbance=disturbance,
                divergence_bound=bound,
                trial_index=trial_index,
            )
        if engine == "compiled":
            raise ParameterError(f"engine='compiled' cannot run this digital trial: {why_not}")
    return run_digital_trial(
        plant,
        ctrl,
        x0,
        digital,
        noise,
        disturbance=disturbance,
        divergence_bound=bound,
        trial_index=trial_index,
    )


@dataclass(frozen=True)
class _StageInputs:
    """Everything known before the trial, on the half-step grid (2N + 1 rows)."""

    t: np.ndarray
    qd: np.ndarray
    vd: np.ndarray
    ad: np.ndarray
    decay: np.ndarray
    u_memory: np.ndarray
    disturbance: np.ndarray | None
    s0: np.ndarray


def _compiled_engine(engine: str, robot: Robot, law: LearningLaw, state_dist: bool) -> tuple[Any, str]:
    """(kernel module, "") when the compiled kernel can run this trial, else (None, reason)."""
    if engine == "python":
        return None, "engine='python' was asked for"
    if law.form() is None:
        reason = (
            f"the law {type(law).__qualname__} has no generic feedback form (it overrides feedback()); "
            "the kernel runs laws that implement form()"
        )
        if engine == "auto":
            _warn_python_law(type(law).__qualname__, reason)
        return None, reason
    if state_dist:
        return None, "the kernel takes time-only disturbances d(t), not d(t, q, v)"
    if not kernel.supports_model(robot.model):
        return None, "the model has a joint type the kernel does not know"
    lib = kernel.load_kernel()
    if lib is None:
        return None, kernel.kernel_status()
    return lib, ""


@functools.cache
def _warn_python_law(name: str, reason: str) -> None:
    warnings.warn(
        PdtilcWarning(f"{reason}: it runs on the numpy engine, about 25–40× slower than the compiled kernel"),
        stacklevel=4,
    )


def _run_compiled(
    lib: Any,
    robot: Robot,
    surface: PredefinedTimeSurface,
    form: FeedbackForm,
    rho_matrix: np.ndarray | None,
    inputs: _StageInputs,
    x0: np.ndarray,
    grid: TimeGrid,
    bound: float,
    trial_index: int,
) -> dict[str, np.ndarray]:
    """The trial in the compiled kernel; μ = eig(M⁻¹·R) at each sample comes back as ``mu``."""
    assert inputs.disturbance is not None  # time-only: sampled up front (checked by _compiled_engine)
    status, fail_time, out = kernel.build_kernel(lib, robot.model).run_ideal(
        inputs.qd,
        inputs.vd,
        inputs.ad,
        inputs.decay,
        inputs.u_memory,
        inputs.disturbance,
        **form.matrices(),
        model_term=form.model,
        surface=(surface.c, surface.a, surface.b, surface.lam, surface.alpha, surface.eps),
        x0=x0,
        steps=grid.steps,
        dt=grid.dt,
        bound=bound,
        rho_root=None if rho_matrix is None else inverse_sqrt(rho_matrix),
    )
    if status == 1:
        i = int(round(fail_time / grid.dt))
        raise _divergence(trial_index, fail_time, out["q"][i], out["v"][i], bound)
    if status == 2:
        raise _singular(trial_index, fail_time, "")
    if status != 0:
        raise DivergenceError(
            f"trial {trial_index}: compiled kernel failed with status {status}", trial=trial_index, time=0.0
        )
    return dict(out)


def _singular(trial_index: int, t_fail: float, detail: str) -> DivergenceError:
    return DivergenceError(
        f"trial {trial_index}: M(q) − K is singular (K the law's acceleration gain) at t = {t_fail:.6g} s{detail}",
        trial=trial_index,
        time=float(t_fail),
    )


def _divergence(trial_index: int, t_fail: float, q: np.ndarray, v: np.ndarray, bound: float) -> DivergenceError:
    return DivergenceError(
        f"trial {trial_index} diverged at t = {t_fail:.6g} s: max |q| = {np.abs(q).max():.3g} rad, "
        f"max |q̇| = {np.abs(v).max():.3g} rad/s (bound {bound:g}; non-finite counts too)",
        trial=trial_index,
        time=float(t_fail),
    )


def _run_python(
    robot: Robot,
    surface: PredefinedTimeSurface,
    law: LearningLaw,
    inputs: _StageInputs,
    x0: np.ndarray,
    grid: TimeGrid,
    state_disturbance: Callable[..., object] | None,
    bound: float,
    trial_index: int,
) -> dict[str, np.ndarray]:
    """The reference implementation: the same RK4 loop, stage by stage in numpy."""
    n, steps, dt = robot.nv, grid.steps, grid.dt
    half, qd, vd, ad, decay, u_half, d_half, s0 = (
        inputs.t,
        inputs.qd,
        inputs.vd,
        inputs.ad,
        inputs.decay,
        inputs.u_memory,
        inputs.disturbance,
        inputs.s0,
    )
    model, data = robot.model, robot.data
    K = np.asarray(law.acceleration_gain, dtype=float)
    # A diagonal K: (M − K)·q̈ = τ − h is ABA with armature −diag(K), as in the kernel.
    solve_model = None
    if not np.any(K - np.diag(np.diag(K))):
        solve_model = model.copy()
        solve_model.armature = -np.diag(K).copy()
        solve_data = solve_model.createData()
    alpha = surface.alpha

    def stage(q: np.ndarray, v: np.ndarray, j: int) -> tuple[np.ndarray, ...]:
        e = q - qd[j]
        ed = v - vd[j]
        phi, dphi = surface.phi_dphi(e)
        w = s0 * decay[j]
        s = ed + phi - w
        rest = -ad[j] + dphi * ed + alpha * w
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        h = pin.nonLinearEffects(model, data, q, v).copy()
        sig = Signals(half[j], q, v, qd[j], vd[j], ad[j], e, ed, s, rest, m, h)
        u0 = np.asarray(law.feedback(u_half[j], sig), dtype=float)
        if state_disturbance is not None:
            dist = check_state_disturbance(state_disturbance(half[j], q, v), n, state_disturbance)
        else:
            assert d_half is not None  # sampled up front for a time-only disturbance
            dist = d_half[j]
        if solve_model is not None:
            qdd = pin.aba(solve_model, solve_data, q, v, u0 + dist).copy()
        else:
            qdd = np.linalg.solve(m - K, u0 + dist - h)
        return qdd, u0 + K @ qdd, e, ed, s, rest + qdd, m

    names = ("q", "v", "qdd", "u", "e", "edot", "s", "sdot")
    out: dict[str, np.ndarray] = {name: np.zeros((steps + 1, n)) for name in names}
    mass = np.zeros((steps + 1, n, n))
    q, v = x0[:n].copy(), x0[n:].copy()

    def guarded(q: np.ndarray, v: np.ndarray, j: int) -> tuple[np.ndarray, ...]:
        try:
            return stage(q, v, j)
        except np.linalg.LinAlgError as err:
            raise _singular(trial_index, float(half[j]), f" ({err})") from err

    for i in range(steps + 1):
        j = 2 * i
        a1, u, e, ed, s, sd, mass[i] = guarded(q, v, j)
        for name, value in zip(names, (q, v, a1, u, e, ed, s, sd)):
            out[name][i] = value
        if i == steps:
            break
        v2 = v + 0.5 * dt * a1
        a2 = guarded(q + 0.5 * dt * v, v2, j + 1)[0]
        v3 = v + 0.5 * dt * a2
        a3 = guarded(q + 0.5 * dt * v2, v3, j + 1)[0]
        v4 = v + dt * a3
        a4 = guarded(q + dt * v3, v4, j + 2)[0]
        q = q + dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))) or max(np.abs(q).max(), np.abs(v).max()) > bound:
            raise _divergence(trial_index, (i + 1) * dt, q, v, bound)
    out["mass"] = mass
    return out


def _rho_along(law: LearningLaw, mass: np.ndarray | None, mu: np.ndarray | None = None) -> np.ndarray:
    """The law's contraction factor (ρ((I − M⁻¹·H2)⁻¹) for the paper's) at each sample (NaN if none).

    From μ = eig(M⁻¹·R) computed by the kernel, or from the stacked M(q_i) of the numpy engine.
    """
    rows = len(mass) if mass is not None else len(mu) if mu is not None else 0
    R = law.rho_matrix()
    if R is None:
        return np.full(rows, np.nan)
    if mu is None or mu.shape[-1] != R.shape[0]:
        assert mass is not None  # the numpy engine returns the stacked M(q_i)
        mu = eigenvalues_minv_times(mass, R)
    return np.asarray(law.contraction(mu), dtype=float)
