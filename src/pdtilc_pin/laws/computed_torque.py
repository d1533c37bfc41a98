"""Computed torque (inverse dynamics with the nominal model) and PD on e, no learning.

    u = M̂(q)·(q̈_d − Kd·ė − Kp·e) + ĥ(q, q̇),      e = q − q_d

With a perfect model (M̂ = M, ĥ = h) and no disturbance, every joint obeys the linear
ODE ë + Kd·ė + Kp·e = 0: for the default critically damped Kp = ω², Kd = 2ω,
``e(t) = (e0 + (ė0 + ω·e0)·t)·exp(−ω·t)`` exactly (a disturbance d adds M⁻¹·d). It is the
strong model-based baseline: it needs the model, which ILC does not.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import ShapeError
from .base import GAIN, POSITIVE, FeedbackForm, LawContext, LearningLaw, Params, gain_matrix
from .pd import pd_gains

if TYPE_CHECKING:
    from ..simulate import Trial

__all__ = ["ComputedTorque"]


class ComputedTorque(LearningLaw):
    """Inverse-dynamics feedback u = M̂·(q̈_d − Kd·ė − Kp·e) + ĥ, no learning.

    Args:
        Kp: [1/s²], Kd: [1/s] (acceleration-level gains, vectors or symmetric positive
        definite n×n matrices).

    Config (``[law] type = "computed_torque"``): ``Kp``, ``Kd``, or ``omega`` [rad/s]
    (default 10) and ``zeta`` (default 1): Kp = ω², Kd = 2·ζ·ω.

    """

    name = "computed_torque"
    summary = "inverse dynamics of the nominal model + PD on e, no learning (model-based baseline)"
    learns = False
    config_keys = {"Kp": GAIN, "Kd": GAIN, "omega": POSITIVE, "zeta": POSITIVE}
    together = (("Kp", "Kd"),)
    exclusive = (("Kp", "omega"), ("Kp", "zeta"))

    def __init__(self, Kp: Any, Kd: Any) -> None:
        self.Kp, self.Kd = gain_matrix(Kp, "Kp"), gain_matrix(Kd, "Kd")
        if self.Kp.shape != self.Kd.shape:
            raise ShapeError(f"gains Kp {self.Kp.shape} and Kd {self.Kd.shape} must have the same shape")
        super().__init__(self.Kp.shape[0])
        self._form = FeedbackForm.build(self.n, model=True, Cp=-self.Kp, Cd=-self.Kd)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> ComputedTorque:
        """``Kp``/``Kd``, or ``omega``/``zeta``."""
        cls.check_params(params, path)
        Kp, Kd = pd_gains(Params(params, path, cls.config_keys), ctx, scaled=False)
        return cls(Kp, Kd)

    def form(self) -> FeedbackForm:
        """The model term with Cp = −Kp, Cd = −Kd."""
        return self._form

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """No learning: the memory stays zero."""
        return np.zeros_like(memory)

    def params(self) -> dict[str, object]:
        """Gains for saved metadata."""
        return {"Kp": self.Kp.tolist(), "Kd": self.Kd.tolist()}
