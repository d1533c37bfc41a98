"""The digital mode: a sampled-data trial of the :class:`~pdtilc_pin.controller.Controller` on a plant.

Every control period Tc, at t_i = i·Tc::

    q_m(t_i) = quant(q(t_(i−ds))) + n_q,   q̇_m(t_i) = q̇(t_(i−ds)) + n_v      (sensors, delay ds samples)
    u_i      = controller.step(t_i, q_m, q̇_m)                                  (saturated)
    τ(t)     = sat(u_(i−da)) on [t_i, t_(i+1))                                 (ZOH, actuator delay da)
    M_p(q)·q̈ + h_p(q, q̇) + f_p(q̇) = τ + d(t) + d_nr,k(t)                     (the plant, substeps per period)

quant rounds to the encoder's 2π/counts [rad]; n_q, n_v are white Gaussian; d_nr,k is a random
sinusoid per joint, new every trial. The plant (M_p, h_p, f_p) may differ from the controller's model
(:mod:`~pdtilc_pin.sim.plant`: payload at the last link, mass scale; MuJoCo with friction f_p).
Every random number is drawn up front from ``default_rng([seed, k])`` (:func:`draw_trial_noise`),
so a run is reproducible and any engine sees the same samples. The returned
:class:`~pdtilc_pin.trial.Trial` is what the controller saw.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import kernel
from ..controller import DEFAULT_CUTOFF_HZ, Controller
from ..disturbance import depends_on_state, sample_disturbance
from ..exceptions import DivergenceError, ParameterError, ShapeError
from ..laws import LearningLaw
from ..robot import Robot
from .plant import Plant, as_plant

if TYPE_CHECKING:
    from ..trial import Trial

__all__ = [
    "DEFAULT_SUBSTEPS",
    "DigitalSettings",
    "TrialNoise",
    "digital_instability",
    "draw_trial_noise",
    "run_digital_trial",
]

DEFAULT_SUBSTEPS = 2
"""RK4 steps of the plant per control period. Measured (benchmarks/bench_substeps.py, paper arm, Tc = 1 ms,
4 s): max |q − q_32| = 4.6e-12 rad with 1 substep, 2.9e-13 with 2, for 5 % more time; 2 keeps a margin for
stiffer or lighter arms."""


@dataclass(frozen=True)
class DigitalSettings:
    """A digital controller's and its hardware's parameters (config sections in brackets).

    Attributes:
        period: Tc [s] [controller]; substeps: plant RK4 steps per period [simulation].
        noise_q, noise_v: std of the white noise on measured q [rad], q̇ [rad/s] [sensors].
        encoder_counts: encoder counts per revolution (0: no quantisation); sensor_delay [samples].
        acceleration, cutoff: the q̈ estimate ("difference" or "filtered") and its cutoff [Hz].
        torque_limit: |u| bound per joint [N·m] (None: none) [actuators]; actuator_delay [periods].
        nonrepetitive: amplitude [N·m] of the random disturbance drawn anew every trial [disturbance].
        seed: the run's seed for every random number (None: fresh entropy).
        check_stability: refuse, before the trial, a law whose q̈ feedback makes the sampled loop
            unstable (:func:`digital_instability`); False simulates it anyway (it diverges, or
            chatters at the torque limit).

    """

    period: float = 1e-3
    substeps: int = DEFAULT_SUBSTEPS
    noise_q: float = 0.0
    noise_v: float = 0.0
    encoder_counts: int = 0
    sensor_delay: int = 0
    acceleration: str = "difference"
    cutoff: float = DEFAULT_CUTOFF_HZ
    torque_limit: tuple[float, ...] | None = None
    actuator_delay: int = 0
    nonrepetitive: float = 0.0
    seed: int | None = 0
    check_stability: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period) and self.period > 0):
            raise ParameterError(f"control period must be > 0 [s], got {self.period!r}")
        for name in ("substeps",):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParameterError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("encoder_counts", "sensor_delay", "actuator_delay"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ParameterError(f"{name} must be an integer >= 0, got {value!r}")
        for name in ("noise_q", "noise_v", "nonrepetitive"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise ParameterError(f"{name} must be a number >= 0, got {value!r}")

    def controller(
        self, robot: Robot, reference: object, surface: object, law: LearningLaw, duration: float
    ) -> Controller:
        """The controller these settings describe, on the nominal ``robot``."""
        return Controller(
            robot,
            reference,
            surface,  # type: ignore[arg-type]
            law,
            period=self.period,
            duration=duration,
            acceleration=self.acceleration,
            cutoff=self.cutoff,
            torque_limit=self.torque_limit,
            engine="python",  # the numpy engine's step (the compiled engine runs its own loop in the kernel)
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready, for saved metadata."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class TrialNoise:
    """The random numbers of one trial: sensor noise (samples × n) and the random disturbance's sinusoids."""

    q: np.ndarray
    v: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    def disturbance(self, t: np.ndarray) -> np.ndarray:
        """d_nr(t) = a·sin(ω·t + ϕ) per joint [N·m], on the times ``t`` (rows)."""
        return self.amplitude * np.sin(np.outer(t, self.omega) + self.phase)


