"""The trial's data types, at the bottom of the package: the sample grid and one trial's arrays.

Laws, the controller, the engines and the results all import them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .exceptions import ParameterError

__all__ = ["DEFAULT_DIVERGENCE_BOUND", "SIGNALS", "TimeGrid", "Trial"]

DEFAULT_DIVERGENCE_BOUND = 1.0e4
"""A trial diverges when some |q| [rad] or |q̇| [rad/s] exceeds this, or turns non-finite."""

SIGNALS = ("q", "v", "qdd", "u", "e", "edot", "s", "sdot")
"""The per-sample signals every engine records (samples × n each): q, q̇, q̈, u, e, ė, S, Ṡ."""


@dataclass(frozen=True)
class TimeGrid:
    """The sample grid t_i = i·dt, i = 0..N, and its half-step grid for RK4 stages."""

    duration: float
    dt: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"dt must be > 0 [s], got {self.dt!r}")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ParameterError(f"duration must be > 0 [s], got {self.duration!r}")
        steps = self.duration / self.dt
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ParameterError(
                f"duration {self.duration!r} s must be a whole number of steps dt = {self.dt!r} s "
                f"(it is {steps:.6g} steps)"
            )

    @property
    def steps(self) -> int:
        """Number of steps N."""
        return int(round(self.duration / self.dt))

    @property
    def times(self) -> np.ndarray:
        """t_i [s], N + 1 samples."""
        return np.arange(self.steps + 1) * self.dt

    @property
    def half_times(self) -> np.ndarray:
        """t_j = j·dt/2 [s], 2N + 1 samples: the RK4 stage times."""
        return np.arange(2 * self.steps + 1) * (0.5 * self.dt)


@dataclass(eq=False)
class Trial:
    """One simulated trial on the sample grid (N + 1 samples, n joints).

    Attributes:
        t: times [s]; q, v, qdd: joint positions, velocities, accelerations
        [rad, rad/s, rad/s²]; u: applied torque [N·m]; e, edot: tracking error and
        its rate; s, sdot: sliding surface S and Ṡ; rho: ρ((I − M⁻¹·H2)⁻¹) at each
        sample; x0: initial state (q then v); s0: S0 = ė(0) + φ(e(0)).

    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    qdd: np.ndarray
    u: np.ndarray
    e: np.ndarray
    edot: np.ndarray
    s: np.ndarray
    sdot: np.ndarray
    rho: np.ndarray
    x0: np.ndarray
    s0: np.ndarray

    ARRAYS = ("t", "q", "v", "qdd", "u", "e", "edot", "s", "sdot", "rho", "x0", "s0")
