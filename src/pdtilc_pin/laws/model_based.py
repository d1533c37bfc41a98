"""Model-based ILC on the linearised trial: gradient (adjoint) ILC and norm-optimal ILC, matrix-free.

Inside a trial both laws run, by default, the shared feedback budget's joint-space PD (:mod:`.budget`,
the same stiffness as every fair law) on top of the memory u_k::

    u = u_k(t) − Kp·e − Kd·ė,   e = q − q_d,   Kd = K_v = ω_b·D/scale,  Kp = (ω_b/2)²·D/scale,  ω_b = g/Tc

(``omega``, ``zeta`` or ``Kp``, ``Kd`` override it, as for ``pd``), or with ``surface_feedback = 1`` the
budget's K_v on the predefined-time surface, u = u_k − K_v·S, S = ė + φ(e) − S0·e^(−αt) (digital mode).
Between trials they linearise the finished trial's sampled closed loop on the controller's model
(:mod:`pdtilc_pin.linearise`: Pinocchio's ∂ABA, the feedback's own derivatives, the RK4 stages, the ZOH and
the torque clipping as the trial was simulated), which gives the lifted LTV map δy = G·δu from the memory
on the samples to the output y = e (positions; with ``v_weight``, also ė) on the samples. With
e_{k+1} ≈ e_k + G·(u_{k+1} − u_k):

- ``gradient``: u_{k+1} = u_k − β·T²·g, g = Gᵀ·Q·e_k (one backward adjoint pass), d = T²·g, β by default
  the exact line search step·gᵀd/‖G·d‖²_Q (one forward pass); with ``power_iterations`` > 0,
  β = step/λ̂, λ̂ ≤ ‖G·T‖²_Q, unless that would raise the model's error. Either way on the model
  ‖e_{k+1}‖_Q < ‖e_k‖_Q for 0 < step < 2. Tuning rule: T = K_p (:func:`default_input_scale`).
- ``norm_optimal``: u_{k+1} = argmin ‖e_{k+1}‖²_Q + ‖u_{k+1} − u_k‖²_R + ‖u_{k+1}‖²_S on the model,
  solved exactly by a backward Riccati sweep and a forward pass (O(N·n³),
  :meth:`~pdtilc_pin.linearise.LiftedSystem.norm_optimal`). On the model the cost of u_k itself
  bounds it, so ‖e_{k+1}‖²_Q ≤ ‖e_k‖²_Q + ‖u_k‖²_S (with S = 0: never worse than e_k).

The sums run over the samples (the weights per sample, zero before ``weight_from``, where the memory is
also left unchanged; the step dt cancels). Weights, with M̄ the mean of M(q) over the configurations
the run visits and ω_r = 2π·``bandwidth``::

    Q = q_weight (default I) [1/rad²],   Q_v = v_weight (default none) [s²/rad²],
    R = r_weight (default (K_p + ω_r²·M̄)⁻²) [1/(N·m)²],   S = s_weight (default none)

Tuning rule for R (:func:`default_input_weight`, :func:`default_bandwidth`): K_p + ω²·M̄ is the envelope
of the closed loop's dynamic stiffness 1/|G(ω)|, so the model's error at ω contracts per trial by
ρ(ω) = 1/(1 + ((K_p + ω_r²·M̄)/(K_p + ω²·M̄))²); f_r defaults to the loop's own band ω_b/(2π) (at least
5 Hz). Why K_p is in it: the previous rule R = (ω_r²·M̄)⁻² assumed |G| ≈ 1/(M̄·ω²), true above a weak PD's
band; under the budget's stiff PD (ω_b = 300 rad/s at Tc = 1 ms) |G| ≈ 1/K_p up to ≈ ω_b/2, so at 5 Hz
ρ ≈ 1/(1 + (ω_r²·M̄/K_p)²) ≈ 1: almost nothing was learned (measured ≈ 15 % a trial). Both laws use the
model in the update only (``model_use = "update"``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import storage
from ..exceptions import ConfigError, MemoryLimitError, ParameterError, ShapeError
from ..linearise import LiftedSystem, linearise_digital, linearise_ideal
from .base import (
    GAIN,
    POSITIVE,
    Q_FILTER_SPECS,
    FeedbackForm,
    LawContext,
    LearningLaw,
    Params,
    ParamSpec,
    QFilter,
    TrialModel,
    gain_matrix,
)
from .pd import pd_gains, velocity_rate

if TYPE_CHECKING:
    from ..trial import Trial

__all__ = ["DEFAULT_BANDWIDTH_HZ", "GradientILC", "ModelBasedILC", "NormOptimalILC", "default_input_weight"]

DEFAULT_BANDWIDTH_HZ = 5.0
"""Default learning bandwidth f_r [Hz] of the norm-optimal input weight R = (ω_r²·M̄)⁻², ω_r = 2π·f_r."""
UPDATE_FLOATS_PER_SAMPLE_N2 = 100
"""Peak floats per sample per n² of one update (measured with tracemalloc on Panda: 92 digital, 73 ideal)."""
DEFAULT_POWER_ITERATIONS = 0
"""Power iterations of GᵀQG per update for the gradient law's step β = step/λ̂; 0 (default): the exact line search.

