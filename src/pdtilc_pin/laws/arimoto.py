"""Classic open-loop PD-type ILC (Arimoto) with a fixed PD feedback in the loop.

With the classic error ``ε = q_d − q = −e``::

    u_k(t)     = m_k(t) − Kp·e_k(t) − Kd·ė_k(t)                 (feedback inside trial k)
    m_{k+1}(t) = m_k(t) + Γp·ε_k(t) + Γd·ε̇_k(t)                (update between trials)

The memory m is the learned feedforward torque (m_0 ≡ 0); Γp = 0 gives D-type ILC.

Convergence. Without feedback (Kp = Kd = 0) the classic condition (identical initial
states, Arimoto 1984) is ρ(I − Γd·B) < 1, B = M⁻¹(q): :meth:`ArimotoILC.rho` reports it.
With the feedback in the loop and the default Γp = s·Kp, Γd = s·Kd, linearise one joint
(P = 1/(M·s²), C = Kp + Kd·s): m_{k+1} − m* = (1 − s·PC/(1 + PC))·(m_k − m*), which for
s = 1 is 1/(1 + PC) and contracts at every frequency iff Kd² > 2·Kp·M, i.e. damping
ζ > 1/√2 for Kp = ω²·M, Kd = 2ζω·M; the budget's gains hold it wherever M < 2·D/scale (near the
smallest effective inertia), and elsewhere only at low frequencies. It learns fast where the
loop gain |PC| is large (low frequencies) and not at all where it vanishes.

Sampled, that factor is the loop's sensitivity S(z) = 1/(1 + C(z)·P(z)), and by Bode's integral
∫ log|S(e^{jθ})| dθ ≥ 0 a sampled loop has |S| > 1 somewhere: learning from the feedback grows the
memory there, trial after trial. Measured (one unit-mass mode, ZOH, Kd = ω_b, Kp = (ω_b/2)², Tc = 1 ms,
docs/digital.md): ω_b = 300 rad/s, no delay: |S| > 1 above 65 Hz, max 1.18 at 500 Hz; one period of
delay: above 40 Hz, max 1.61. A Q-filter with |Q|·|S| < 1 there removes it: the default 5 Hz filter
(2nd order, zero phase: |Q(65 Hz)| = 3.5e-5).

Tuning rule (default): the feedback of :mod:`.pd`, i.e. the shared budget of :mod:`.budget`
(Kd with max eig(M⁻¹·Kd) = ω_b, Kp = (ω_b/2)²·D/scale), Γp = s·Kp, Γd = s·Kd with s = 1 (the
next feedforward is this trial's applied torque: "learning from the feedback") and the Q-filter of
``realisable`` (5 Hz). Measured (paper arm, digital, noise 1e-4, 10 trials): without the filter the
worst mean |e| after Ts rose from 9.1e-5 (trial 2) to 3.1e-4 rad (trial 10); with it 8.3–8.6e-5.
The model-inverse learning gain (the textbook choice) is the law ``arimoto_inverse``.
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
    QFilter,
    gain_matrix,
)
from .pd import pd_gains, velocity_rate
from .realisable import DEFAULT_Q_FILTER_HZ

if TYPE_CHECKING:
    from ..trial import Trial

__all__ = ["ArimotoILC"]

DEFAULT_SCALE = 1.0
"""Default learning gains Γp = s·Kp, Γd = s·Kd."""


class ArimotoILC(LearningLaw):
    """Open-loop PD-type ILC m_{k+1} = m_k + Γp·(q_d − q)_k + Γd·(q̇_d − q̇)_k with PD feedback.

    Args:
        gamma_p: learning gain on the error [N·m/rad] (positive semi-definite; 0 → D-type).
        gamma_d: learning gain on its rate [N·m·s/rad] (positive definite).
        Kp, Kd: fixed PD feedback in the loop [N·m/rad], [N·m·s/rad].
        q_filter: zero-phase Q-filter on the memory (None: none).

    Config (``[law] type = "arimoto"``): ``gamma_p``, ``gamma_d`` (or ``scale``: Γp = s·Kp,
    Γd = s·Kd), ``Kp``, ``Kd`` (or ``omega``, ``zeta``), ``q_filter`` [Hz] (default 5), ``q_order``.

    """

    name = "arimoto"
    summary = "classic open-loop PD-type ILC (Arimoto) with a fixed PD feedback in the loop"
    rho_label = "ρ(I − B·Γd)"
    config_keys = {
        "gamma_p": GAIN,
        "gamma_d": GAIN,
        "scale": POSITIVE,
        "Kp": GAIN,
        "Kd": GAIN,
        "omega": POSITIVE,
        "zeta": POSITIVE,
        **Q_FILTER_SPECS,
    }
    together = (("Kp", "Kd"), ("gamma_p", "gamma_d"))
    exclusive = (("Kp", "omega"), ("Kp", "zeta"), ("gamma_d", "scale"))

    def __init__(self, gamma_p: Any, gamma_d: Any, Kp: Any, Kd: Any, *, q_filter: QFilter | None = None) -> None:
        self.gamma_p = gain_matrix(gamma_p, "gamma_p", definite=False)
        self.gamma_d = gain_matrix(gamma_d, "gamma_d")
        self.Kp, self.Kd = gain_matrix(Kp, "Kp", definite=False), gain_matrix(Kd, "Kd", definite=False)
        shapes = {m.shape for m in (self.gamma_p, self.gamma_d, self.Kp, self.Kd)}
        if len(shapes) != 1:
            raise ShapeError(f"gains gamma_p, gamma_d, Kp, Kd must have one shape, got {sorted(shapes)}")
        super().__init__(self.gamma_d.shape[0], q_filter)
        self._form = FeedbackForm.build(self.n, Gp=-self.Kp, Gd=-self.Kd)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> ArimotoILC:
        """Learning gains from ``gamma_p``/``gamma_d`` or ``rate``; feedback as for ``pd``."""
        cls.check_params(params, path)
        p = Params(params, path, cls.config_keys)
        n = ctx.robot.nv
        Kp, Kd = pd_gains(p, ctx)
        if p.has("gamma_d"):
            gamma_d = p.gain("gamma_d", n)
            gamma_p = p.gain("gamma_p", n, definite=False)
        else:
            scale = p.number("scale", DEFAULT_SCALE)
            gamma_p, gamma_d = scale * Kp, scale * Kd
            ctx.notes.append(f"arimoto learning gains Γp = {scale:g}·Kp, Γd = {scale:g}·Kd (learning from feedback)")
        q_filter = p.q_filter() if p.has("q_filter") else QFilter(DEFAULT_Q_FILTER_HZ, int(params.get("q_order", 2)))
        law = cls(gamma_p, gamma_d, Kp, Kd, q_filter=q_filter)
        law._bandwidth = velocity_rate(ctx, Kd)
        return law

    def form(self) -> FeedbackForm:
        """Gp = −Kp, Gd = −Kd on top of the memory."""
        return self._form

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """m_{k+1} = m_k − Γp·e_k − Γd·ė_k (e = q − q_d)."""
        return memory - trial.e @ self.gamma_p.T - trial.edot @ self.gamma_d.T

    def rho_matrix(self) -> np.ndarray | None:
        """Without feedback R = Γd (ρ(I − M⁻¹·Γd) is a function of μ = eig(M⁻¹·Γd)).

        With a feedback in the loop the contraction is that of 1 − s·PC/(1 + PC) (module
        docstring), not a pointwise ρ: None.
        """
        if np.any(self.Kp) or np.any(self.Kd):
            return None
        return self.gamma_d

    def contraction(self, mu: np.ndarray) -> np.ndarray:
        """ρ(I − M⁻¹·Γd) = max |1 − μ|."""
        return np.max(np.abs(1.0 - np.asarray(mu, dtype=float)), axis=-1)

    def convergence_hint(self) -> str:
        """Feedback-free D-type ILC needs every eigenvalue of M⁻¹·Γd in (0, 2)."""
        return "lower gamma_d (ρ < 1 needs every eigenvalue of M⁻¹·Γd in (0, 2))"

    def params(self) -> dict[str, object]:
        """Gains for saved metadata."""
        return {k: getattr(self, k).tolist() for k in ("gamma_p", "gamma_d", "Kp", "Kd")}
