"""Arimoto-type ILC with the textbook learning gain: the inverse of the nominal closed loop.

With the PD feedback of ``arimoto`` in the loop, trial k obeys (linearised, one configuration)
(M·s² + Kd·s + Kp)·e_k = m_k − m*, m* the torque that tracks q_d. The learning gain that inverts
this closed loop with the controller's model M̂ is the textbook choice::

    u_k(t)     = m_k(t) − Kp·e_k(t) − Kd·ė_k(t)                        (feedback inside trial k)
    m_{k+1}(t) = Q( m_k(t) − γ·[M̂(q_k)·ë_k(t) + Kd·ė_k(t) + Kp·e_k(t)] )  (update between trials)

with ë_k the central difference of the stored ė_k (non-causal: exact between trials). Against an
exact model m_{k+1} − m* = (1 − γ)·(m_k − m*) + O(nonlinearity), so γ = 1 learns in one trial where
the linearisation holds; with a plant M ≠ M̂ the factor is ρ(I − γ·M̂·M⁻¹) at every frequency.
The model enters the update only (``model_use = "update"``): the feedback is model-free.

Tuning rule (default): Kp, Kd from the shared budget (:mod:`.budget`, as ``arimoto`` and ``pd``),
γ = 1, Q-filter 5 Hz (as ``realisable``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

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

if TYPE_CHECKING:
    from ..robot import Robot
    from ..trial import Trial

__all__ = ["ArimotoInverseILC"]

DEFAULT_Q_FILTER_HZ = 5.0
DEFAULT_Q_FILTER = QFilter(DEFAULT_Q_FILTER_HZ)
"""Default Q-filter cutoff [Hz]."""


class ArimotoInverseILC(LearningLaw):
    """m_{k+1} = Q(m_k − γ·(M̂·ë_k + Kd·ė_k + Kp·e_k)) with PD feedback u = m − Kp·e − Kd·ė.

    Args:
        robot: the controller's model (M̂ in the update).
        Kp, Kd: PD feedback [N·m/rad], [N·m·s/rad] (symmetric positive definite, or vectors).
        gamma: learning rate γ in [0, 2) (0: learning off).
        q_filter: zero-phase Q-filter (default 5 Hz; None: none).

    Config (``[law] type = "arimoto_inverse"``): ``Kp``, ``Kd`` (or ``omega``/``zeta``; none: the budget),
    ``gamma`` (default 1), ``q_filter`` [Hz] (default 5), ``q_order``.

    """

    name = "arimoto_inverse"
    summary = "Arimoto ILC with the model-inverse learning gain M̂s² + Kd·s + Kp (PD feedback, model in the update)"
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
        self._data = robot.model.createData()
        self._form = FeedbackForm.build(n, Gp=-self.Kp, Gd=-self.Kd)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> ArimotoInverseILC:
        """Feedback as for ``pd`` (the budget by default), γ and the Q-filter from the config."""
        cls.check_params(params, path)
        p = Params(params, path, cls.config_keys)
        Kp, Kd = pd_gains(p, ctx)
        gamma = p.number("gamma", 1.0, lo=0.0, lo_open=False)
        if not gamma < 2.0:
            raise ParameterError(f"{path}.gamma must lie in [0, 2), got {gamma!r}")
        q_filter = p.q_filter() if p.has("q_filter") else QFilter(DEFAULT_Q_FILTER_HZ, int(params.get("q_order", 2)))
        law = cls(ctx.robot, Kp, Kd, gamma=gamma, q_filter=q_filter)
        law._bandwidth = velocity_rate(ctx, Kd)
        return law

    def form(self) -> FeedbackForm:
        """Gp = −Kp, Gd = −Kd on top of the memory."""
        return self._form

    @property
    def model_use(self) -> str:
        """``update``: M̂ in the learning gain only (``none`` when γ = 0)."""
        return "update" if self.gamma > 0.0 else "none"

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """m_k − γ·(M̂(q_k)·ë_k + Kd·ė_k + Kp·e_k), ë_k the central difference of the stored ė_k."""
        if memory.shape != trial.u.shape:
            raise ShapeError(f"memory {memory.shape} and trial {trial.u.shape} differ in shape")
        dt = float(trial.t[1] - trial.t[0])
        eddot = np.gradient(trial.edot, dt, axis=0)
        closed = trial.e @ self.Kp.T + trial.edot @ self.Kd.T
        model, data = self.robot.model, self._data
        for i, q in enumerate(trial.q):
            m = pin.crba(model, data, q)
            closed[i] += (np.triu(m) + np.triu(m, 1).T) @ eddot[i]
        return memory - self.gamma * closed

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
