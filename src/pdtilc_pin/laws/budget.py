"""One in-trial feedback budget per arm, shared by every law compared (except the paper's own gains).

A comparison of learning laws answers "what does the learning buy?" only when the feedback inside
the trial is equally stiff. Every law here feeds back a velocity-level signal σ (ė for a PD, the
surface S = ė + φ(e) − w for the predefined-time laws) with a gain K_v [N·m·s/rad]; its closed loop
M·σ̇ = −K_v·σ + … has rates eig(M⁻¹·K_v) [rad/s], and sampled every Tc it is stable only while
the loop gain g = Tc·max eig(M⁻¹·K_v) stays inside the exact region of :mod:`.sampled_loop`. The
budget is therefore one number per arm and controller, the loop gain g::

    g        = min(0.3, ½·bound(a_max, d, μa, β))          (:func:`~.sampled_loop.default_loop_gain`)
    ω_b      = g / Tc                                        [rad/s], the feedback bandwidth
    D_ii     = 1 / max_q (M⁻¹(q))_ii                         (the smallest effective inertia of joint i)
    K_v      = ω_b · D / max_q eig((M(q) + Ka)⁻¹·D)          so that max_q eig((M + Ka)⁻¹·K_v) = ω_b

over the configurations the run visits (the controller's model M̂; Ka the law's own q̈ gain, 0 for
most). A PD law takes K_d = K_v and a critically damped K_p = (ω_b/2)²·D_p (:meth:`FeedbackBudget.pd`);
computed torque takes the acceleration-level K_d = ω_b, K_p = (ω_b/2)² (:meth:`FeedbackBudget.unit_pd`),
whose velocity loop through M̂ has the same rate ω_b. Every law reports the ω_b it was given as
:attr:`~.base.LearningLaw.feedback_bandwidth`.

With ``shape="matrix"`` (:func:`harmonic_inertia`), the constant full matrix M̄ = (mean M(q)⁻¹)⁻¹,
the mean along the reference (where the error after Ts is measured), in place of D: the same peak rate ω_b,
but the gain carries the arm's coupling, so the slowest mode
is not starved. Measured (benchmarks/fair_budget_study.json, "shapes": the slowest rate along the
reference over the fastest anywhere the run goes): paper arm 0.17 (D) → 0.25 (M̄), UR5 0.048 → 0.15,
Panda 0.0046 → 0.028 (no constant matrix does better along Panda's reference than
1/max_(q,q') eig(M(q)⁻¹·M(q')) = 0.041). A law using the matrix shape has the model's
coupling in its gains (``model_use = "gains"``); the diagonal one only its per-joint scale.

What a learning law adds on a sampled controller (docs/digital.md, "Learning through the sampled
loop"): its memory is projected onto the torque limit (:meth:`~.base.LearningLaw.next_memory`), and
a law that learns from its feedback needs a Q-filter below the band where the sampled loop's
|S| > 1 (:func:`~.sampled_loop.pd_sensitivity`: above 65 Hz at ω_b = 300 rad/s, Tc = 1 ms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import ParameterError
from ..surface import DEFAULT_STEP_GAIN
from .base import LawContext
from .sampled_loop import DEFAULT_LOOP_GAIN, default_loop_gain, filter_weight

__all__ = ["BUDGET_SHAPES", "FeedbackBudget", "effective_inertia", "harmonic_inertia"]

BUDGET_SHAPES = ("diagonal", "matrix")
"""The gain shapes of :meth:`FeedbackBudget.from_context`: D (diagonal) or M̄ (a constant full matrix)."""


def effective_inertia(masses: np.ndarray) -> np.ndarray:
    """D_ii = 1 / max over the stack of (M⁻¹)_ii [kg·m²] (n,), the smallest effective inertia per joint."""
    inverse = np.linalg.inv(masses)
    n = masses.shape[-1]
    return 1.0 / inverse[:, np.arange(n), np.arange(n)].max(axis=0)


def harmonic_inertia(masses: np.ndarray) -> np.ndarray:
    """M̄ = (mean over the stack of M⁻¹)⁻¹ [kg·m²] (n×n, symmetric positive definite): the harmonic mean."""
    mean = np.linalg.inv(masses).mean(axis=0)
    inverse = np.linalg.inv(0.5 * (mean + mean.T))
    return np.asarray(0.5 * (inverse + inverse.T), dtype=float)


@dataclass(frozen=True)
class FeedbackBudget:
    """The shared in-trial feedback budget of one arm and controller.

    Attributes:
        loop_gain: g = Tc·max eig((M + Ka)⁻¹·K_v) over the run (dimensionless).
        period: Tc [s] (the integration step in ideal mode).
        inertia: D (n,) [kg·m²], :func:`effective_inertia` of M + Ka.
        scale: max over the run of eig((M + Ka)⁻¹·G), G the gain's shape (diag(D), or ``matrix``).
        matrix: the constant full shape M̄ (:func:`harmonic_inertia` of M + Ka along the reference), or None
            for diag(D).

    """

    loop_gain: float
    period: float
    inertia: np.ndarray
    scale: float
    matrix: np.ndarray | None = None

    @property
    def shape(self) -> np.ndarray:
        """G: diag(D), or the full matrix M̄ [kg·m²] (n×n)."""
        return np.diag(self.inertia) if self.matrix is None else self.matrix

    @property
    def bandwidth(self) -> float:
        """ω_b = g / Tc [rad/s]: the fastest closed-loop rate of the velocity-level loop."""
        return self.loop_gain / self.period

    def velocity_gain(self) -> np.ndarray:
        """K_v = ω_b·G/scale [N·m·s/rad] (n×n, G = diag(D) or M̄): max eig((M + Ka)⁻¹·K_v) = ω_b over the run."""
        return self.shape * (self.bandwidth / self.scale)

    def pd(self) -> tuple[np.ndarray, np.ndarray]:
        """(K_p, K_d) of a joint-space PD: K_d = K_v, K_p = (ω_b/2)²·G/scale (critically damped at ω_b/2)."""
        kd = self.velocity_gain()
        return (0.5 * self.bandwidth) ** 2 * self.shape / self.scale, kd

    def unit_pd(self) -> tuple[np.ndarray, np.ndarray]:
        """(K_p, K_d) of computed torque (acceleration level): K_d = ω_b, K_p = (ω_b/2)² [1/s², 1/s]."""
        n = len(self.inertia)
        return (0.5 * self.bandwidth) ** 2 * np.eye(n), self.bandwidth * np.eye(n)

    def describe(self) -> str:
        """One line for the run's notes."""
        return (
            f"feedback budget: loop gain Tc·max eig(M⁻¹·K_v) = {self.loop_gain:.4g} at Tc = {self.period:g} s, "
            f"bandwidth ω_b = {self.bandwidth:.4g} rad/s"
        )

    @classmethod
    def from_context(
        cls,
        ctx: LawContext,
        *,
        loop_gain: float | None = None,
        Ka: np.ndarray | None = None,
        shape: str | np.ndarray = "diagonal",
    ) -> FeedbackBudget:
        """The budget for ``ctx``'s arm, period, delay and q̈ estimate.

        ``shape``: ``"diagonal"`` (K_v ∝ D) or ``"matrix"`` (K_v ∝ M̄ = :func:`harmonic_inertia` of M + Ka
        along the reference, ``ctx.tracked``), or an SPD n×n array G itself; the scale is taken over every
        configuration the run visits.

        ``loop_gain`` None: :func:`~.sampled_loop.default_loop_gain` at the worst slope a_max =
        ``ctx.slope`` (default: the surface's step-tied cap :data:`~pdtilc_pin.surface.DEFAULT_STEP_GAIN`),
        the delay ``ctx.delay`` and μa = max eig(M⁻¹·Ka).
        """
        masses = ctx.masses()
        n = masses.shape[-1]
        extra = np.zeros((n, n)) if Ka is None else np.asarray(Ka, dtype=float)
        total = masses + extra
        d = effective_inertia(total)
        if isinstance(shape, np.ndarray):
            if shape.shape != (n, n):
                raise ParameterError(f"the budget's shape must be an {n}×{n} matrix, got shape {shape.shape}")
            matrix: np.ndarray | None = np.asarray(shape, dtype=float)
        elif shape in BUDGET_SHAPES:
            matrix = harmonic_inertia(ctx.tracked_masses() + extra) if shape == "matrix" else None
        else:
            raise ParameterError(f"the budget's shape must be one of {BUDGET_SHAPES} or a matrix, got {shape!r}")
        gain_shape = np.diag(d) if matrix is None else matrix
        root = np.linalg.cholesky(gain_shape)  # eig(total⁻¹·G) = eig(Lᵀ·total⁻¹·L), G = L·Lᵀ
        scale = float(np.linalg.eigvalsh(root.T @ np.linalg.solve(total, root)).max())
        if loop_gain is None:
            mu_a = float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(masses, extra))))) if np.any(extra) else 0.0
            beta = filter_weight(ctx.acceleration, ctx.cutoff, ctx.dt)
            slope = DEFAULT_STEP_GAIN if ctx.slope is None else float(ctx.slope)
            loop_gain = default_loop_gain(slope, int(ctx.delay), mu_a, beta, preferred=DEFAULT_LOOP_GAIN)
        if not (np.isfinite(loop_gain) and loop_gain > 0):
            raise ParameterError(f"the loop gain must be > 0, got {loop_gain!r}")
        return cls(float(loop_gain), float(ctx.dt), d, scale, matrix)
