"""Joint-space reference trajectories with analytic derivatives.

A reference is any object with ``position(t)``, ``velocity(t)`` and
``acceleration(t)`` returning joint vectors [rad, rad/s, rad/s²] at a time t [s].
It may also offer ``sample(times) -> (qd, vd, ad)`` (each ``len(times) × n``) to be
evaluated on a whole grid at once; :func:`sample_reference` falls back to a loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .exceptions import ParameterError, ShapeError

__all__ = ["Reference", "SinusoidReference", "sample_reference"]


@runtime_checkable
class Reference(Protocol):
    """What the simulator needs of a reference trajectory."""

    def position(self, t: float) -> np.ndarray:
        """q_d(t) [rad]."""
        ...

    def velocity(self, t: float) -> np.ndarray:
        """q̇_d(t) [rad/s]."""
        ...

    def acceleration(self, t: float) -> np.ndarray:
        """q̈_d(t) [rad/s²]."""
        ...


def _as_1d(x: object, name: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(x, dtype=float))
    if arr.ndim != 1:
        raise ShapeError(f"SinusoidReference {name} must be a scalar or a vector, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"SinusoidReference {name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, eq=False)
class SinusoidReference:
    """q_d,i(t) = offset_i + amplitude_i·sin(omega_i·t + phase_i), per joint i.

    Attributes:
        amplitude: [rad]; omega: angular frequency [rad/s]; phase: [rad]; offset: [rad].
        Scalars broadcast to every joint; the joint count is the longest vector's.

    """

    # Any array-like on input; float vectors of length n after __post_init__.
    amplitude: Any
    omega: Any
    phase: Any = field(default_factory=lambda: np.zeros(1))
    offset: Any = field(default_factory=lambda: np.zeros(1))

    def __post_init__(self) -> None:
        parts = {k: _as_1d(getattr(self, k), k) for k in ("amplitude", "omega", "phase", "offset")}
        n = max(len(v) for v in parts.values())
        for key, value in parts.items():
            if len(value) not in (1, n):
                raise ShapeError(f"SinusoidReference {key} has {len(value)} entries; expected 1 or {n} (one per joint)")
            object.__setattr__(self, key, np.broadcast_to(value, (n,)).copy())

    @classmethod
    def paper(cls) -> SinusoidReference:
        """The paper's reference q_d = [sin 3t, cos 3t] [rad]."""
        return cls(amplitude=[1.0, 1.0], omega=[3.0, 3.0], phase=[0.0, np.pi / 2], offset=[0.0, 0.0])

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.amplitude)

    def position(self, t: float) -> np.ndarray:
        """q_d(t) [rad]."""
        return self.offset + self.amplitude * np.sin(self.omega * t + self.phase)

    def velocity(self, t: float) -> np.ndarray:
        """q̇_d(t) = A·ω·cos(ω·t + φ) [rad/s]."""
        return self.amplitude * self.omega * np.cos(self.omega * t + self.phase)

    def acceleration(self, t: float) -> np.ndarray:
        """q̈_d(t) = −A·ω²·sin(ω·t + φ) [rad/s²]."""
        return -self.amplitude * self.omega**2 * np.sin(self.omega * t + self.phase)

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, q̇_d, q̈_d) on a grid, each ``len(times) × n``."""
        arg = np.outer(np.asarray(times, dtype=float), self.omega) + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return (
            self.offset + self.amplitude * s,
            self.amplitude * self.omega * c,
            -self.amplitude * self.omega**2 * s,
        )

    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists, for metadata and config files."""
        return {k: getattr(self, k).tolist() for k in ("amplitude", "omega", "phase", "offset")}


def sample_reference(reference: Any, times: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate any reference on ``times`` and check it gives n joints."""
    times = np.asarray(times, dtype=float)
    if hasattr(reference, "sample"):
        qd, vd, ad = (np.asarray(x, dtype=float) for x in reference.sample(times))
    else:
        for method in ("position", "velocity", "acceleration"):
            if not callable(getattr(reference, method, None)):
                raise ShapeError(
                    f"reference {reference!r} has no {method}(t) method; a reference needs "
                    "position(t), velocity(t) and acceleration(t)"
                )
        qd = np.array([reference.position(t) for t in times], dtype=float)
        vd = np.array([reference.velocity(t) for t in times], dtype=float)
        ad = np.array([reference.acceleration(t) for t in times], dtype=float)
    for name, arr in (("position", qd), ("velocity", vd), ("acceleration", ad)):
        if arr.shape != (len(times), n):
            raise ShapeError(
                f"reference {name} gives shape {arr.shape[1:] if arr.ndim > 1 else arr.shape} per sample; "
                f"the robot has {n} joints, so ({n},) is expected"
            )
        if not np.all(np.isfinite(arr)):
            raise ParameterError(f"reference {name} is not finite at t = {times[~np.isfinite(arr).all(1)][0]} s")
    return qd, vd, ad
