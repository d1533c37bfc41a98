"""What ``arimoto_inverse`` and ``ct_ilc`` share: a PD (or computed-torque) loop and an update through M̂ at rate γ.

Both learn m_{k+1} = Q(m_k − γ·M̂·(ë_k + …)) with the controller's model M̂, so against an exact
model their trial-to-trial factor is |1 − γ| at every sample, and against a plant M ≠ M̂ it is
ρ(I − γ·M̂·M⁻¹) (:func:`~.base.model_rate_contraction`). Their gains come from the shared budget
(:mod:`.budget`) unless given; γ = 1 and the Q-filter of ``realisable`` (5 Hz) by default.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np

from ..exceptions import ParameterError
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
from .realisable import DEFAULT_Q_FILTER, DEFAULT_Q_FILTER_HZ

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["ModelRateILC"]

_L = TypeVar("_L", bound="ModelRateILC")


class ModelRateILC(LearningLaw):
    """The shared part: gains Kp, Kd, rate γ in [0, 2) (0: learning off), the factor through M̂.

    A subclass gives :meth:`feedback_form` (its loop), ``scaled`` (joint-space PD gains, or the
    unit-mass gains of computed torque) and :meth:`update`.
    """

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
    scaled: ClassVar[bool] = True
    """True: Kp, Kd are joint-space PD gains (D-scaled); False: unit-mass gains (computed torque)."""

    def __init__(
        self, robot: Robot, Kp: Any, Kd: Any, *, gamma: float = 1.0, q_filter: QFilter | None = DEFAULT_Q_FILTER
    ) -> None:
        n = robot.nv
        self.Kp, self.Kd = gain_matrix(Kp, "Kp", n=n), gain_matrix(Kd, "Kd", n=n)
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 <= gamma < 2.0:
            raise ParameterError(f"learning rate gamma must lie in [0, 2) (0: learning off), got {gamma!r}")
        super().__init__(n, q_filter)
        self.robot, self.gamma = robot, float(gamma)
        self._form = self.feedback_form()

    def feedback_form(self) -> FeedbackForm:
        """The loop inside a trial, built once from Kp, Kd."""
        raise NotImplementedError

    @classmethod
    def from_params(cls: type[_L], params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> _L:
        """Kp, Kd as for ``pd`` / ``computed_torque`` (the budget by default), γ and the Q-filter from the config."""
        cls.check_params(params, path)
        p = Params(params, path, cls.config_keys)
        Kp, Kd = pd_gains(p, ctx, scaled=cls.scaled)
        gamma = p.number("gamma", 1.0, lo=0.0, lo_open=False)
        if not gamma < 2.0:
            raise ParameterError(f"{path}.gamma must lie in [0, 2), got {gamma!r}")
        q_filter = p.q_filter() if p.has("q_filter") else QFilter(DEFAULT_Q_FILTER_HZ, int(params.get("q_order", 2)))
        law = cls(ctx.robot, Kp, Kd, gamma=gamma, q_filter=q_filter)
        law._bandwidth = velocity_rate(ctx, Kd, scaled=cls.scaled)
        return law

    def form(self) -> FeedbackForm:
        """The loop built by :meth:`feedback_form`."""
        return self._form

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