def draw_trial_noise(settings: DigitalSettings, samples: int, n: int, trial_index: int) -> TrialNoise:
    """Draw trial k's random numbers from ``default_rng([seed, k])`` (always the same draws, in order).

    Noise ~ N(0, noise²); the disturbance's amplitude ~ U(−A, A), ω ~ U(0.5, 5) rad/s, ϕ ~ U(0, 2π).
    """
    rng = np.random.default_rng(None if settings.seed is None else [settings.seed, trial_index])
    nq = rng.standard_normal((samples, n)) * settings.noise_q
    nv = rng.standard_normal((samples, n)) * settings.noise_v
    amp = rng.uniform(-1.0, 1.0, n) * settings.nonrepetitive
    omega = rng.uniform(0.5, 5.0, n)
    phase = rng.uniform(0.0, 2.0 * math.pi, n)
    return TrialNoise(nq, nv, amp, omega, phase)


def digital_instability(
    law: LearningLaw, robot: Robot, q: np.ndarray, period: float, settings: DigitalSettings | None = None
) -> str:
    """Why a law that feeds back q̈ with gain K cannot run sampled: empty when every |μ(M⁻¹·K)| < 1.

    With q̈ known one period late, M·q̈(t) = K·q̈(t − Tc) + … is a neutral-type delay system with
    roots Re s = ln|μ|/Tc, μ an eigenvalue of M⁻¹·K: unstable for |μ| > 1, whatever the sign of K.
    A law with its own exact condition (``law.digital_condition``) is checked by it instead.
    """
    s = settings or DigitalSettings(period=period)
    delay = s.sensor_delay + s.actuator_delay
    own = law.digital_condition(robot.mass_matrix(q), period, delay=delay, acceleration=s.acceleration, cutoff=s.cutoff)
    if own is not None:
        return own
    K = np.asarray(law.acceleration_gain, dtype=float)
    if not np.any(K):
        return ""
    mu = np.linalg.eigvals(np.linalg.solve(robot.mass_matrix(q), K))
    top = float(np.max(np.abs(mu)))
    if top < 1.0:
        return ""
    listed = ", ".join(f"{x:.4g}" for x in sorted(mu.real))
    paper = (
        " With e = q − q_d the paper's law (K = H2) is positive feedback on S; Theorem 3 needs every μ > 2, "
        "so it cannot hold for a sampled controller: use law 'paper_consistent' (the sign-consistent reading, "
        "model-free) or 'realisable' (weak q̈ feedback, convergence from the update)."
        if np.all(np.linalg.eigvalsh(0.5 * (K + K.T)) > 0)
        else ""
    )
    return (
        f"; the law feeds the estimated q̈ back with gain K, and a q̈ known only from past samples makes a "
        f"neutral-type delay loop with roots Re s = ln|μ|/Tc, μ = eig(M⁻¹·K) = [{listed}] here: |μ| = {top:.4g} > 1 "
        f"grows ×{top:.3g} every period Tc = {period:g} s.{paper}"
    )


