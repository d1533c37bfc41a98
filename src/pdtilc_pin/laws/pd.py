"""PD feedback only, no learning: what a robot does out of the box.

    u = −Kp·e − Kd·ė,      e = q − q_d

Default gains for any arm: Kp = ω²·D, Kd = 2·ζ·ω·D with D = diag(max_q M_ii(q)) over
the configurations the run visits, i.e. every joint behaves at worst like a unit mass
servo of bandwidth ω [rad/s] and damping ζ. Without gravity compensation the error has
a steady part ≈ Kp⁻¹·g(q): the baseline a learning law has to beat.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..exceptions import ShapeError
from .base import GAIN, POSITIVE, FeedbackForm, LawContext, LearningLaw, Params, gain_matrix

if TYPE_CHECKING:
    from ..trial import Trial

__all__ = ["FixedGainFeedback", "PDFeedback", "pd_gains"]

DEFAULT_OMEGA = 10.0
"""Default closed-loop bandwidth ω of the PD feedback [rad/s]."""
DEFAULT_ZETA = 1.0
"""Default damping ratio ζ (critical)."""


def pd_gains(
    params: Params, ctx: LawContext, *, kp: str = "Kp", kd: str = "Kd", scaled: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """(Kp, Kd) from the config keys ``kp``/``kd``, or from ``omega`` and ``zeta``.

    ``scaled``: multiply by D = diag(max M_ii) (joint-space PD); False gives the unit-mass
    gains ω², 2ζω used inside computed torque.
    """
    n = ctx.robot.nv
    if params.has(kp):
        Kp, Kd = params.gain(kp, n), params.gain(kd, n)
        assert Kp is not None and Kd is not None
        return Kp, Kd
    omega = params.number("omega", DEFAULT_OMEGA)
    zeta = params.number("zeta", DEFAULT_ZETA)
    scale = np.eye(n)
    if scaled:
        masses = ctx.masses()
        scale = np.diag(masses[:, np.arange(n), np.arange(n)].max(axis=0))
    return omega**2 * scale, 2.0 * zeta * omega * scale


class FixedGainFeedback(LearningLaw):
    """A feedback-only law with gains Kp, Kd (no learning): what ``pd`` and ``computed_torque`` share.

    Subclasses say how the gains enter the generic form (:meth:`terms`) and whether the
    derived gains are scaled by the arm's inertia (``scaled``).
    """

    learns = False
    scaled: ClassVar[bool] = True
    config_keys = {"Kp": GAIN, "Kd": GAIN, "omega": POSITIVE, "zeta": POSITIVE}
    together = (("Kp", "Kd"),)
    exclusive = (("Kp", "omega"), ("Kp", "zeta"))

    def __init__(self, Kp: Any, Kd: Any) -> None:
        self.Kp, self.Kd = gain_matrix(Kp, "Kp"), gain_matrix(Kd, "Kd")
        if self.Kp.shape != self.Kd.shape:
            raise ShapeError(f"gains Kp {self.Kp.shape} and Kd {self.Kd.shape} must have the same shape")
        super().__init__(self.Kp.shape[0])
        self._form = self.terms()

    def terms(self) -> FeedbackForm:
        """The gains in the generic form."""
        raise NotImplementedError

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> FixedGainFeedback:
        """``Kp``/``Kd``, or ``omega``/``zeta`` (scaled by the arm's inertia when ``scaled``)."""
        cls.check_params(params, path)
        Kp, Kd = pd_gains(Params(params, path, cls.config_keys), ctx, scaled=cls.scaled)
        return cls(Kp, Kd)

    def form(self) -> FeedbackForm:
        """The feedback built by :meth:`terms`."""
        return self._form

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """No learning: the memory stays zero."""
        return np.zeros_like(memory)

    def params(self) -> dict[str, object]:
        """Gains for saved metadata."""
        return {"Kp": self.Kp.tolist(), "Kd": self.Kd.tolist()}


class PDFeedback(FixedGainFeedback):
    """PD feedback u = −Kp·e − Kd·ė, no learning (the memory stays zero).

    Args:
        Kp: [N·m/rad], Kd: [N·m·s/rad], vectors (diagonal) or symmetric positive definite n×n.

    Config (``[law] type = "pd"``): ``Kp``, ``Kd``, or ``omega`` [rad/s] (default 10) and
    ``zeta`` (default 1) to derive them from M(q).

    """

    name = "pd"
    summary = "PD feedback only, no learning (the out-of-the-box baseline)"

    def terms(self) -> FeedbackForm:
        """Gp = −Kp, Gd = −Kd."""
        return FeedbackForm.build(self.n, Gp=-self.Kp, Gd=-self.Kd)