Measured on UR5 with the budget's PD (digital, 1 kHz): λ̂ ≈ 10 against a static gain G·T ≈ 1 (a loop resonance),
so β = 1/λ̂ cut the error by only ≈ 10 % a trial where the line search cut it by ≈ 68 % (one trial, on the model)."""
SEMIDEFINITE = ParamSpec("gain", doc="positive semi-definite")
FEEDBACK_SPECS = {"Kp": GAIN, "Kd": GAIN, "omega": POSITIVE, "zeta": POSITIVE}
WEIGHT_SPECS = {
    "surface_feedback": ParamSpec(
        "integer", lo=0, lo_open=False, hi=1, doc="1: in-trial feedback u = u_k − K_v·S on the surface (digital)"
    ),
    "q_weight": GAIN,
    "v_weight": SEMIDEFINITE,
    "weight_from": ParamSpec("number", lo_open=False, doc="the error before this time [s] is not learned from"),
}


def default_input_weight(mass: np.ndarray, bandwidth_hz: float, Kp: np.ndarray | None = None) -> np.ndarray:
    """R = (K_p + ω_r²·M̄)⁻² [1/(N·m)²]: M̄ the mean inertia (n×n), K_p the in-trial PD, ω_r = 2π·``bandwidth_hz``.

    K_p + ω²·M̄ is the envelope of the closed loop's dynamic stiffness |K_p + iω·K_d − ω²·M̄| (= 1/|G(ω)|),
    so R = 1/|G_env(ω_r)|²: the model's error contracts by ρ(ω) = 1/(1 + ((K_p + ω_r²M̄)/(K_p + ω²M̄))²)
    per trial (joint by joint). ``Kp`` None: the free-mass rule (ω_r²·M̄)⁻².
    """
    stiffness = (2.0 * math.pi * bandwidth_hz) ** 2 * np.asarray(mass, dtype=float)
    if Kp is not None:
        stiffness = stiffness + 0.5 * (np.asarray(Kp, dtype=float) + np.asarray(Kp, dtype=float).T)
    inv = np.linalg.inv(stiffness)
    out = inv @ inv
    return np.asarray(0.5 * (out + out.T))


def default_input_scale(Kp: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """T of the gradient law [N·m/rad]: sym(K_p) when positive definite, else the mean inertia M̄ [kg·m²].

    Below the in-trial loop's band the closed loop is G(ω) ≈ K_p⁻¹ (its static stiffness), so G·T ≈ I
    there: every joint's error falls at the same rate under β = step/λ̂ (with T = M̄, a joint whose
    M̄_ii/K_p,ii is small learns (M̄/K_p)² times slower).
    """
    sym = 0.5 * (np.asarray(Kp, dtype=float) + np.asarray(Kp, dtype=float).T)
    if np.all(np.linalg.eigvalsh(sym) > 0.0):
        return sym
    return np.asarray(mass, dtype=float)


def default_bandwidth(feedback_rate: float | None) -> float:
    """f_r [Hz] of the default R: the in-trial loop's own band ω_b/(2π), at least :data:`DEFAULT_BANDWIDTH_HZ`.

    With the shared budget's PD (K_p = (ω_b/2)²·D, :mod:`.budget`) and ω_r = ω_b, the model's error below
    the loop's band contracts by ρ ≈ (K_p/(K_p + ω_b²·M̄))² ≤ 1/25 per trial; above ω_b, ρ → 1 like
    1/(1 + (ω_r/ω)⁴) (noise and unmodelled high frequencies are not learned).
    """
    if feedback_rate is None or not feedback_rate > 0.0:
        return DEFAULT_BANDWIDTH_HZ
    return max(DEFAULT_BANDWIDTH_HZ, feedback_rate / (2.0 * math.pi))


class ModelBasedILC(LearningLaw):
    """What both model-based laws share: the in-trial feedback, the linearisation between trials.

    Args:
        Kp, Kd: the in-trial PD [N·m/rad], [N·m·s/rad] (positive semi-definite / definite).
        surface_gain: K_s [N·m·s/rad]: the feedback is u = u_k − K_s·S instead of the PD (digital mode), or None.
        q_weight: Q on the position error (n×n, positive definite) [1/rad²].
        v_weight: Q_v on the velocity error (positive semi-definite) [s²/rad²], or None (positions only).
        bandwidth: the PD's ω [rad/s] when derived (reported as :attr:`feedback_bandwidth`), else None.
        q_filter: optional zero-phase Q-filter on the memory.

    """

    needs_linearisation = True

    def __init__(
        self,
        Kp: Any,
        Kd: Any,
        q_weight: Any,
        v_weight: Any = None,
        *,
        bandwidth: float | None = None,
        weight_from: float = 0.0,
        q_filter: QFilter | None = None,
        surface_gain: Any = None,
    ) -> None:
        if isinstance(weight_from, bool) or not isinstance(weight_from, (int, float)) or not weight_from >= 0.0:
            raise ParameterError(f"weight_from must be a time >= 0 [s], got {weight_from!r}")
        self.weight_from = float(weight_from)
        self.Kp, self.Kd = gain_matrix(Kp, "Kp", definite=False), gain_matrix(Kd, "Kd")
        self.Ks = None if surface_gain is None else gain_matrix(surface_gain, "surface_gain")
        super().__init__(self.Kd.shape[0], q_filter)
        n = self.n
        self.q_weight = gain_matrix(q_weight, "q_weight", n=n)
        self.v_weight = None if v_weight is None else gain_matrix(v_weight, "v_weight", definite=False, n=n)
        if self.Kp.shape != (n, n):
            raise ShapeError(f"gains Kp {self.Kp.shape} and Kd {self.Kd.shape} must have the same shape")
        self._pd_bandwidth = bandwidth
        if self.Ks is None:
            self._form = FeedbackForm.build(n, Gp=-self.Kp, Gd=-self.Kd)
        else:
            if self.Ks.shape != (n, n):
                raise ShapeError(f"surface_gain must be {n}×{n}, got {self.Ks.shape}")
            self._form = FeedbackForm.build(n, Gs=-self.Ks)

    # -- what the law is ---------------------------------------------------------------
    @property
    def model_use(self) -> str:
        """``"update"``: the controller's model enters the update (the linearisation), not the feedback."""
        return "update"

    @property
    def feedback_bandwidth(self) -> float | None:
        """ω [rad/s] of the derived in-trial PD (None when Kp, Kd were given)."""
        return self._pd_bandwidth

    def form(self) -> FeedbackForm:
        """Gp = −Kp, Gd = −Kd on top of the memory (or Gs = −K_s: u = u_k − K_s·S)."""
        return self._form

    @property
    def weight(self) -> np.ndarray:
        """The output weight: Q (n×n), or blockdiag(Q, Q_v) (2n×2n) with velocities."""
        if self.v_weight is None:
            return self.q_weight
        n = self.n
        out = np.zeros((2 * n, 2 * n))
        out[:n, :n], out[n:, n:] = self.q_weight, self.v_weight
        return out

    # -- between trials ----------------------------------------------------------------
    def bind(self, model: TrialModel) -> None:
        """Keep the trial's model; refuse, before any trial, a delay or an unaffordable horizon.

        The linearisation models no sensor or actuator delay; the update needs O(N·n²) memory.
        """
        if model.sensor_delay or model.actuator_delay:
            raise ParameterError(
                f"law {self.name!r} linearises the digital loop without delays; got sensor_delay = "
                f"{model.sensor_delay}, actuator_delay = {model.actuator_delay} (set both to 0)"
            )
        need = 8 * UPDATE_FLOATS_PER_SAMPLE_N2 * (model.grid.steps + 1) * self.n**2
        cap = storage.memory_limit()
        if need > cap:
            raise MemoryLimitError(
                f"law {self.name!r} needs about {need / 2**30:.3g} GiB for one update "
                f"({model.grid.steps + 1} samples × {self.n} joints: the linearisation and the Riccati gains, "
                f"O(N·n²)), above the limit of {cap / 2**30:.3g} GiB; use a shorter trial or a larger step "
                f"(or raise ${storage.MEMORY_LIMIT_ENV})",
                needed=need,
                limit=cap,
            )
        super().bind(model)

    def lifted(self, memory: np.ndarray, trial: Trial) -> LiftedSystem:
        """G along ``trial`` (memory u_k) on the controller's model, as the trial was simulated."""
        model = self.trial_model
        if model is None:
            raise ParameterError(
                f"law {self.name!r} linearises the finished trial and needs its TrialModel: run it through "
                "run_ilc / run_setup or a Controller, or call law.bind(TrialModel(robot, reference, grid, mode))"
            )
        if model.sensor_delay or model.actuator_delay:
            raise ParameterError(
                f"law {self.name!r} linearises the digital loop without delays; got sensor_delay = "
                f"{model.sensor_delay}, actuator_delay = {model.actuator_delay} (set both to 0)"
            )
        robot, grid = model.robot, model.grid
        if len(trial.t) != grid.steps + 1:
            raise ShapeError(f"the trial has {len(trial.t)} samples; the law was bound to {grid.steps + 1}")
        Gp, Gd = -self.Kp, -self.Kd
        if self.Ks is not None:
            if model.mode != "digital" or model.surface is None:
                raise ParameterError(
                    f"law {self.name!r} with surface_feedback linearises the digital loop only (and needs the "
                    f"run's surface in its TrialModel); got mode {model.mode!r}"
                )
            # δS = δė + φ'(e)·δe: u = u_k − K_s·S has Gp_i = −K_s·diag(φ'(e_i)), Gd = −K_s (S0 does not move).
            dphi = model.surface.at_step(grid.dt).dphi(trial.e)
            Gp = -self.Ks[None, :, :] * dphi[:, None, :]
            Gd = -self.Ks
        if model.mode == "digital":
            clipped = self.saturated(memory, trial)
            sub = model.substeps
            lin = linearise_digital(robot, trial.q, trial.v, trial.u, Gp, Gd, grid.dt, sub, saturated=clipped)
        else:
            lin = linearise_ideal(robot, trial.q, trial.v, memory, model.qd, model.vd, Gp, Gd, grid.dt)
        return LiftedSystem.of(lin, velocities=self.v_weight is not None)

    def saturated(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """Where the digital trial's command was clipped: u_i ≠ u_k,i − Kp·e_i − Kd·ė_i (relative 1e-9).

        The controller clips u to ±torque_limit; there δτ = 0, so the linearisation drops that input
        (:func:`~pdtilc_pin.linearise.linearise_digital`, ``saturated``).
        """
        if self.Ks is not None:
            raw = memory - trial.s @ self.Ks.T
        else:
            raw = memory - trial.e @ self.Kp.T - trial.edot @ self.Kd.T
        return np.abs(raw - trial.u) > 1e-9 * np.maximum(1.0, np.abs(raw))

    def output(self, trial: Trial) -> np.ndarray:
        """y_k = e (samples × n), or (e, ė) with a velocity weight."""
        return trial.e if self.v_weight is None else np.hstack([trial.e, trial.edot])

    def sample_weight(self, trial: Trial) -> np.ndarray:
        """w_i = 1 for t_i ≥ ``weight_from``, else 0: the error before it is not learned from."""
        return (np.asarray(trial.t) >= self.weight_from - 1e-12).astype(float)

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """u_{k+1} = u_k + Δu, Δu from :meth:`step` on the linearised trial; Δu = 0 before ``weight_from``.

        The memory is changed only where the error is learned from: before ``weight_from`` (where the error
        of a trial is its own, e.g. the transient from a random initial state) it stays as it is, so it
        cannot drift there trial after trial.
        """
        system = self.lifted(memory, trial)
        weight = self.sample_weight(trial)
        if self.weight_from > 0.0:
            system = system.frozen(weight == 0.0)
        return memory + self.step(system, self.output(trial), memory, weight)

    def step(
        self, system: LiftedSystem, e: np.ndarray, memory: np.ndarray, weight: np.ndarray | None = None
    ) -> np.ndarray:
        """Δu on the lifted model from the output error ``e``, the memory and the per-sample weights."""
        raise NotImplementedError

    # -- config ------------------------------------------------------------------------
    @classmethod
    def _common(cls, params: Mapping[str, Any], ctx: LawContext, path: str) -> tuple[Params, dict[str, Any]]:
        cls.check_params(params, path)
        p = Params(params, path, cls.config_keys)
        n = ctx.robot.nv
        # Without Kp/Kd or omega/zeta: the shared budget's PD (laws/budget.py), as every fair law.
        Kp, Kd = pd_gains(p, ctx)
        surface_gain = None
        if p.table.get("surface_feedback", 0):
            if p.has("Kp") or p.has("omega") or p.has("zeta"):
                raise ConfigError(f"{path}.surface_feedback replaces the PD: give it without Kp, Kd, omega, zeta")
            from .budget import FeedbackBudget

            surface_gain = FeedbackBudget.from_context(ctx).velocity_gain()
            Kp, Kd = np.zeros((n, n)), surface_gain
            ctx.notes.append(f"{cls.name} in-trial feedback: u = u_k − K_v·S (the budget's K_v on the surface)")
        bandwidth = velocity_rate(ctx, Kd)
        q_weight = p.gain("q_weight", n)
        kwargs: dict[str, Any] = {
            "Kp": Kp,
            "Kd": Kd,
            "q_weight": np.eye(n) if q_weight is None else q_weight,
            "v_weight": p.gain("v_weight", n, definite=False),
            "bandwidth": bandwidth,
            "weight_from": p.number("weight_from", 0.0, lo_open=False),
            "q_filter": p.q_filter(),
            "surface_gain": surface_gain,
        }
        return p, kwargs

    def params(self) -> dict[str, object]:
        """Gains and weights for saved metadata."""
        out: dict[str, object] = {k: getattr(self, k).tolist() for k in ("Kp", "Kd", "q_weight")}
        out["v_weight"] = None if self.v_weight is None else self.v_weight.tolist()
        out["weight_from"] = self.weight_from
        out["surface_gain"] = None if self.Ks is None else self.Ks.tolist()
        return out


class GradientILC(ModelBasedILC):
    """Gradient (adjoint) ILC: u_{k+1} = u_k − β·Gᵀ·Q·e_k with the exact line search β on the model.

    Args:
        step: the fraction of the line-search step, in (0, 2) (1: the minimum along −g; the model's
            error decreases for every value in (0, 2)).
        others: as :class:`ModelBasedILC`.

    Config (``[law] type = "gradient"``): ``step`` (default 1), ``power_iterations`` (default 0: the line
    search), ``input_scale`` (default K_p), ``q_weight``, ``v_weight``, ``weight_from``, ``Kp``, ``Kd`` (or
    ``omega``, ``zeta``; default the shared budget's PD), ``surface_feedback``, ``q_filter``, ``q_order``.

    """

    name = "gradient"
    summary = "gradient (adjoint) ILC on the trial linearised with Pinocchio's ∂ABA (matrix-free)"
    config_keys = {
        "step": ParamSpec("number", hi=2.0, doc="β = step/λ̂ (or step × the line search), in (0, 2)"),
        "input_scale": ParamSpec("gain", doc="T in Δu = −β·T²·Gᵀ·Q·e [kg·m²] (default: the mean M̄)"),
        "power_iterations": ParamSpec("integer", lo=0, lo_open=False, hi=50, doc="power iterations for λ̂"),
        **WEIGHT_SPECS,
        **FEEDBACK_SPECS,
        **Q_FILTER_SPECS,
    }
    together = (("Kp", "Kd"),)
    exclusive = (("Kp", "omega"), ("Kp", "zeta"))

    def __init__(
        self,
        Kp: Any,
        Kd: Any,
        q_weight: Any,
        v_weight: Any = None,
        *,
        step: float = 1.0,
        power_iterations: int = DEFAULT_POWER_ITERATIONS,
        input_scale: Any = None,
        **kw: Any,
    ) -> None:
        if isinstance(step, bool) or not isinstance(step, (int, float)) or not 0.0 < step < 2.0:
            raise ParameterError(f"gradient step must be a number in (0, 2), got {step!r}")
        if isinstance(power_iterations, bool) or not isinstance(power_iterations, int) or power_iterations < 0:
            raise ParameterError(f"gradient power_iterations must be an integer >= 0, got {power_iterations!r}")
        super().__init__(Kp, Kd, q_weight, v_weight, **kw)
        self.step_fraction = float(step)
        self.power_iterations = power_iterations
        self.input_scale = np.eye(self.n) if input_scale is None else gain_matrix(input_scale, "input_scale", n=self.n)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> GradientILC:
        """Weights and feedback from the config, defaults from the arm."""
        p, kwargs = cls._common(params, ctx, path)
        step = p.number("step", 1.0)
        if step >= 2.0:
            raise ConfigError(f"{path}.step must be in (0, 2), got {step!r}")
        iterations = p.table.get("power_iterations", DEFAULT_POWER_ITERATIONS)
        scale = p.gain("input_scale", ctx.robot.nv)
        if scale is None:
            scale = default_input_scale(kwargs["Kp"], ctx.masses().mean(axis=0))
            ctx.notes.append(
                "gradient input scale T = K_p (the in-trial PD's stiffness; M̄ when K_p is not definite), "
                "Δu = −β·T²·Gᵀ·Q·e"
            )
        return cls(step=step, power_iterations=iterations, input_scale=scale, **kwargs)

    def norm_estimate(self, system: LiftedSystem, iterations: int, start: np.ndarray, weight: np.ndarray) -> float:
        """λ̂ ≤ λ_max(T·GᵀQG·T) = ‖G·T‖²_Q by power iterations (a forward and an adjoint pass each) from ``start``.

        Stateless (the same trial gives the same λ̂ in any order or thread).
        """
        W, T = self.weight, self.input_scale
        x = np.array(start, dtype=float)
        lam = 0.0
        for _ in range(iterations):
            norm = float(np.linalg.norm(x))
            if not norm > 0.0:
                break
            x = x / norm
            y = system.adjoint(weight * (system.forward(x @ T.T) @ W.T)) @ T.T
            lam = float(np.sum(x * y))
            x = y
        return lam

    def step(
        self, system: LiftedSystem, e: np.ndarray, memory: np.ndarray, weight: np.ndarray | None = None
    ) -> np.ndarray:
        """Δu = −β·T²·g, g = Gᵀ·Q·e (one adjoint pass), β = step/λ̂ (power iterations), else the line search.

        β = step/λ̂ contracts every direction of T·GᵀQG·T whose eigenvalue λ < 2·λ̂/step; the model's new
        error e − β·G·d, d = T²·g (one forward pass), is checked, and when it would grow (λ̂ too low) or
        with ``power_iterations = 0``, β = step·gᵀd/‖G·d‖²_Q (the exact line search, which never increases it).
        """
        W, T = self.weight, self.input_scale
        w = np.ones((len(e), 1)) if weight is None else np.asarray(weight, dtype=float)[:, None]
        g = system.adjoint(w * (e @ W.T))
        d = g @ (T @ T).T
        Gd = system.forward(d)
        curvature = float(np.sum(w * Gd * (Gd @ W.T)))
        gd = float(np.sum(g * d))
        if not curvature > 0.0:
            return np.zeros_like(memory)
        if self.power_iterations:
            lam = self.norm_estimate(system, self.power_iterations, g @ T.T, w)
            if lam > 0.0:
                beta = self.step_fraction / lam
                # ‖e − β·G·d‖²_Q − ‖e‖²_Q = −2β·gᵀd + β²·‖G·d‖²_Q
                if beta * curvature < 2.0 * gd:
                    return -beta * d
        return -self.step_fraction * gd / curvature * d

    def params(self) -> dict[str, object]:
        """Weights, feedback and the step fraction."""
        return {
            **super().params(),
            "step": self.step_fraction,
            "power_iterations": self.power_iterations,
            "input_scale": self.input_scale.tolist(),
        }


class NormOptimalILC(ModelBasedILC):
    """Norm-optimal ILC: u_{k+1} = argmin ‖e_{k+1}‖²_Q + ‖u_{k+1} − u_k‖²_R + ‖u_{k+1}‖²_S on the linearised trial.

    Args:
        r_weight: R (n×n, positive definite) [1/(N·m)²]; s_weight: S (positive semi-definite) or None.
        others: as :class:`ModelBasedILC`.

    Config (``[law] type = "norm_optimal"``): ``r_weight`` (or ``bandwidth`` [Hz], default the loop's
    ω_b/(2π), at least 5: R = (K_p + ω_r²·M̄)⁻²), ``s_weight``, ``q_weight``, ``v_weight``, ``weight_from``,
    ``Kp``, ``Kd`` (or ``omega``, ``zeta``; default the shared budget's PD), ``surface_feedback``,
    ``q_filter``, ``q_order``.

    """

    name = "norm_optimal"
    summary = "norm-optimal ILC on the trial linearised with Pinocchio's ∂ABA (Riccati sweep, no lifted matrix)"
    config_keys = {
        "r_weight": GAIN,
        "s_weight": SEMIDEFINITE,
        "bandwidth": ParamSpec("number", doc="learning bandwidth f_r [Hz] of the default R"),
        **WEIGHT_SPECS,
        **FEEDBACK_SPECS,
        **Q_FILTER_SPECS,
    }
    together = (("Kp", "Kd"),)
    exclusive = (("Kp", "omega"), ("Kp", "zeta"), ("r_weight", "bandwidth"))

    def __init__(
        self, Kp: Any, Kd: Any, q_weight: Any, r_weight: Any, v_weight: Any = None, *, s_weight: Any = None, **kw: Any
    ) -> None:
        super().__init__(Kp, Kd, q_weight, v_weight, **kw)
        self.r_weight = gain_matrix(r_weight, "r_weight", n=self.n)
        self.s_weight = None if s_weight is None else gain_matrix(s_weight, "s_weight", definite=False, n=self.n)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> NormOptimalILC:
        """Weights and feedback from the config; R from the mean inertia unless given."""
        p, kwargs = cls._common(params, ctx, path)
        n = ctx.robot.nv
        r_weight = p.gain("r_weight", n)
        if r_weight is None:
            bandwidth = p.number("bandwidth", default_bandwidth(kwargs["bandwidth"]))
            r_weight = default_input_weight(ctx.masses().mean(axis=0), bandwidth, kwargs["Kp"])
            ctx.notes.append(
                f"norm_optimal R = (K_p + ω_r²·M̄)⁻², ω_r = 2π·{bandwidth:.4g} Hz, M̄ the mean M(q) of the run"
            )
        return cls(r_weight=r_weight, s_weight=p.gain("s_weight", n, definite=False), **kwargs)

    def step(
        self, system: LiftedSystem, e: np.ndarray, memory: np.ndarray, weight: np.ndarray | None = None
    ) -> np.ndarray:
        """Δu by the Riccati sweep and the forward pass."""
        return system.norm_optimal(e, memory, self.weight, self.r_weight, self.s_weight, weight)

    def params(self) -> dict[str, object]:
        """Weights and feedback."""
        out = {**super().params(), "r_weight": self.r_weight.tolist()}
        out["s_weight"] = None if self.s_weight is None else self.s_weight.tolist()
        return out
