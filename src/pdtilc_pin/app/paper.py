"""The paper's experiment (§5, Tables 1–2): Case 1, Case 2, claims, sensitivity.

Ambiguities are exposed, not hidden (docs/paper.md): the trial length (text 20 s,
Table 2 30 s; default 20 s and both reported), λ ("p = 7" is not a valid λ; default
0.5 with λ ∈ {1/7, 0.5, 0.7} reported), and the integrator (fixed-step RK4, 1 ms).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..disturbance import paper_disturbance
from ..laws import PDTypeILC
from ..learning import run_ilc
from ..references import SinusoidReference
from ..results import ILCResult
from ..robot import Robot, load_robot
from ..surface import PredefinedTimeSurface
from .report import Claim

__all__ = [
    "LAMBDA_READINGS",
    "PREMISE_AFTER_S",
    "PAPER_MAE_CLAIM",
    "PAPER_TORQUE_CLAIM",
    "PaperSetup",
    "evaluate_claims",
    "run_paper_case",
]

PAPER_TRIALS = 10
PAPER_DURATION = 20.0  # [s], the text's value; Table 2 says 30 s
PAPER_TS = 8.0  # [s]
PAPER_MAE_CLAIM = 0.004  # [rad], "lower than 0.004" from trial 2
PAPER_TORQUE_CLAIM = (60.0, 30.0)  # [N·m], u1 and u2 "after the first few seconds"
LAMBDA_READINGS = (1.0 / 7.0, 0.5, 0.7)
SETTLING_SLACK_S = 0.05  # [s], allowance for the 1 ms grid and the settling tolerance
PREMISE_AFTER_S = 0.1  # [s], |S| is measured from here on (the S0·exp(−α·t) transient is over)


@dataclass(frozen=True)
class PaperSetup:
    """Everything of Table 1–2 except the trial count and length."""

    lam: float = 0.5
    Ts: float = PAPER_TS
    dt: float = 1e-3
    robot: Robot = field(default_factory=lambda: load_robot("two_link"), compare=False)

    @property
    def surface(self) -> PredefinedTimeSurface:
        """Ts = 8 s, a = 1.4, b = 1, α = 100, and this setup's λ."""
        return PredefinedTimeSurface.paper(lam=self.lam, Ts=self.Ts)

    @property
    def law(self) -> PDTypeILC:
        """H1 = diag(1500, 800), H2 = diag(1500, 400)."""
        return PDTypeILC.paper()

    @property
    def reference(self) -> SinusoidReference:
        """q_d = [sin 3t, cos 3t]."""
        return SinusoidReference.paper()


def run_paper_case(
    case: int,
    *,
    trials: int = PAPER_TRIALS,
    duration: float = PAPER_DURATION,
    lam: float = 0.5,
    seed: int | None = 0,
    setup: PaperSetup | None = None,
    progress: Callable[..., None] | bool | None = None,
    initial_states: np.ndarray | None = None,
) -> ILCResult:
    """Case 1 (no disturbance) or Case 2 (d(t) = [3·sin t, 1 − e^(−t)])."""
    if case not in (1, 2):
        raise ValueError(f"case must be 1 or 2, got {case!r}")
    setup = setup or PaperSetup(lam=lam)
    if setup.lam != lam:
        setup = PaperSetup(lam=lam, Ts=setup.Ts, dt=setup.dt, robot=setup.robot)
    return run_ilc(
        setup.robot,
        setup.reference,
        setup.surface,
        setup.law,
        trials=trials,
        duration=duration,
        dt=setup.dt,
        seed=seed,
        initial_states=initial_states,
        disturbance=paper_disturbance if case == 2 else None,
        progress=progress,
    )


def identical_x0_run(result: ILCResult, setup: PaperSetup | None = None) -> ILCResult:
    """The same run with Theorem 3's premise: trial 1's initial state repeated in every trial.

    Same trials, duration, λ, dt and disturbance (Case 2 when the run had one) as ``result``.
    """
    meta = result.meta
    lam, dt = float(meta["surface"]["lam"]), float(meta["dt"])
    setup = setup if setup is not None and setup.lam == lam and setup.dt == dt else PaperSetup(lam=lam, dt=dt)
    x0 = np.repeat(result.trials[0].x0[None, :], len(result), axis=0)
    return run_paper_case(
        2 if meta.get("disturbance") else 1,
        trials=len(result),
        duration=float(meta["duration"]),
        lam=lam,
        setup=setup,
        initial_states=x0,
    )


def surface_after(result: ILCResult, start: float = PREMISE_AFTER_S) -> np.ndarray:
    """Per trial, max |S| over t ≥ ``start`` [rad/s] (every joint)."""
    return np.array([float(np.abs(t.s[t.t >= start - 1e-12]).max()) for t in result.trials])


def _first_trial_below(mae: np.ndarray, threshold: float) -> int | None:
    """First 1-based trial from which every later trial has all joints below threshold."""
    ok = np.all(mae < threshold, axis=1)
    for k in range(len(ok)):
        if np.all(ok[k:]):
            return k + 1
    return None


