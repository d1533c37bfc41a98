"""The predefined-time sliding surface of the paper (eq. 15), element-wise per joint.

With ``sig(x)^p = |x|^p·sign(x)`` and ``e = q − q_d`` [rad]::

    c     = π / (2·λ·Ts·√(a·b))                                   [1/s]
    φ(e)  = c·(a·sig(e)^(1−λ) + b·sig(e)^(1+λ))                    [rad/s]
    φ'(e) = c·(a·(1−λ)·max(|e|, ε)^(−λ) + b·(1+λ)·|e|^λ)           [1/s]
    S0    = ė(0) + φ(e(0))
    S(t)  = ė(t) + φ(e(t)) − S0·exp(−α·t)      (exponential dropped for t > tΔ)
    Ṡ(t)  = ë(t) + φ'(e)·ė(t) + α·S0·exp(−α·t)

S(0) = 0 whatever the initial state. On S ≡ 0, once the exponential has died out,
each joint obeys ė = −φ(e) and reaches e = 0 at
``t_s(e0) = (2·Ts/π)·arctan(√(b/a)·|e0|^λ) < Ts``: Ts is the predefined time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .exceptions import ParameterError

__all__ = ["PredefinedTimeSurface"]

DEFAULT_EPS = 1e-9
"""Default regularisation of |e|^(−λ) in φ' [rad]: far below any error the integrator resolves."""


@dataclass(frozen=True)
class PredefinedTimeSurface:
    """Parameters of the time-varying predefined-time sliding surface.

    Attributes:
        Ts: predefined time [s], the least upper bound of the settling time on S = 0.
        lam: exponent λ, 0 < λ < 1.
        a, b: positive weights of the low- and high-power terms.
        alpha: decay rate α of the initial-value term S0·exp(−α·t) [1/s].
        t_delta: time [s] after which the exponential term is dropped (paper's tΔ);
            None keeps it for the whole trial, which avoids the jump of S at tΔ.
        eps: regularisation ε [rad] of the singular |e|^(−λ) in φ'; ε = 0 leaves it singular.

    """

    Ts: float
    lam: float = 0.5
    a: float = 1.4
    b: float = 1.0
    alpha: float = 100.0
    t_delta: float | None = None
    eps: float = DEFAULT_EPS

    def __post_init__(self) -> None:
        for name in ("Ts", "lam", "a", "b", "alpha", "eps"):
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
        if self.eps < 0.0:
            raise ParameterError(f"surface eps (ε) must be >= 0, got {self.eps!r}")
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

    def phi(self, e: np.typing.ArrayLike) -> np.ndarray:
        """φ(e) = c·(a·sig(e)^(1−λ) + b·sig(e)^(1+λ)) [rad/s]."""
        e = np.asarray(e, dtype=float)
        ae = np.abs(e)
        return self.c * np.sign(e) * (self.a * ae ** (1.0 - self.lam) + self.b * ae ** (1.0 + self.lam))

    def dphi(self, e: np.typing.ArrayLike) -> np.ndarray:
        """φ'(e) = c·(a·(1−λ)·max(|e|, ε)^(−λ) + b·(1+λ)·|e|^λ) [1/s], finite at 0 when ε > 0."""
        ae = np.abs(np.asarray(e, dtype=float))
        with np.errstate(divide="ignore"):
            low = np.maximum(ae, self.eps) ** (-self.lam)
        return self.c * (self.a * (1.0 - self.lam) * low + self.b * (1.0 + self.lam) * ae**self.lam)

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
        """Settling time on S = 0: (2·Ts/π)·arctan(√(b/a)·|e0|^λ) [s], element-wise, < Ts."""
        ae = np.abs(np.asarray(e0, dtype=float))
        return 2.0 * self.Ts / math.pi * np.arctan(math.sqrt(self.b / self.a) * ae**self.lam)
