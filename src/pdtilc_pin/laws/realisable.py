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

which is |1 − γ| < 1 for an exact model (0 < γ < 2). As a digital controller with period Tc and a
total sensor + actuator delay of d periods it also needs every eigenvalue μa of M⁻¹·Ka below 1
(the neutral-type loop) and ``Tc·μs < 2·sin(π / (2·(2d + 1)))`` for μs the eigenvalues of
(M + Ka)⁻¹·Ks (the sampled S-loop S_(i+1) = S_i − Tc·μs·S_(i−d)). See docs/digital.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError, ShapeError
from .base import GAIN, Q_FILTER_SPECS, FeedbackForm, LawContext, LearningLaw, Params, ParamSpec, QFilter, gain_matrix

if TYPE_CHECKING:
    from ..robot import Robot
    from ..simulate import Trial

__all__ = ["RealisablePTILC", "sampled_loop_bound"]

DEFAULT_GAMMA = 1.0
"""Default learning rate γ (ρ = |1 − γ| = 0 on an exact model)."""
DEFAULT_LOOP_GAIN = 0.3
"""Default Tc·max μs: below 2·sin(π/10) ≈ 0.618, the bound for 2 periods of delay."""
DEFAULT_Q_FILTER_HZ = 10.0
"""Default cutoff of the Q-filter [Hz]: the memory must not integrate noise."""
DEFAULT_Q_FILTER = QFilter(DEFAULT_Q_FILTER_HZ)


def sampled_loop_bound(delay: int) -> float:
    """The largest stable Tc·μs of S_(i+1) = S_i − Tc·μs·S_(i−d): 2·sin(π / (2·(2d + 1)))."""
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
        raise ParameterError(f"delay must be an integer >= 0 [periods], got {delay!r}")
    return 2.0 * math.sin(math.pi / (2.0 * (2 * delay + 1)))


class RealisablePTILC(LearningLaw):
    """Realisable predefined-time ILC: u = m − Ks·S − Ka·Ṡ; m_(k+1) = Q((1 − γ)·m_k + γ·(u_k − M̂·ë_k)).

    Args:
        robot: the controller's model (M̂ in the update).
        Ks: feedback gain on S [N·m·s/rad] (symmetric positive definite, or a vector).
        Ka: feedback gain on Ṡ [N·m·s²/rad] (positive semi-definite; every eig(M⁻¹·Ka) < 1).
        gamma: learning rate γ, 0 < γ < 2.
        q_filter: the zero-phase Q-filter (default 10 Hz; None disables it).
        feedforward: add the nominal inverse dynamics M̂(q)·q̈_d + ĥ(q, q̇) at the measured state
            (default); False: model-free feedback (M̂ then only enters the update).

    Config (``[law] type = "realisable"``): ``Ks`` (or ``loop_gain`` = Tc·max eig(M⁻¹·Ks), default
    0.3, with Ks_ii ∝ 1/max_q (M⁻¹)_ii, the smallest effective inertia of joint i), ``Ka`` (default
    0), ``gamma`` (default 1), ``feedforward`` (1 or 0, default 1), ``q_filter`` [Hz] (default 10),
    ``q_order``.

    """

    name = "realisable"
    summary = "realisable predefined-time ILC: PD on S in the trial, D-type learning on S between trials"
    rho_label = "ρ(I − γ·(M̂ + Ka)·(M + Ka)⁻¹)"
    rho_uses_mass = False  # |1 − γ| with M̂ = M (contraction)
    config_keys = {
        "Ks": GAIN,
        "Ka": GAIN,
        "gamma": ParamSpec("number", lo=0.0, hi=2.0, doc="learning rate γ in (0, 2)"),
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
    ) -> None:
        n = robot.nv
        self.Ks = gain_matrix(Ks, "Ks", n=n)
        self.Ka = np.zeros((n, n)) if Ka is None else gain_matrix(Ka, "Ka", definite=False, n=n)
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 < gamma < 2.0:
            raise ParameterError(f"learning rate gamma must lie in (0, 2), got {gamma!r}")
        super().__init__(n, q_filter)
        self.robot, self.gamma, self.feedforward = robot, float(gamma), bool(feedforward)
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
        gamma = p.number("gamma", DEFAULT_GAMMA)
        if not gamma < 2.0:
            raise ParameterError(f"{path}.gamma must lie in (0, 2), got {gamma!r}")
        q_filter = p.q_filter() if p.has("q_filter") else QFilter(DEFAULT_Q_FILTER_HZ, int(params.get("q_order", 2)))
        Ks = p.gain("Ks", n)
        if Ks is None:
            loop = p.number("loop_gain", DEFAULT_LOOP_GAIN)
            masses = ctx.masses() + (np.zeros((n, n)) if Ka is None else Ka)
            # Per joint the smallest effective inertia 1/max (M + Ka)⁻¹_ii, then one scale so that
            # max eig((M + Ka)⁻¹·Ks) = loop_gain / Tc over the visited configurations.
            inverse = np.linalg.inv(masses)
            d = 1.0 / inverse[:, np.arange(n), np.arange(n)].max(axis=0)
            scale = np.sqrt(d)
            mu_max = np.linalg.eigvalsh(inverse * scale[None, :, None] * scale[None, None, :]).max()
            Ks = np.diag(d * loop / (ctx.dt * mu_max))
            ctx.notes.append(
                f"realisable law: Ks = diag({', '.join(f'{x:.4g}' for x in np.diag(Ks))}) "
                f"(Tc·max eig(M⁻¹·Ks) = {loop:g} at Tc = {ctx.dt:g} s), γ = {gamma:g}, "
                f"Q-filter {q_filter.cutoff_hz if q_filter else 'none'} Hz"
            )
        feedforward = bool(params.get("feedforward", 1))
        return cls(ctx.robot, Ks, Ka, gamma=gamma, q_filter=q_filter, feedforward=feedforward)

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
        dt = float(trial.t[1] - trial.t[0])
        eddot = np.gradient(trial.edot, dt, axis=0)
        target = np.array(trial.u, dtype=float)
        model, data = self.robot.model, self._data
        if self.feedforward:
            # q̈_k = q̈_d + ë_k: q̈_d from the stored q̇ − ė (= q̇_d), differentiated like ė.
            qdd = np.gradient(trial.v - trial.edot, dt, axis=0) + eddot
            for i, (q, v) in enumerate(zip(trial.q, trial.v)):
                target[i] -= pin.rnea(model, data, q, v, qdd[i])
        else:
            for i, q in enumerate(trial.q):
                m = pin.crba(model, data, q)
                target[i] -= (np.triu(m) + np.triu(m, 1).T) @ eddot[i]
        return (1.0 - self.gamma) * memory + self.gamma * target

    def rho_matrix(self) -> np.ndarray:
        """Any SPD R: with M̂ = M (the model the trial saw) the factor does not depend on μ (see contraction)."""
        return np.eye(self.n)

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
