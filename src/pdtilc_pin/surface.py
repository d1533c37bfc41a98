"""The predefined-time sliding surface of the paper (eq. 15), element-wise per joint.

With ``sig(x)^p = |x|^p·sign(x)`` and ``e = q − q_d`` [rad]::

    c     = π / (2·λ·Ts·√(a·b))                                   [1/s]
    φ(e)  = c·(a·sig(e)^(1−λ) + b·sig(e)^(1+λ))                    [rad/s]
    φ'(e) = c·(a·(1−λ)·|e|^(−λ) + b·(1+λ)·|e|^λ)                   [1/s]
    S0    = ė(0) + φ(e(0))
    S(t)  = ė(t) + φ(e(t)) − S0·exp(−α·t)      (exponential dropped for t > tΔ)
    Ṡ(t)  = ë(t) + φ'(e)·ė(t) + α·S0·exp(−α·t)

S(0) = 0 whatever the initial state. Once the exponential has died out, S ≡ 0 means
ė = −φ(e), which reaches e = 0 at ``t_s(e0) = (2·Ts/π)·arctan(√(b/a)·|e0|^λ) < Ts``: Ts is
the least upper bound of t_s for that equation, the predefined time. It does not bound the
settling of S ≡ 0 itself, which reads ė = −φ(e) + S0·exp(−α·t): the exponential first drives
e away (for ė(0) = 1e12 rad/s from e(0) = 0 the paper's surface reaches e = 0 at ≈ 8.12 s,
past Ts = 8 s). :meth:`PredefinedTimeSurface.surface_settling_time` integrates that equation.

Regularisation. φ'(e) ~ |e|^(−λ) is unbounded at 0, and the law feeds it back through
Ṡ (the H2·φ'(e)·ė term): with a fixed step dt the closed loop has a fast mode in which ė
relaxes at rate φ'(e), and an explicit step resolves it only while φ'(e)·dt stays O(1)
(RK4: stable for φ'·dt < 2.785). So φ' is capped where that product reaches γ::

    φ'_ε(e) = c·(a·(1−λ)·max(|e|, ε)^(−λ) + b·(1+λ)·|e|^λ),   ε = (c·a·(1−λ)·dt/γ)^(1/λ)

(:meth:`PredefinedTimeSurface.step_eps`, γ = :data:`DEFAULT_STEP_GAIN`), while φ in S keeps the
paper's exact form. Below ε, φ'_ε is not the derivative of φ: the cap acts on the derivative
(H2) channel only, whose loop gain is φ'·dt; the proportional (H1) channel meets φ's slope
through (H1/H2)·φ'·dt, too small to matter above rounding. The exact φ keeps the
finite-time (super-linear) attraction near 0, which sets the error floor: a smooth φ
with a bounded slope, consistent with φ', measured a floor about 100× higher (docs/numerics.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .exceptions import ParameterError

__all__ = ["DEFAULT_STEP_GAIN", "MIN_EPS", "PredefinedTimeSurface"]

DEFAULT_STEP_GAIN = 0.1
"""γ: the default ε makes the capped φ'(0)·dt equal γ (docs/numerics.md has the study that chose it)."""

MIN_EPS = 1e-100
"""Lower bound [rad] of the step-tied ε (for small λ the rule would underflow to 0, leaving φ' singular)."""