def run_digital_trial(
    plant: Robot | Plant,
    controller: Controller,
    x0: np.ndarray,
    settings: DigitalSettings,
    noise: TrialNoise,
    *,
    disturbance: Callable[..., object] | None = None,
    divergence_bound: float = 1.0e4,
    trial_index: int = 1,
    record: dict[str, np.ndarray] | None = None,
) -> Trial:
    """One sampled-data trial: the controller (memory as it holds it) against ``plant`` from x0 (numpy engine).

    ``plant``: a :class:`~pdtilc_pin.sim.plant.Plant`, or a Robot (its Pinocchio model, RK4 substeps).

    ``record``, when given, receives the plant's true ``q``, ``v`` at the control instants and the
    ``torque`` τ it received over each period (the last row: zeros), samples × n.
    """
    plant = as_plant(plant)
    if getattr(plant, "interface", "torque") != controller.interface:
        raise ParameterError(
            f"the plant {plant.name!r} takes a {getattr(plant, 'interface', 'torque')} command and the controller "
            f"commands a {controller.interface}: a position law needs a plant with a servo (sim.ServoPlant), "
            "a torque law a torque plant"
        )
    n, steps, tc = plant.nv, controller.grid.steps, controller.period
    sub = settings.substeps
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (2 * n,):
        raise ShapeError(f"initial state must have shape ({2 * n},) (q then v), got shape {x0.shape}")
    if noise.q.shape != (steps + 1, n):
        raise ShapeError(f"trial noise has shape {noise.q.shape}; expected {(steps + 1, n)}")
    d = stage_disturbance(settings, noise, disturbance, steps, tc, n)
    limit = controller.torque_limit
    step_q = 2.0 * math.pi / settings.encoder_counts if settings.encoder_counts else 0.0
    ds, da = settings.sensor_delay, settings.actuator_delay
    true_q = np.zeros((steps + 1, n))
    true_v = np.zeros((steps + 1, n))
    commands = np.zeros((steps + 1, n))
    applied = np.zeros((steps + 1, n))
    if record is not None:
        record.update(q=true_q, v=true_v, torque=applied)
    advance = plant.start_trial(tc, sub)
    q, v = x0[:n].copy(), x0[n:].copy()
    controller.start_trial()
    for i in range(steps + 1):
        true_q[i], true_v[i] = q, v
        j = max(i - ds, 0)
        qm = true_q[j] if not step_q else np.round(true_q[j] / step_q) * step_q
        u = controller.step(i * tc, qm + noise.q[i], true_v[j] + noise.v[i])
        commands[i] = u
        if i == steps:
            break
        tau = np.clip(commands[i - da], -limit, limit) if i >= da else np.zeros(n)
        applied[i] = tau
        base = 2 * i * sub
        q, v = advance(q, v, tau, d[base : base + 2 * sub + 1])
        if (
            not (np.all(np.isfinite(q)) and np.all(np.isfinite(v)))
            or max(np.abs(q).max(), np.abs(v).max()) > divergence_bound
        ):
            controller.abort_trial()
            raise _diverged(controller, trial_index, i + 1, q, v, true_q[0], divergence_bound)
    trial = controller.finish_trial()
    trial.x0 = x0.copy()
    return trial


def stage_disturbance(
    settings: DigitalSettings,
    noise: TrialNoise,
    disturbance: Callable[..., object] | None,
    steps: int,
    period: float,
    n: int,
) -> np.ndarray:
    """d(t) + d_nr(t) [N·m] at the plant's RK4 stage times j·h/2, h = Tc/substeps (2·N·substeps + 1 rows)."""
    if disturbance is not None and depends_on_state(disturbance):
        raise ParameterError("the digital mode takes time-only disturbances d(t), not d(t, q, v)")
    h = period / settings.substeps
    stage_t = np.arange(2 * steps * settings.substeps + 1) * (0.5 * h)
    d = noise.disturbance(stage_t)
    if disturbance is not None:
        d = d + sample_disturbance(disturbance, stage_t, n)
    return np.asarray(d, dtype=float)


def _diverged(
    controller: Controller, trial_index: int, periods: int, q: np.ndarray, v: np.ndarray, q0: np.ndarray, bound: float
) -> DivergenceError:
    why = digital_instability(controller.law, controller.robot, q0, controller.period)
    return kernel.divergence_error(trial_index, periods * controller.period, q, v, bound, periods=periods, why=why)
