"""Computed torque plus the learning update of ``realisable`` (CT+ILC): the fair partner of a model-based law.

A law with the nominal inverse dynamics in its loop is computed torque plus a correction; what the
correction buys is measured against computed torque with the same correction::

    inside trial k:     u = m_k(t) + M̂(q)·(q̈_d − Kd·ė − Kp·e) + ĥ(q, q̇)
    between trials:     m_{k+1} = Q( (1 − γ)·m_k + γ·(u_k − RNEA_M̂(q_k, q̇_k, q̈_k)) )
                                = Q( m_k − γ·M̂(q_k)·(ë_k + Kd·ė_k + Kp·e_k) )      (u_k unsaturated)

(the update of :class:`~.realisable.RealisablePTILC`, :func:`~.realisable.model_residual`): the
memory learns what the model does not explain (disturbance, payload) along the last trial; with the
computed-torque loop this is the model-inverse learning gain M̂·(s² + Kd·s + Kp). Convergence:
ρ(I − γ·M̂·M⁻¹) < 1 (|1 − γ| on an exact model).

Tuning rule (default): Kp, Kd of ``computed_torque`` from the shared budget (:mod:`.budget`:
Kd = ω_b, Kp = (ω_b/2)²), γ = 1, Q-filter 5 Hz (as ``realisable``). ``gamma = 0`` is computed torque.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import ParameterError, ShapeError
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
    gain_matrix,
    model_rate_contraction,
)
from .pd import pd_gains, velocity_rate
from .realisable import model_residual

if TYPE_CHECKING:
    from ..robot import Robot
    from ..trial import Trial

__all__ = ["ComputedTorqueILC"]

DEFAULT_Q_FILTER_HZ = 5.0
DEFAULT_Q_FILTER = QFilter(DEFAULT_Q_FILTER_HZ)
"""Default Q-filter cutoff [Hz] (as ``realisable``)."""


class ComputedTorqueILC(LearningLaw):
    """u = m + M̂·(q̈_d − Kd·ė − Kp·e) + ĥ; m_{k+1} = Q((1 − γ)·m_k + γ·(u_k − RNEA_M̂(q_k, q̇_k, q̈_k))).

    Args:
        robot: the controller's model.
        Kp, Kd: acceleration-level gains [1/s², 1/s] (symmetric positive definite, or vectors).
        gamma: learning rate γ in [0, 2) (0: computed torque, no learning).
        q_filter: zero-phase Q-filter (default 5 Hz; None: none).

    Config (``[law] type = "ct_ilc"``): ``Kp``, ``Kd`` (or ``omega``/``zeta``; none: the budget),
    ``gamma`` (default 1), ``q_filter`` [Hz] (default 5), ``q_order``.

    """

    name = "ct_ilc"
    summary = "computed torque + the realisable law's learning update (CT+ILC, model in the loop)"
    rho_label = "ρ(I − γ·M̂·M⁻¹)"
    config_keys = {
        "Kp": GAIN,
        "Kd": GAIN,
        "omega": POSITIVE,
        "zeta": POSITIVE,
        "gamma": ParamSpec("number", lo=0.0, lo_open=False, hi=2.0, doc="learning rate γ in [0, 2)"),
        **Q_FILTER_SPECS,
    }
    together = (("Kp", "Kd"),)
    exclusive = (("Kp", "omega"), ("Kp", "zeta"))

    def __init__(
        self, robot: Robot, Kp: Any, Kd: Any, *, gamma: float = 1.0, q_filter: QFilter | None = DEFAULT_Q_FILTER
    ) -> None:
        n = robot.nv
        self.Kp, self.Kd = gain_matrix(Kp, "Kp", n=n), gain_matrix(Kd, "Kd", n=n)
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 <= gamma < 2.0:
            raise ParameterError(f"learning rate gamma must lie in [0, 2) (0: learning off), got {gamma!r}")
        super().__init__(n, q_filter)
        self.robot, self.gamma = robot, float(gamma)
        self.delay = 0
        """The loop's delay d [periods] the update aligns for (:func:`~.realisable.model_residual`)."""
        self._data = robot.model.createData()
        self._form = FeedbackForm.build(n, model=True, Cp=-self.Kp, Cd=-self.Kd)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> ComputedTorqueILC:
        """Feedback as for ``computed_torque`` (the budget by default), γ and the Q-filter from the config."""
        cls.check_params(params, path)
        p = Params(params, path, cls.config_keys)
        Kp, Kd = pd_gains(p, ctx, scaled=False)
        gamma = p.number("gamma", 1.0, lo=0.0, lo_open=False)
        if not gamma < 2.0:
            raise ParameterError(f"{path}.gamma must lie in [0, 2), got {gamma!r}")
        q_filter = p.q_filter() if p.has("q_filter") else QFilter(DEFAULT_Q_FILTER_HZ, int(params.get("q_order", 2)))
        law = cls(ctx.robot, Kp, Kd, gamma=gamma, q_filter=q_filter)
        law.delay = int(ctx.delay)
        law._bandwidth = velocity_rate(ctx, Kd, scaled=False)
        return law

    def form(self) -> FeedbackForm:
        """The model term with Cp = −Kp, Cd = −Kd on top of the memory."""
        return self._form

    @property
    def model_use(self) -> str:
        """``feedforward``: the nominal inverse dynamics in the loop."""
        return "feedforward"

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """(1 − γ)·m_k + γ·(u_k − RNEA_M̂(q_k, q̇_k, q̈_k)) (:func:`~.realisable.model_residual`)."""
        if memory.shape != trial.u.shape:
            raise ShapeError(f"memory {memory.shape} and trial {trial.u.shape} differ in shape")
        residual = model_residual(self.robot, self._data, trial, shift=self.delay)
        return (1.0 - self.gamma) * memory + self.gamma * residual

    def rho_matrix(self) -> np.ndarray | None:
        """Any SPD R: with M̂ = M the factor is |1 − γ| whatever μ."""
        if self.gamma == 0.0:
            return None  # learning off: no trial-to-trial factor
        return np.eye(self.n)

    def plant_contraction(self, model_mass: np.ndarray, plant_mass: np.ndarray) -> np.ndarray | None:
        """ρ(I − γ·M̂·M⁻¹) with the plant's M (:func:`~.base.model_rate_contraction`); None when learning is off."""
        if self.gamma == 0.0:
            return None
        return model_rate_contraction(self.gamma, model_mass, plant_mass, None)

    def contraction(self, mu: np.ndarray) -> np.ndarray:
        """ρ(I − γ·M̂·M⁻¹) with M̂ = M (the controller's model): |1 − γ| at every sample."""
        return np.full(np.shape(mu)[:-1], abs(1.0 - self.gamma))

    def params(self) -> dict[str, object]:
        """Gains for saved metadata."""
        return {"Kp": self.Kp.tolist(), "Kd": self.Kd.tolist(), "gamma": self.gamma}
