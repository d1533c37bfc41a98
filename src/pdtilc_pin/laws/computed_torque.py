"""Computed torque (inverse dynamics with the nominal model) and PD on e, no learning.

    u = M̂(q)·(q̈_d − Kd·ė − Kp·e) + ĥ(q, q̇),      e = q − q_d

With a perfect model (M̂ = M, ĥ = h) and no disturbance, every joint obeys the linear
ODE ë + Kd·ė + Kp·e = 0: for the default critically damped Kp = ω², Kd = 2ω,
``e(t) = (e0 + (ė0 + ω·e0)·t)·exp(−ω·t)`` exactly (a disturbance d adds M⁻¹·d). It is the
strong model-based baseline: it needs the model, which ILC does not.

Tuning rule (default): the shared budget of :mod:`.budget`, Kd = ω_b, Kp = (ω_b/2)² (critically
damped at ω_b/2; the velocity loop's rate through M̂ is ω_b, as for every fair law).
"""

from __future__ import annotations

from .base import FeedbackForm
from .pd import FixedGainFeedback

__all__ = ["ComputedTorque"]


class ComputedTorque(FixedGainFeedback):
    """Inverse-dynamics feedback u = M̂·(q̈_d − Kd·ė − Kp·e) + ĥ, no learning.

    Args:
        Kp: [1/s²], Kd: [1/s] (acceleration-level gains, vectors or symmetric positive
        definite n×n matrices).

    Config (``[law] type = "computed_torque"``): ``Kp``, ``Kd``, or ``omega`` [rad/s] and ``zeta``
    (default 1): Kp = ω², Kd = 2·ζ·ω; none of them: the shared budget (module docstring).

    """

    name = "computed_torque"
    summary = "inverse dynamics of the nominal model + PD on e, no learning (model-based baseline)"
    scaled = False  # acceleration-level gains: Kp = ω², Kd = 2·ζ·ω

    def terms(self) -> FeedbackForm:
        """The model term with Cp = −Kp, Cd = −Kd."""
        return FeedbackForm.build(self.n, model=True, Cp=-self.Kp, Cd=-self.Kd)
