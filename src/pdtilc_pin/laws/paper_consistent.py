"""The paper's law read with a consistent sign: u_{k+1} = u_k − H1·S_{k+1} − H2·Ṡ_{k+1}, model-free.

The paper defines e_k = y_k − y_d (eq. 3) and prints u_{k+1} = u_k + H1·S + H2·Ṡ (eq. 20): with
that e this is positive feedback on S, and Theorem 3 then needs every μ = eig(M⁻¹·H2) > 2, which
no sampled controller can realise (docs/digital.md). With the sign made consistent, Theorem 3's
proof goes through with B → −B (docs/paper.md) and its condition becomes

    ρ((I + M⁻¹·H2)⁻¹) = max 1/(1 + μ) < 1,         true for every SPD H2,

so H2 may be weak. Closed loop: S and Ṡ = q̈ + R are those of the trial being run, so the feedback
is ``u = u_k − H1·S − H2·R − H2·q̈`` (acceleration gain K = −H2; Gs = −H1, Gr = −H2 in the generic
form, run by the compiled kernel) and the next memory is the torque applied. No model M̂ is used
anywhere: not in the feedback, not in the update.

Tuning rule (any arm, from M(q) along the run, the controller's model only to size the gains, once):

- the gains' shape G: ``coupled = 1`` (default) the constant full matrix
  M̄ = (mean M(q)⁻¹)⁻¹ along the reference (:func:`~.budget.harmonic_inertia`), ``coupled = 0`` the diagonal
  D, D_ii = 1 / max_q (M⁻¹)_ii;
- H2 = s·G, s such that max_q eig(M⁻¹·H2) = ``mu_a`` (default 0.5): inside the sampled neutral-type
  bound μ < 1 (backward-difference q̈; < 2/β − 1 filtered);
- H1 = the shared budget's K_v (:class:`~.budget.FeedbackBudget` with Ka = H2 and the same shape): the
  same sampled loop gain Tc·max eig((M + H2)⁻¹·H1) as every other fair law, min(0.3, ½·exact bound).

Why the matrix shape: a diagonal gain sized so that the fastest mode of M⁻¹·K stays at ω_b starves
the heavy joints on an arm with strong coupling. On Panda (joints 1 and 3 near-aligned along the
reference) min/max eig(M⁻¹·K) is 0.0046 with D and 0.028 with M̄; measured (benchmarks/consistent_evidence.py,
digital, noise 1e-4, 30 trials) the diagonal shape left Panda's worst mean |e| after Ts at 0.2 rad at trial
30, the matrix shape holds ≤ 1e-4 rad from trial 6 to 30 (9.0e-5 at trial 30; 4.4e-2 at trial 3: no
constant gain gives Panda's slowest mode more than 1/24.4 of ω_b, the spread of M(q) along its
reference). Paper arm and UR5: ≤ 1e-4 rad from trial 3 (8.1e-5, 8.2e-5 at trial 30). M̄ is a constant model
of the arm's coupling in the gains:
``model_use = "gains"`` (the diagonal shape, like every budgeted law, only scales each joint: ``"none"``).
- Q-filter 5 Hz: measured (benchmarks/consistent_evidence.py, UR5, noise 1e-4, 30 trials) with 10 Hz the
  worst mean |e| after Ts rose from 9.1e-5 (trial 4) to 3.2e-3 rad (trial 30); with 5 Hz it stays at
  8.3–8.6e-5 rad (15 trials measured).

Before trial 1 of a digital run the exact sampled-loop condition (:func:`~.sampled_loop.s_loop_condition`)
is checked at the initial state; a failure stops the run with an error naming μ and the bound.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import ConfigError, ShapeError
from .base import (
    GAIN,
    Q_FILTER_SPECS,
    FeedbackForm,
    LawContext,
    LearningLaw,
    Params,
    ParamSpec,
    QFilter,
    gain_matrix,
)
from .budget import FeedbackBudget, effective_inertia, harmonic_inertia
from .sampled_loop import filter_weight, s_loop_condition

if TYPE_CHECKING:
    from ..trial import Trial

__all__ = ["DEFAULT_MU_A", "SignConsistentPDILC"]

DEFAULT_MU_A = 0.5
"""Default max eig(M⁻¹·H2) along the run: half the backward-difference bound 1. Measured (UR5, digital,
noise 1e-4, with the diagonal gains): 0.25 reached 1.1e-4 rad at trial 3, 0.5 reached 8.5e-5 rad."""
DEFAULT_Q_FILTER_HZ = 5.0
"""Default Q-filter cutoff [Hz] (10 Hz drifted on UR5 with noise: module docstring)."""
DEFAULT_Q_FILTER = QFilter(DEFAULT_Q_FILTER_HZ)


class SignConsistentPDILC(LearningLaw):
    """u_{k+1} = u_k − H1·S_{k+1} − H2·Ṡ_{k+1} (the paper's eq. 20 with e = q − q_d's sign), u_0 ≡ 0.

    Args:
        H1: gain on S [N·m·s/rad]; H2: gain on Ṡ [N·m·s²/rad] (symmetric positive definite, or vectors).
        q_filter: zero-phase Q-filter on the stored memory (default 5 Hz; None: none).

    Config (``[law] type = "paper_consistent"``): ``H1`` and ``H2``, or neither to derive them:
    ``mu_a`` (max eig(M⁻¹·H2), default 0.5), ``loop_gain`` (Tc·max eig((M + H2)⁻¹·H1), default the
    shared budget's) and ``coupled`` (1: gains shaped by M̄, default; 0: by D); ``q_filter``
    [Hz] (default 5), ``q_order``.

    """

    name = "paper_consistent"
    summary = "the paper's law with a consistent sign, u_k − H1·S − H2·Ṡ (model-free, realisable)"
    rho_label = "ρ((I + B·H2)⁻¹)"
    config_keys = {
        "H1": GAIN,
        "H2": GAIN,
        "mu_a": ParamSpec("number", doc="max eig(M⁻¹·H2) along the run (< 1 for a backward-difference q̈)"),
        "loop_gain": ParamSpec("number", lo=0.0, hi=2.0, doc="Tc·max eig((M + H2)⁻¹·H1)"),
        "coupled": ParamSpec(
            "integer", lo=0, lo_open=False, hi=1, doc="1: gains shaped by M̄ (full); 0: by D (diagonal)"
        ),
        **Q_FILTER_SPECS,
    }
    together = (("H1", "H2"),)
    exclusive = (("H1", "mu_a"), ("H1", "loop_gain"), ("H1", "coupled"))

    def __init__(self, H1: Any, H2: Any, *, q_filter: QFilter | None = DEFAULT_Q_FILTER) -> None:
        H1m = gain_matrix(H1, "H1")
        H2m = gain_matrix(H2, "H2")
        if H1m.shape != H2m.shape:
            raise ShapeError(f"gains H1 {H1m.shape} and H2 {H2m.shape} must have the same shape")
        super().__init__(H1m.shape[0], q_filter)
        self.H1, self.H2 = H1m, H2m
        self._form = FeedbackForm.build(self.n, Gs=-self.H1, Gr=-self.H2, K=-self.H2)
        self._slope: float | None = None
        self._model_use = "none"

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> SignConsistentPDILC:
        """Gains from ``H1``/``H2``, or derived from M(q) along the run (module docstring)."""
        cls.check_params(params, path)
        p = Params(params, path, cls.config_keys)
        n = ctx.robot.nv
        q_filter = p.q_filter() if p.has("q_filter") else QFilter(DEFAULT_Q_FILTER_HZ, int(params.get("q_order", 2)))
        masses = ctx.masses()
        if p.has("H1"):
            H1, H2 = p.gain("H1", n), p.gain("H2", n)
            assert H1 is not None and H2 is not None
            law = cls(H1, H2, q_filter=q_filter)
            law._bandwidth = float(np.max(np.linalg.eigvals(np.linalg.solve(masses + H2, H1)).real))
        else:
            mu_a = p.number("mu_a", DEFAULT_MU_A)
            bound = 2.0 / filter_weight(ctx.acceleration, ctx.cutoff, ctx.dt) - 1.0
            if not mu_a < bound:
                raise ConfigError(
                    f"{path}.mu_a = {mu_a!r} must be below {bound:.4g}, the sampled bound on eig(M⁻¹·H2) for the "
                    f"{ctx.acceleration} q̈ estimate (1 for the backward difference, 2/β − 1 filtered)"
                )
            shape = "matrix" if int(params.get("coupled", 1)) else "diagonal"
            G = harmonic_inertia(ctx.tracked_masses()) if shape == "matrix" else np.diag(effective_inertia(masses))
            root = np.linalg.cholesky(G)
            top = float(np.linalg.eigvalsh(root.T @ np.linalg.solve(masses, root)).max())  # max eig(M⁻¹·G)
            H2 = G * (mu_a / top)
            loop = p.number("loop_gain", 0.0) if p.has("loop_gain") else None
            budget = FeedbackBudget.from_context(ctx, loop_gain=loop, Ka=H2, shape=G)
            H1 = budget.velocity_gain()
            law = cls(H1, H2, q_filter=q_filter)
            law._bandwidth = budget.bandwidth
            law._model_use = "gains" if shape == "matrix" else "none"
            ctx.notes.append(
                f"paper_consistent law ({shape} gains): diag H2 = ({', '.join(f'{x:.4g}' for x in np.diag(H2))}) "
                f"(max eig(M⁻¹·H2) = {mu_a:g}), diag H1 = ({', '.join(f'{x:.4g}' for x in np.diag(H1))}) "
                f"({budget.describe()}), Q-filter {q_filter.cutoff_hz if q_filter else 'none'} Hz"
            )
        law._slope = ctx.slope
        return law

    def form(self) -> FeedbackForm:
        """Gs = −H1, Gr = K = −H2: u = u_k − H1·S − H2·(R + q̈)."""
        return self._form

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """u_{k+1} = the torque applied in trial k (the closed-loop law's memory)."""
        return np.array(trial.u, dtype=float)

    @property
    def model_use(self) -> str:
        """``gains`` with the derived matrix shape (a constant M̄ in H1, H2), else ``none``.

        No model in the trial's loop or in the update either way; the diagonal gains are sized from M(q)
        as every budgeted law's are.
        """
        return self._model_use

    def digital_condition(
        self, mass: np.ndarray, period: float, *, delay: int = 0, acceleration: str = "difference", cutoff: float = 50.0
    ) -> str | None:
        """The exact sampled S-loop condition with Ks = H1, Ka = H2 (:func:`~.sampled_loop.s_loop_condition`)."""
        from ..surface import DEFAULT_STEP_GAIN

        slope = DEFAULT_STEP_GAIN if self._slope is None else self._slope
        beta = filter_weight(acceleration, cutoff, period)
        return s_loop_condition(mass, self.H1, self.H2, period, delay=delay, beta=beta, a_max=slope)

    def rho_matrix(self) -> np.ndarray:
        """R = H2: the sign-consistent Theorem 3's ρ is a function of μ = eig(M⁻¹·H2)."""
        return self.H2

    def contraction(self, mu: np.ndarray) -> np.ndarray:
        """ρ((I + M⁻¹·H2)⁻¹) = max 1/(1 + μ), μ > 0: below 1 for every SPD H2."""
        return np.max(1.0 / (1.0 + np.asarray(mu, dtype=float)), axis=-1)

    def convergence_hint(self) -> str:
        """ρ < 1 always holds; a larger H2 contracts faster, within the sampled bound."""
        return "raise H2 (within eig(M⁻¹·H2) < 1 for a digital controller)"

    def params(self) -> dict[str, object]:
        """Gains for saved metadata."""
        return {"H1": self.H1.tolist(), "H2": self.H2.tolist()}
