"""The paper's law (eq. 20): closed-loop predefined-time PD-type ILC on the surface S.

    u_{k+1}(t) = u_k(t) + H1·S_{k+1}(t) + H2·Ṡ_{k+1}(t),      u_0 ≡ 0

Tuning rule: the paper's gains (Table 2), or, for another arm, H2 with every μ = eig(M⁻¹·H2) ≥ 2·margin
and H1 = rate·H2 (not the shared budget of the fair comparison: this is the paper's law as printed).
It runs in ideal mode only; its sign-consistent reading is ``paper_consistent``.

Closed loop: S and Ṡ = q̈ + R are those of the trial being run, so the feedback is
``u = u_k + H1·S + H2·R + H2·q̈`` (acceleration gain K = H2) and the next memory is the
torque applied. Theorem 3's convergence condition: ρ((I − B·H2)⁻¹) < 1 with B = M⁻¹(q).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import ShapeError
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
)

if TYPE_CHECKING:
    from ..simulate import Trial

__all__ = ["PDTypeILC"]


class PDTypeILC(LearningLaw):
    """Closed-loop PD-type law (paper eq. 20): u_{k+1} = u_k + H1·S_{k+1} + H2·Ṡ_{k+1}, u_0 ≡ 0.

    Args:
        H1: proportional gain on S [N·m·s/rad], a vector (diagonal) or a symmetric positive
            definite n×n matrix.
        H2: derivative gain on Ṡ [N·m·s²/rad], same form.
        q_filter: optional zero-phase Q-filter on the stored memory.

    Config (``[law] type = "paper"``, or the legacy ``[gains]`` table): ``H1``, ``H2``, or
    neither to derive them from M(q): ``margin`` (every eigenvalue μ of M⁻¹·H2 at least
    2·margin along the run, default 25) and ``rate`` (H1 = rate·H2 [1/s], default 2).

    """

    name = "paper"
    summary = "the paper's closed-loop predefined-time PD-type ILC, eq. (20)"
    rho_label = "ρ((I − B·H2)⁻¹)"
    config_keys = {
        "H1": GAIN,
        "H2": GAIN,
        "margin": ParamSpec("number", lo=0.5, doc="every eigenvalue of M⁻¹·H2 ≥ 2·margin"),
        "rate": POSITIVE,
        **Q_FILTER_SPECS,
    }
    together = (("H1", "H2"),)
    exclusive = (("H1", "margin"), ("H1", "rate"))
    DEFAULT_MARGIN = 25.0
    DEFAULT_RATE = 2.0

    def __init__(self, H1: Any, H2: Any, *, q_filter: QFilter | None = None) -> None:
        H1m = gain_matrix(H1, "H1")
        H2m = gain_matrix(H2, "H2")
        if H1m.shape != H2m.shape:
            raise ShapeError(f"gains H1 {H1m.shape} and H2 {H2m.shape} must have the same shape")
        super().__init__(H1m.shape[0], q_filter)
        self.H1, self.H2 = H1m, H2m
        self._form = FeedbackForm.build(self.n, Gs=self.H1, Gr=self.H2, K=self.H2)

    @classmethod
    def paper(cls) -> PDTypeILC:
        """Table 2: H1 = diag(1500, 800), H2 = diag(1500, 400)."""
        return cls(H1=[1500.0, 800.0], H2=[1500.0, 400.0])

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> PDTypeILC:
        """Gains from ``H1``/``H2``, or derived from M(q) with ``margin`` and ``rate``."""
        cls.check_params(params, path)
        p = Params(params, path, cls.config_keys)
        n = ctx.robot.nv
        q_filter = p.q_filter()
        if p.has("H1"):
            H1, H2 = p.gain("H1", n), p.gain("H2", n)
            return cls(H1, H2, q_filter=q_filter)
        margin = p.number("margin", cls.DEFAULT_MARGIN, lo=0.5)
        rate = p.number("rate", cls.DEFAULT_RATE)
        from ..defaults import default_gains

        law = default_gains(ctx.robot, ctx.configurations, margin=margin, rate=rate)
        ctx.notes.append(
            f"gains derived from M(q) (margin {margin:g}, rate {rate:g} 1/s): "
            f"H2 = diag({', '.join(f'{x:.4g}' for x in np.diag(law.H2))}), H1 = {rate:g}·H2"
        )
        return cls(law.H1, law.H2, q_filter=q_filter)

    def form(self) -> FeedbackForm:
        """Gs = H1, Gr = K = H2: u = u_k + H1·S + H2·(R + q̈)."""
        return self._form

    @property
    def feedback_bandwidth(self) -> float:
        """The rate of S under the paper's gains [rad/s], the paper's gains and not the shared budget.

        (H2 − M)·Ṡ = −H1·S + … gives eig((H2 − M)⁻¹·H1) → max eig(H2⁻¹·H1) for μ ≫ 1 (2 rad/s with Table 2).
        """
        return float(np.max(np.linalg.eigvals(np.linalg.solve(self.H2, self.H1)).real))

    @property
    def model_use(self) -> str:
        """``none``: the ideal-mode algebraic loop is solved by the simulator, not by a model in the law."""
        return "none"

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """u_{k+1} = the torque applied in trial k (the closed-loop law's memory)."""
        return np.array(trial.u, dtype=float)

    def rho_matrix(self) -> np.ndarray:
        """R = H2: Theorem 3's ρ is a function of μ = eig(M⁻¹·H2)."""
        return self.H2

    def contraction(self, mu: np.ndarray) -> np.ndarray:
        """ρ((I − M⁻¹·H2)⁻¹) = max 1/|1 − μ| (μ real and positive: M⁻¹·H2 is similar to an SPD matrix)."""
        with np.errstate(divide="ignore"):
            return np.max(1.0 / np.abs(1.0 - np.asarray(mu, dtype=float)), axis=-1)

    def convergence_hint(self) -> str:
        """Theorem 3 needs every μ = eig(M⁻¹·H2) above 2."""
        return "raise H2 (ρ < 1 needs every eigenvalue of M⁻¹·H2 above 2)"

    def params(self) -> dict[str, object]:
        """Gains for saved metadata."""
        return {"H1": self.H1.tolist(), "H2": self.H2.tolist()}