@dataclass(frozen=True)
class PredefinedTimeSurface:
    """Parameters of the time-varying predefined-time sliding surface.

    Attributes:
        Ts: predefined time [s], the least upper bound of t_s(e0) for ė = −φ(e) (S ≡ 0 once the
            exponential has died out; the exponential can delay the settling past Ts).
        lam: exponent λ, 0 < λ < 1.
        a, b: positive weights of the low- and high-power terms.
        alpha: decay rate α of the initial-value term S0·exp(−α·t) [1/s].
        t_delta: time [s] after which the exponential term is dropped (paper's tΔ);
            None keeps it for the whole trial, which avoids the jump of S at tΔ.
        eps: the |e| [rad] below which φ' is frozen at its value at ε (module docstring); ε = 0
            leaves φ' singular at 0. None (default) ties ε to the integration step: a trial
            runs with :meth:`at_step` (dt), while :meth:`dphi` called directly uses ε = 0.

    """

    Ts: float
    lam: float = 0.5
    a: float = 1.4
    b: float = 1.0
    alpha: float = 100.0
    t_delta: float | None = None
    eps: float | None = None

    def __post_init__(self) -> None:
        for name in ("Ts", "lam", "a", "b", "alpha"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParameterError(f"surface {name} must be a finite number, got {value!r}")
        if not 0.0 < self.lam < 1.0:
            raise ParameterError(
                f"surface lam (λ) must satisfy 0 < λ < 1, got {self.lam!r}; "
                "the paper's 'p = 7' reads as λ = 1/7 or λ = 0.7"
            )
        for name in ("Ts", "a", "b", "alpha"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"surface {name} must be > 0, got {getattr(self, name)!r}")
        eps = self.eps
        if eps is not None and (
            isinstance(eps, bool) or not isinstance(eps, (int, float)) or not math.isfinite(eps) or eps < 0.0
        ):
            raise ParameterError(f"surface eps (ε) must be None (tied to dt) or a finite number >= 0, got {eps!r}")
        if self.t_delta is not None and (not isinstance(self.t_delta, (int, float)) or not self.t_delta > 0.0):
            raise ParameterError(f"surface t_delta must be None or > 0 [s], got {self.t_delta!r}")

    @classmethod
    def paper(cls, lam: float = 0.5, Ts: float = 8.0) -> PredefinedTimeSurface:
        """Table 2: Ts = 8 s, a = 1.4, b = 1, α = 100 (λ = 0.5 by default; see docs/paper.md)."""
        return cls(Ts=Ts, lam=lam, a=1.4, b=1.0, alpha=100.0)

    @property
    def c(self) -> float:
        """Gain c = π / (2·λ·Ts·√(a·b)) [1/s]."""
        return math.pi / (2.0 * self.lam * self.Ts * math.sqrt(self.a * self.b))

    def step_eps(self, dt: float, gain: float = DEFAULT_STEP_GAIN) -> float:
        """ε = (c·a·(1−λ)·dt/γ)^(1/λ) [rad], at least :data:`MIN_EPS`: the |e| where the capped term·dt = γ.

        Then max φ'_ε·dt = γ + c·b·(1+λ)·|e|^λ·dt, the b-term being negligible near 0.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ParameterError(f"dt must be > 0 [s], got {dt!r}")
        if not (math.isfinite(gain) and gain > 0.0):
            raise ParameterError(f"the step gain γ must be > 0, got {gain!r}")
        return max(MIN_EPS, (self.c * self.a * (1.0 - self.lam) * dt / gain) ** (1.0 / self.lam))

    def at_step(self, dt: float) -> PredefinedTimeSurface:
        """The surface with ε resolved for step dt [s]: itself when ε is set, else ε = :meth:`step_eps`."""
        return self if self.eps is not None else replace(self, eps=self.step_eps(dt))

    def phi_dphi(self, e: np.typing.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(φ(e) [rad/s], φ'_ε(e) [1/s]) element-wise, as in the module docstring.

        The same arithmetic, in the same order, as ``pdtilc::Surface::phi`` (``_kernel/surface.hpp``):
        one power p = |e|^λ, |e|^(1−λ) = |e|/p and max(|e|, ε)^(−λ) = 1/max(p, ε^λ).
        ε = None counts as 0 here (φ'(0) = inf).
        """
        e = np.asarray(e, dtype=float)
        ae = np.abs(e)
        c, a, b, lam = self.c, self.a, self.b, self.lam
        epsl = (0.0 if self.eps is None else float(self.eps)) ** lam
        p = ae**lam
        with np.errstate(divide="ignore", invalid="ignore"):
            mag = c * (a * ae / p + b * ae * p)
            dphi = c * (a * (1.0 - lam) / np.maximum(p, epsl) + b * (1.0 + lam) * p)
        phi = np.where(ae > 0.0, np.where(e < 0.0, -mag, mag), 0.0)
        return phi, dphi

    def phi(self, e: np.typing.ArrayLike) -> np.ndarray:
        """φ(e) = c·(a·sig(e)^(1−λ) + b·sig(e)^(1+λ)) [rad/s]."""
        return self.phi_dphi(e)[0]

    def dphi(self, e: np.typing.ArrayLike) -> np.ndarray:
        """φ'_ε(e) = c·(a·(1−λ)·max(|e|, ε)^(−λ) + b·(1+λ)·|e|^λ) [1/s], finite at 0 when ε > 0."""
        return self.phi_dphi(e)[1]

    def decay(self, t: np.typing.ArrayLike) -> np.ndarray:
        """exp(−α·t), or 0 after tΔ: the weight of S0 in S at time t [s]."""
        t = np.asarray(t, dtype=float)
        out = np.exp(-self.alpha * t)
        if self.t_delta is not None:
            out = np.where(t <= self.t_delta, out, 0.0)
        return out

    def initial_value(self, e0: np.typing.ArrayLike, edot0: np.typing.ArrayLike) -> np.ndarray:
        """S0 = ė(0) + φ(e(0)) [rad/s]."""
        return np.asarray(edot0, dtype=float) + self.phi(e0)

    def value(self, t: float, e: np.ndarray, edot: np.ndarray, s0: np.ndarray) -> np.ndarray:
        """S(t) = ė + φ(e) − S0·exp(−α·t) [rad/s]."""
        return np.asarray(edot) + self.phi(e) - np.asarray(s0) * self.decay(t)

    def derivative(self, t: float, e: np.ndarray, edot: np.ndarray, eddot: np.ndarray, s0: np.ndarray) -> np.ndarray:
        """Ṡ(t) = ë + φ'(e)·ė + α·S0·exp(−α·t) [rad/s²]."""
        return np.asarray(eddot) + self.dphi(e) * edot + self.alpha * np.asarray(s0) * self.decay(t)

    def settling_time(self, e0: np.typing.ArrayLike) -> np.ndarray:
        """Theorem 2's time for ė = −φ(e) to reach 0 from e0: (2·Ts/π)·arctan(√(b/a)·|e0|^λ) [s], < Ts.

        That is S ≡ 0 without its S0·exp(−α·t) term; with it, see :meth:`surface_settling_time`.
        """
        ae = np.abs(np.asarray(e0, dtype=float))
        return 2.0 * self.Ts / math.pi * np.arctan(math.sqrt(self.b / self.a) * ae**self.lam)

    def surface_settling_time(
        self, e0: np.typing.ArrayLike, edot0: np.typing.ArrayLike, tol: float, *, neglect: float = 1e-9
    ) -> np.ndarray:
        """The time after which |e| ≤ ``tol`` for good on S ≡ 0, from e(0) = e0, ė(0) = ė0 [s], per joint.

        S ≡ 0 is the scalar equation ė = −φ(e) + S0·w(t), S0 = ė0 + φ(e0), w = exp(−α·t) (0 after tΔ).
        From t_tol, the time from which |S0·w(t)| ≤ φ(tol), |e| ≤ tol is invariant (at |e| = tol,
        ė·sign(e) = −φ(tol) + |S0·w| ≤ 0). Each joint is integrated (LSODA, rtol 1e-10) over [0, t_tol]:
        if then |e| ≤ tol, the answer is the last exit from |e| ≤ tol on that span (0 if none);
        else the integration goes on until |e| comes down to tol (an event: the answer), or up to
        t1, where |S0·w(t1)| ≤ ``neglect``·φ(tol), after which the rest is Theorem 2's closed form
        t_s(e(t1)) − t_s(tol). Stopping at t_tol keeps the integration out of |e| < tol, where the
        quasi-static branch φ(e) = S0·w(t) makes the equation ever stiffer (φ' unbounded at 0). This
        is the settling a run on the surface shows; it exceeds Ts when |S0| is large (module docstring).

        Raises:
            ParameterError: tol not > 0, or e0 and ė0 of different shapes.

        """
        if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not (math.isfinite(tol) and tol > 0.0):
            raise ParameterError(f"settling tolerance tol must be a number > 0 [rad], got {tol!r}")
        e0a, ed0a = np.asarray(e0, dtype=float), np.asarray(edot0, dtype=float)
        if e0a.shape != ed0a.shape:
            raise ParameterError(f"e0 {e0a.shape} and edot0 {ed0a.shape} must have one shape")
        e_flat, s0 = e0a.ravel(), self.initial_value(e0a, ed0a).ravel()
        phi_tol = float(self.phi(float(tol)))
        out = np.array([self._settle_on_surface(float(e), float(c), tol, phi_tol, neglect) for e, c in zip(e_flat, s0)])
        return out.reshape(e0a.shape)

    def _forcing_below(self, s0: float, level: float) -> float:
        """The time from which |S0·w(t)| ≤ level [s] (0 if already; capped at tΔ, where w drops to 0)."""
        t = math.log(abs(s0) / level) / self.alpha if abs(s0) > level else 0.0
        return min(t, self.t_delta) if self.t_delta is not None else t

    def _settle_on_surface(self, e0: float, s0: float, tol: float, phi_tol: float, neglect: float) -> float:
        """One joint of :meth:`surface_settling_time`: its settling time on S ≡ 0 [s]."""
        from scipy.integrate import solve_ivp
        from scipy.optimize import brentq

        t_tol = self._forcing_below(s0, phi_tol)
        if t_tol == 0.0 and abs(e0) <= tol:  # inside, and |e| ≤ tol is invariant from the start
            return 0.0

        c, a, b, lam = self.c, self.a, self.b, self.lam

        def rhs(t: float, y: np.ndarray) -> np.ndarray:
            forcing = s0 * math.exp(-self.alpha * t) if self.t_delta is None or t < self.t_delta else 0.0
            # φ(e) of :meth:`phi_dphi` on the one float, its arithmetic in its order with libm's pow (as the
            # kernel's surface.hpp) instead of numpy's vectorised one: equal to ~1e-15, no array per call
            e = float(y[0])
            ae = abs(e)
            p = ae**lam
            mag = c * (a * ae / p + b * ae * p) if ae > 0.0 else 0.0
            return np.array([(mag if e < 0.0 else -mag) + forcing])

        def integrate(t0: float, t_end: float, y0: float, events: Any = None) -> Any:
            sol = solve_ivp(rhs, (t0, t_end), [y0], method="LSODA", rtol=1e-10, atol=1e-6 * tol, dense_output=True,
                            events=events)  # fmt: skip
            if not sol.success:
                raise ParameterError(f"the surface dynamics could not be integrated from e0 = {e0!r}, S0 = {s0!r}")
            return sol

        first = integrate(0.0, t_tol, e0) if t_tol > 0.0 else None
        e_tol = float(first.y[0, -1]) if first is not None else e0
        if first is not None and abs(e_tol) <= tol:  # settled for good by t_tol: the last time |e| came down to tol
            grid = np.linspace(0.0, t_tol, 4001)
            above = np.flatnonzero(np.abs(first.sol(grid)[0]) > tol)
            if len(above) == 0:
                return 0.0
            i = int(above[-1])
            return float(brentq(lambda t: abs(float(first.sol(t)[0])) - tol, grid[i], grid[i + 1], xtol=1e-12))
        t1 = max(self._forcing_below(s0, neglect * phi_tol), t_tol)

        def inside(t: float, y: np.ndarray) -> float:
            return abs(float(y[0])) - tol

        inside.terminal = True  # type: ignore[attr-defined]
        inside.direction = -1  # type: ignore[attr-defined]
        rest = integrate(t_tol, t1, e_tol, events=inside) if t1 > t_tol else None
        if rest is not None and len(rest.t_events[0]):
            return float(rest.t_events[0][0])
        e_end = float(rest.y[0, -1]) if rest is not None else e_tol
        return float(t1 + self.settling_time(e_end) - self.settling_time(tol))
