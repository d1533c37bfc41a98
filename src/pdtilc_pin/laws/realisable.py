"""A realisable predefined-time PD-type ILC: the paper's surface S, convergence from the update.

The paper's law feeds the current q̈ back with gain H2 and needs every μ = eig(M⁻¹·H2) > 2;
a sampled controller knows q̈ only from past samples, and then that loop has roots with
Re s = ln(μ)/Tc: it diverges within a few periods. This law keeps S, its predefined time Ts
and S(0) = 0, makes the q̈ feedback weak and stabilising, and takes the convergence from the
learning update instead, where the whole previous trial is known::

    inside trial k+1:   u = m_(k+1)(t) + f̂ − Ks·S − Ka·Ṡ          (Ṡ = q̈̂ + R; Ka = 0 by default)
    between trials:     m_(k+1) = Q( (1 − γ)·m_k + γ·(u_k − f̂_k − M̂(q_k)·ë_k) )
                               = Q( m_k − γ·[M̂(q_k)·ë_k + Ka·Ṡ_k + Ks·S_k] )   (unsaturated u_k)

with f̂ = M̂(q)·q̈_d + ĥ(q, q̇) the nominal inverse dynamics at the measured state (``feedforward``,
the default; f̂ = 0 without),
u_k the applied (saturated) torque, ë_k, Ṡ_k central differences of the stored ė_k, S_k
(non-causal, exact between trials), M̂
the controller's model and Q the zero-phase Q-filter. The D-part acts on ë, not on Ṡ = ë + φ'(e)·ė
+ α·w: φ'(e) ~ |e|^(−λ) is unbounded near e = 0, and learning it makes the iteration unstable once
the error is small (measured on UR5: from 1e-6 rad the error grew ×5 per trial). With γ = 1 and an
exact model the update gives m_(k+1) = M(q_k)·q̈_d + h(q_k, q̇_k) − d, the inverse dynamics along
trial k. Convergence (the analogue of Theorem 3, with B = M⁻¹ of the plant): the memory error
contracts when

    ρ( I − γ·(M̂ + Ka)·(M + Ka)⁻¹ ) < 1     along the trajectory,

which is |1 − γ| < 1 for an exact model (0 < γ < 2), and ρ(I − γ·M̂·M⁻¹) with a payload (measured
0.45 on the paper's arm, 0.51 on UR5 for 20 % of the arm's mass, γ = 1). As a digital controller with
period Tc and a total sensor + actuator delay of d periods the sampled S-loop must be stable for every
slope a = φ'·Tc the surface reaches: :func:`~.sampled_loop.s_loop_condition`, checked before trial 1;
the default Ks comes from the shared :class:`~.budget.FeedbackBudget` (loop gain min(0.3, ½·exact
bound)). See docs/digital.md.

Tuning rule: Ks = the budget's K_v (same bandwidth as every other fair law), Ka = 0, γ = 1, Q = 5 Hz.
Ablations: ``gamma = 0`` (learning off: computed-torque-like feedforward + PD on S only) and
``feedforward = 0`` (model only in the update).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError, ShapeError
from .base import (
    GAIN,
    Q_FILTER_SPECS,
    FeedbackForm,
    LawContext,
    LearningLaw,
    Params,
    ParamSpec,
    QFilter,
    gain_matrix,
    model_rate_contraction,
)
from .budget import FeedbackBudget
from .sampled_loop import DEFAULT_LOOP_GAIN, filter_weight, s_loop_condition

if TYPE_CHECKING:
    from ..robot import Robot
    from ..trial import Trial

__all__ = ["DEFAULT_LOOP_GAIN", "RealisablePTILC", "model_residual", "sampled_loop_bound"]

DEFAULT_GAMMA = 1.0
"""Default learning rate γ (ρ = |1 − γ| = 0 on an exact model)."""
DEFAULT_Q_FILTER_HZ = 5.0
"""Default cutoff of the Q-filter [Hz]. Measured (benchmarks/drift_study.py, UR5, 20 % payload, noise 1e-4,
40 trials): with 10 Hz the floor rose from 8.7e-5 to 1.9e-4 rad (the memory integrates noise between 5 and
10 Hz through the mismatched loop); with 5 Hz it stays within 1.1× its best, converging as fast."""
DEFAULT_Q_FILTER = QFilter(DEFAULT_Q_FILTER_HZ)


def sampled_loop_bound(delay: int) -> float:
    """The largest stable Tc·μs of S_(i+1) = S_i − Tc·μs·S_(i−d): 2·sin(π / (2·(2d + 1))).

    The surface's slope a = φ'·Tc → 0 limit only; the exact region is :mod:`.sampled_loop`'s.
    """
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
        raise ParameterError(f"delay must be an integer >= 0 [periods], got {delay!r}")
    return 2.0 * math.sin(math.pi / (2.0 * (2 * delay + 1)))


def model_residual(robot: Robot, data: Any, trial: Trial, *, full: bool = True, shift: int = 0) -> np.ndarray:
    """u_k − RNEA_M̂(q_k, q̇_k, q̈_k) (``full``) or u_k − M̂(q_k)·ë_k, samples × n [N·m], on the stored trial.

    q̈_k = q̈_d + ë_k with ë_k the central difference of the stored ė_k and q̈_d that of q̇ − ė
    (= q̇_d), so the non-causal derivatives are exact between trials up to O(dt²). ``shift`` = d,
    the loop's delay [periods]: the torque commanded at sample i reached the plant in the state
    measured at sample i + d, so row i is paired with the measured state of row i + d (the last d
    rows with the last state). Without it the residual of a delayed loop holds u̇·d·Tc of
    misalignment, which the memory integrates from trial to trial (measured: the paper's arm,
    noise-free, d = 1, max |e| grew from 1.7e-4 to 7.8e-2 rad over 30 trials).
    """
    dt = float(trial.t[1] - trial.t[0])
    idx = np.minimum(np.arange(len(trial.t)) + int(shift), len(trial.t) - 1)
    eddot = np.gradient(trial.edot, dt, axis=0)[idx]
    target = np.array(trial.u, dtype=float)
    model = robot.model
    qs, vs = trial.q[idx], trial.v[idx]
    if full:
        qdd = np.gradient(trial.v - trial.edot, dt, axis=0)[idx] + eddot
        for i, (q, v) in enumerate(zip(qs, vs)):
            target[i] -= pin.rnea(model, data, q, v, qdd[i])
    else:
        lower = np.tril_indices(model.nv, -1)  # crba fills the upper triangle; mirror it
        for i, q in enumerate(qs):
            m = np.array(pin.crba(model, data, q))
            m[lower] = m.T[lower]
            target[i] -= m @ eddot[i]
    return target


class RealisablePTILC(LearningLaw):
    """Realisable predefined-time ILC: u = m − Ks·S − Ka·Ṡ; m_(k+1) = Q((1 − γ)·m_k + γ·(u_k − M̂·ë_k)).

    Args:
        robot: the controller's model (M̂ in the update).
        Ks: feedback gain on S [N·m·s/rad] (symmetric positive definite, or a vector).
        Ka: feedback gain on Ṡ [N·m·s²/rad] (positive semi-definite; every eig(M⁻¹·Ka) < 1).
        gamma: learning rate γ, 0 ≤ γ < 2 (0: learning off, the ablation).
        q_filter: the zero-phase Q-filter (default 10 Hz; None disables it).
        feedforward: add the nominal inverse dynamics M̂(q)·q̈_d + ĥ(q, q̇) at the measured state
            (default); False: model-free feedback (M̂ then only enters the update).
        delay: the loop's sensor + actuator delay d [periods]: the update pairs the torque of
            sample i with the state measured at i + d (:func:`model_residual`).

    Config (``[law] type = "realisable"``): ``Ks`` (or ``loop_gain`` = Tc·max eig((M + Ka)⁻¹·Ks);
    default: the shared budget's, :class:`~.budget.FeedbackBudget`), ``Ka`` (default 0), ``gamma``
    (default 1; 0 turns learning off), ``feedforward`` (1 or 0, default 1), ``q_filter`` [Hz]
    (default 5), ``q_order``.

    """

    name = "realisable"
    summary = "realisable predefined-time ILC: PD on S in the trial, D-type learning on S between trials"
    rho_label = "ρ(I − γ·(M̂ + Ka)·(M + Ka)⁻¹)"
    rho_uses_mass = False  # |1 − γ| with M̂ = M (contraction)
    config_keys = {
        "Ks": GAIN,
        "Ka": GAIN,
        "gamma": ParamSpec("number", lo=0.0, lo_open=False, hi=2.0, doc="learning rate γ in [0, 2) (0: off)"),
        "loop_gain": ParamSpec("number", lo=0.0, hi=2.0, doc="Tc·max eig(M⁻¹·Ks)"),
        "feedforward": ParamSpec("integer", lo=0, lo_open=False, hi=1, doc="1: add M̂·q̈_d + ĥ; 0: model-free"),
        **Q_FILTER_SPECS,
    }
    exclusive = (("Ks", "loop_gain"),)

    def __init__(
        self,
        robot: Robot,
        Ks: Any,
        Ka: Any = None,
        *,
        gamma: float = DEFAULT_GAMMA,
        q_filter: QFilter | None = DEFAULT_Q_FILTER,
        feedforward: bool = True,
        delay: int = 0,
    ) -> None:
        n = robot.nv
        self.Ks = gain_matrix(Ks, "Ks", n=n)
        self.Ka = np.zeros((n, n)) if Ka is None else gain_matrix(Ka, "Ka", definite=False, n=n)
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 <= gamma < 2.0:
            raise ParameterError(f"learning rate gamma must lie in [0, 2) (0: learning off), got {gamma!r}")
        super().__init__(n, q_filter)
        self.robot, self.gamma, self.feedforward = robot, float(gamma), bool(feedforward)
        self._slope: float | None = None
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
            raise ParameterError(f"delay must be an integer >= 0 [periods], got {delay!r}")
        self.delay = int(delay)
        self._data = robot.model.createData()
        zero = np.zeros((n, n))
        self._form = FeedbackForm(
            Gs=-self.Ks, Gr=-self.Ka, Gp=zero, Gd=zero, K=-self.Ka, model=self.feedforward, Cp=zero, Cd=zero
        )

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> RealisablePTILC:
        """Gains from the config, or Ks from ``loop_gain`` and the control period ``ctx.dt``."""
        cls.check_params(params, path)
        p = Params(params, path, cls.config_keys)
        n = ctx.robot.nv
        Ka = p.gain("Ka", n, definite=False)
        gamma = p.number("gamma", DEFAULT_GAMMA, lo=0.0, lo_open=False)
        if not gamma < 2.0:
            raise ParameterError(f"{path}.gamma must lie in [0, 2), got {gamma!r}")
        q_filter = p.q_filter() if p.has("q_filter") else QFilter(DEFAULT_Q_FILTER_HZ, int(params.get("q_order", 2)))
        Ks = p.gain("Ks", n)
        budget = None
        if Ks is None:
            loop = p.number("loop_gain", 0.0) if p.has("loop_gain") else None
            budget = FeedbackBudget.from_context(ctx, loop_gain=loop, Ka=Ka)
            Ks = budget.velocity_gain()
            ctx.notes.append(
                f"realisable law: Ks = diag({', '.join(f'{x:.4g}' for x in np.diag(Ks))}) "
                f"(Tc·max eig((M + Ka)⁻¹·Ks) = {budget.loop_gain:.4g} at Tc = {ctx.dt:g} s, delay {ctx.delay}), "
                f"γ = {gamma:g}, Q-filter {q_filter.cutoff_hz if q_filter else 'none'} Hz"
            )
        feedforward = bool(params.get("feedforward", 1))
        law = cls(ctx.robot, Ks, Ka, gamma=gamma, q_filter=q_filter, feedforward=feedforward, delay=int(ctx.delay))
        law._sized(ctx, budget)
        return law

    def _sized(self, ctx: LawContext, budget: FeedbackBudget | None) -> None:
        """Remember the bandwidth and the worst slope for the reports and the pre-trial check."""
        self._slope = ctx.slope
        if budget is not None:
            self._bandwidth = budget.bandwidth
        else:
            masses = ctx.masses() + self.Ka
            self._bandwidth = float(np.max(np.linalg.eigvals(np.linalg.solve(masses, self.Ks)).real))

    @property
    def model_use(self) -> str:
        """``feedforward`` with f̂; without it ``update`` (M̂ in the update), or ``none`` when γ = 0."""
        if self.feedforward:
            return "feedforward"
        return "update" if self.gamma > 0.0 else "none"

    def digital_condition(
        self, mass: np.ndarray, period: float, *, delay: int = 0, acceleration: str = "difference", cutoff: float = 50.0
    ) -> str | None:
        """The exact sampled S-loop condition (:func:`~.sampled_loop.s_loop_condition`) at M."""
        from ..surface import DEFAULT_STEP_GAIN

        slope = DEFAULT_STEP_GAIN if self._slope is None else self._slope
        beta = filter_weight(acceleration, cutoff, period)
        return s_loop_condition(mass, self.Ks, self.Ka, period, delay=delay, beta=beta, a_max=slope)

    def form(self) -> FeedbackForm:
        """Gs = −Ks, Gr = K = −Ka: u = m − Ks·S − Ka·(R + q̈)."""
        return self._form

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """(1 − γ)·m_k + γ·(u_k − M̂(q_k)·ë_k − f̂_k), ë_k the central difference of the stored ė_k.

        f̂_k = M̂(q_k)·q̈_d + ĥ(q_k, q̇_k) with the feedforward (so u_k − M̂·ë_k − f̂_k = u_k − RNEA(q_k, q̇_k,
        q̈_k), q̈_k = q̈_d + ë_k), 0 without. Unsaturated, u_k = m_k + f̂_k − Ks·S_k − Ka·Ṡ_k and this is
        m_k − γ·(M̂·ë_k + Ka·Ṡ_k + Ks·S_k); with the applied, saturated u_k it does not wind up.
        """
        if memory.shape != trial.u.shape:
            raise ShapeError(f"memory {memory.shape} and trial {trial.u.shape} differ in shape")
        target = model_residual(self.robot, self._data, trial, full=self.feedforward, shift=self.delay)
        return (1.0 - self.gamma) * memory + self.gamma * target

    def rho_matrix(self) -> np.ndarray | None:
        """Any SPD R: with M̂ = M (the model the trial saw) the factor does not depend on μ (see contraction)."""
        if self.gamma == 0.0:
            return None  # learning off: no trial-to-trial factor
        return np.eye(self.n)

    def plant_contraction(self, model_mass: np.ndarray, plant_mass: np.ndarray) -> np.ndarray | None:
        """ρ(I − γ·M̂·M⁻¹) with the plant's M (:func:`~.base.model_rate_contraction`); None when learning is off."""
        if self.gamma == 0.0:
            return None
        return model_rate_contraction(self.gamma, model_mass, plant_mass, self.Ka)

    def contraction(self, mu: np.ndarray) -> np.ndarray:
        """ρ(I − γ·(M̂ + Ka)·(M + Ka)⁻¹) with M̂ = M: the operator is (1 − γ)·I, so ρ = |1 − γ| at every sample.

        Against a plant that differs from the model the condition is in docs/digital.md.
        """
        return np.full(np.shape(mu)[:-1], abs(1.0 - self.gamma))

    def convergence_hint(self) -> str:
        """γ in (0, 2) on a good model."""
        return "keep gamma in (0, 2) and the model close to the plant"

    def params(self) -> dict[str, object]:
        """Gains for saved metadata."""
        return {"Ks": self.Ks.tolist(), "Ka": self.Ka.tolist(), "gamma": self.gamma, "feedforward": self.feedforward}
