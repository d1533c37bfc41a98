"""PD feedback only, no learning: what a robot does out of the box.

    u = −Kp·e − Kd·ė,      e = q − q_d

Tuning rule (default, the fair-comparison budget of :mod:`.budget`): Kd = K_v, the gain that gives
the velocity loop M·ë = −Kd·ė + … the shared bandwidth ω_b = max eig(M⁻¹·Kd) = loop gain / Tc
over the run, and Kp = (ω_b/2)²·D/scale (critically damped at ω_b/2 on the smallest effective
inertia). Given ``omega`` [rad/s] and ``zeta`` instead: Kp = ω²·D, Kd = 2·ζ·ω·D with
D = diag(max_q M_ii(q)) (the rule before the budget). Without gravity compensation the error has
a steady part ≈ Kp⁻¹·g(q): the baseline a learning law has to beat.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..exceptions import ShapeError
from .base import GAIN, POSITIVE, FeedbackForm, LawContext, LearningLaw, Params, gain_matrix

if TYPE_CHECKING:
    from ..simulate import Trial

__all__ = ["FixedGainFeedback", "PDFeedback", "pd_gains", "velocity_rate"]

DEFAULT_OMEGA = 10.0
"""ω [rad/s] when only ``zeta`` is given (the default gains come from the budget)."""
DEFAULT_ZETA = 1.0
"""Default damping ratio ζ (critical)."""


def pd_gains(
    params: Params, ctx: LawContext, *, kp: str = "Kp", kd: str = "Kd", scaled: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """(Kp, Kd) from the config keys ``kp``/``kd``, from ``omega`` and ``zeta``, or from the shared budget.

    ``scaled``: joint-space gains (D-scaled); False gives the unit-mass (acceleration-level) gains
    used inside computed torque. Without ``omega``/``zeta`` the budget's
    :meth:`~.budget.FeedbackBudget.pd` / :meth:`~.budget.FeedbackBudget.unit_pd` (module docstring).
    """
    n = ctx.robot.nv
    if params.has(kp):
        Kp, Kd = params.gain(kp, n), params.gain(kd, n)
        assert Kp is not None and Kd is not None
        return Kp, Kd
    if not (params.has("omega") or params.has("zeta")):
        from .budget import FeedbackBudget

        budget = FeedbackBudget.from_context(ctx)
        ctx.notes.append(budget.describe())
        return budget.pd() if scaled else budget.unit_pd()
    omega = params.number("omega", DEFAULT_OMEGA)
    zeta = params.number("zeta", DEFAULT_ZETA)
    scale = np.eye(n)
    if scaled:
        masses = ctx.masses()
        scale = np.diag(masses[:, np.arange(n), np.arange(n)].max(axis=0))
    return omega**2 * scale, 2.0 * zeta * omega * scale


def velocity_rate(ctx: LawContext, Kd: np.ndarray, *, scaled: bool = True) -> float:
    """The velocity loop's fastest rate [rad/s]: max eig(M⁻¹·Kd) over the run (scaled), max eig(Kd) else."""
    if not scaled:
        return float(np.max(np.linalg.eigvals(Kd).real))
    return float(np.max(np.linalg.eigvals(np.linalg.solve(ctx.masses(), Kd)).real))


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
        """``Kp``/``Kd``, ``omega``/``zeta`` (scaled by the arm's inertia when ``scaled``), or the budget."""
        cls.check_params(params, path)
        Kp, Kd = pd_gains(Params(params, path, cls.config_keys), ctx, scaled=cls.scaled)
        law = cls(Kp, Kd)
        law._bandwidth = velocity_rate(ctx, Kd, scaled=cls.scaled)
        return law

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

    Config (``[law] type = "pd"``): ``Kp``, ``Kd``, or ``omega`` [rad/s] and ``zeta`` (default 1)
    to derive them from M(q); none of them: the shared budget (module docstring).

    """

    name = "pd"
    summary = "PD feedback only, no learning (the out-of-the-box baseline)"

    def terms(self) -> FeedbackForm:
        """Gp = −Kp, Gd = −Kd."""
        return FeedbackForm.build(self.n, Gp=-self.Kp, Gd=-self.Kd)