def evaluate_claims(
    case1: ILCResult | None, case2: ILCResult | None, *, case1_identical: ILCResult | bool | None = True
) -> list[Claim]:
    """Set each claim of the paper beside what the runs measured.

    ``case1_identical``: Case 1 run with trial 1's x0 in every trial (Theorem 3's premise), True to run
    it here (:func:`identical_x0_run`), None or False to leave the premise unmeasured.
    """
    claims: list[Claim] = []
    for label, result in (("Case 1", case1), ("Case 2", case2)):
        if result is None or len(result) < 2:
            continue
        mae = result.mae_after_ts
        worst = float(mae[1:].max())
        claims.append(
            Claim(
                f"{label}: mean absolute error after Ts below {PAPER_MAE_CLAIM} from trial 2",
                "max over trials ≥ 2 and joints of mean |e| over [Ts, T]",
                f"{worst:.2e} rad (trial 1: {', '.join(f'{x:.2e}' for x in mae[0])})",
                worst < PAPER_MAE_CLAIM,
            )
        )
        first = _first_trial_below(mae, PAPER_MAE_CLAIM)
        claims.append(
            Claim(
                f"{label}: converged after two trials",
                f"first trial from which every trial stays below {PAPER_MAE_CLAIM} rad on all joints",
                f"trial {first}" if first else "never",
                first is not None and first <= 2,
            )
        )
        peak = result.peak_torque_after_transient[-1]
        window = result.metrics[-1].transient_s
        claims.append(
            Claim(
                f"{label}: torque below {PAPER_TORQUE_CLAIM[0]:g} N·m (u1) and {PAPER_TORQUE_CLAIM[1]:g} N·m (u2) "
                "after the first seconds",
                f"max |u| over [{window:g} s, T] at the last trial",
                f"{peak[0]:.1f} N·m, {peak[1]:.1f} N·m",
                bool(peak[0] < PAPER_TORQUE_CLAIM[0] and peak[1] < PAPER_TORQUE_CLAIM[1]),
            )
        )
        settle, bound = result.settling_time[1:], result.settling_bound[1:]
        claims.append(
            Claim(
                f"{label}: the error reaches zero before the predefined time Ts = {result.surface.Ts:g} s",
                f"trials ≥ 2: measured settling time (|e| ≤ {result.metrics[0].settle_tol:g} rad for good) ≤ Ts",
                f"latest {np.max(settle):.3f} s (on S ≡ 0: up to {np.max(bound):.3f} s)",
                bool(np.all(settle <= result.surface.Ts)),
            )
        )
        late = settle > bound + SETTLING_SLACK_S
        s_before = max(float(np.abs(t.s[t.t < result.surface.Ts]).max()) for t in result.trials[1:])
        claims.append(
            Claim(
                f"{label}: Theorem 2: on the surface the error settles in a time set by e(0) (t_s(e(0)) < Ts once "
                "S0·exp(−α·t) has died out)",
                f"trials ≥ 2, each joint: measured settling ≤ that of the exact surface dynamics S ≡ 0 "
                f"(ė = −φ(e) + S0·exp(−α·t) from the trial's e(0), ė(0)) + {SETTLING_SLACK_S:g} s",
                f"{int(late.sum())} of {late.size} trial-joints settle later (worst by "
                f"{float(np.max(settle - bound)):.2f} s). The run is not on the surface before Ts: max |S| over "
                f"[0, Ts) in trials ≥ 2 is {s_before:.2g} rad/s, since each trial starts from a new state and the "
                "memory holds the torque of another error path there",
                not bool(late.any()),
            )
        )
        claims.append(
            Claim(
                f"{label}: Theorem 3's condition ρ((I − B·H2)⁻¹) < 1 (its premise, the same x0 every trial: "
                "see the premise row)",
                "max of ρ along every trial, B = M⁻¹(q(t)) the inverse mass matrix",
                f"{float(np.max(result.rho_max)):.4f}",
                bool(np.max(result.rho_max) < 1.0),
            )
        )
    if case1 is not None and len(case1) >= 2 and case1_identical is not None and case1_identical is not False:
        same = identical_x0_run(case1) if case1_identical is True else case1_identical
        claims.append(premise_claim(case1, same))
    if case1 is not None and case2 is not None and len(case1) >= 2 and len(case2) >= 2:
        m1, m2 = case1.mae_after_ts, case2.mae_after_ts
        ratio = float(np.max(m2[-1] / m1[-1]))
        f1, f2 = _first_trial_below(m1, PAPER_MAE_CLAIM), _first_trial_below(m2, PAPER_MAE_CLAIM)
        claims.append(
            Claim(
                "The disturbance changes neither accuracy nor convergence",
                "last-trial mean |e| of Case 2 within 10× of Case 1, and the same convergence trial",
                f"ratio Case 2 / Case 1 = {ratio:.3g}; convergence trial {f1} vs {f2}",
                bool(ratio < 10.0 and f1 == f2),
            )
        )
    return claims


def premise_claim(random_x0: ILCResult, identical_x0: ILCResult) -> Claim:
    """Theorem 3's premise (the same x0 every trial) against the paper's random x0, measured both ways.

    Theorem 3 proves S_k → 0 on the whole trial for identical initial states; with a new x0 in
    every trial the memory holds the torque of another error path and S stays away from 0 before
    Ts. Measured: max |S| over t ≥ :data:`PREMISE_AFTER_S` in trials ≥ 2 of both runs.
    """
    rnd, same = surface_after(random_x0)[1:], surface_after(identical_x0)[1:]
    tail = same[1:] if len(same) > 1 else same
    return Claim(
        "Case 1: Theorem 3's premise, the same initial state x0 in every trial",
        f"max |S| over t ≥ {PREMISE_AFTER_S:g} s in trials ≥ 2: the paper's random x0 against trial 1's x0 repeated",
        f"random x0 (the paper's experiment): {rnd.min():.2g}–{rnd.max():.2g} rad/s; identical x0: "
        f"{same[0]:.2g} rad/s at trial 2, at most {tail.max():.2g} rad/s after",
        False,
    )
