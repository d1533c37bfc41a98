"""External joint-torque disturbances d(t) added to the plant: M·q̈ + h = u + d.

A disturbance is any callable ``d(t)`` or ``d(t, q, v)`` returning joint torques [N·m].
One that raises, or returns NaN or ±inf, is reported as a :class:`DisturbanceError` with
the time of the bad value (:func:`guard_disturbance` wraps a user's callable for a run).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from functools import partial

import numpy as np

from .exceptions import DisturbanceError, PdtilcError, ShapeError

__all__ = ["PaperDisturbance", "SinusoidDisturbance", "guard_disturbance", "paper_disturbance"]


class PaperDisturbance:
    """The paper's Case 2 disturbance d(t) = [3·sin t, 1 − e^(−t)] [N·m]."""

    n = 2

    def __call__(self, t: float) -> np.ndarray:
        """d(t) [N·m]."""
        return np.array([3.0 * np.sin(t), 1.0 - np.exp(-t)])

    def sample(self, times: np.ndarray) -> np.ndarray:
        """D on a grid, ``len(times) × 2``."""
        times = np.asarray(times, dtype=float)
        return np.column_stack([3.0 * np.sin(times), 1.0 - np.exp(-times)])

    def __repr__(self) -> str:
        return "paper_disturbance"


paper_disturbance = PaperDisturbance()
"""d(t) = [3·sin t, 1 − e^(−t)] [N·m], the paper's Case 2."""


def depends_on_state(disturbance: Callable[..., object]) -> bool:
    """True for ``d(t, q, v)``, False for ``d(t)``."""
    if hasattr(disturbance, "sample"):
        return False
    try:
        params = inspect.signature(disturbance).parameters.values()
    except (TypeError, ValueError):
        return False
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(positional) >= 3 or any(p.kind == p.VAR_POSITIONAL for p in params)


def sample_disturbance(disturbance: Callable[..., object], times: np.ndarray, n: int) -> np.ndarray:
    """Evaluate a time-only disturbance on a grid and check it gives n finite torques."""
    if hasattr(disturbance, "sample"):
        out = _evaluate(disturbance, lambda: disturbance.sample(times), float(times[0]) if len(times) else 0.0)
    else:
        out = np.array([_evaluate(disturbance, partial(disturbance, t), float(t)) for t in times])
    if out.shape != (len(times), n):
        raise ShapeError(
            f"disturbance {disturbance!r} gives shape {out.shape[1:] if out.ndim > 1 else out.shape} per "
            f"sample; the robot has {n} joints, so ({n},) is expected"
        )
    bad = ~np.all(np.isfinite(out), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise _non_finite(disturbance, float(times[i]), out[i])
    return out


def check_state_disturbance(value: object, n: int, disturbance: object, t: float = math.nan) -> np.ndarray:
    """Check one value of a state-dependent disturbance: shape (n,), finite."""
    arr = _as_torques(value, disturbance, t)
    if arr.shape != (n,):
        raise ShapeError(f"disturbance {disturbance!r} returned shape {arr.shape}; ({n},) is expected")
    if not np.all(np.isfinite(arr)):
        raise _non_finite(disturbance, t, arr)
    return arr


def _as_torques(value: object, disturbance: object, t: float) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise DisturbanceError(
            f"disturbance {disturbance!r} returned {value!r} at t = {t:.6g} s, not numbers [N·m]", time=t
        ) from err


def _evaluate(disturbance: object, call: Callable[[], object], t: float) -> np.ndarray:
    """Call the disturbance; its own exceptions become :class:`DisturbanceError` (ours pass through)."""
    try:
        value = call()
    except PdtilcError:
        raise
    except Exception as err:
        raise DisturbanceError(
            f"disturbance {disturbance!r} raised {type(err).__name__} at t = {t:.6g} s: {err}", time=t
        ) from err
    return _as_torques(value, disturbance, t)


def _non_finite(disturbance: object, t: float, value: np.ndarray) -> DisturbanceError:
    return DisturbanceError(
        f"disturbance {disturbance!r} returned non-finite torques {value.tolist()} at t = {t:.6g} s; "
        "a disturbance must give finite joint torques [N·m]",
        time=t,
    )


class _GuardedStateDisturbance:
    """d(t, q, v) whose exceptions and non-finite values become :class:`DisturbanceError`."""

    def __init__(self, disturbance: Callable[..., object]) -> None:
        self.disturbance = disturbance

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        value = _evaluate(self.disturbance, lambda: self.disturbance(t, q, v), float(t))
        if not np.all(np.isfinite(value)):
            raise _non_finite(self.disturbance, float(t), value)
        return value

    def __repr__(self) -> str:
        return repr(self.disturbance)


def guard_disturbance(disturbance: Callable[..., object] | None) -> Callable[..., object] | None:
    """The disturbance to simulate with: a state-dependent one wrapped so that it reports failures with t.

    A time-only disturbance is checked by :func:`sample_disturbance` when sampled, so it is returned as is.
    """
    if disturbance is None or not depends_on_state(disturbance):
        return disturbance
    return _GuardedStateDisturbance(disturbance)


class SinusoidDisturbance:
    """d_i(t) = offset_i + amplitude_i·sin(omega_i·t) [N·m], per joint (scalars broadcast)."""

    def __init__(self, amplitude: object, omega: object = 1.0, offset: object = 0.0, n: int | None = None) -> None:
        parts = [np.atleast_1d(np.asarray(x, dtype=float)) for x in (amplitude, omega, offset)]
        size = n if n is not None else max(len(x) for x in parts)
        for name, x in zip(("amplitude", "omega", "offset"), parts):
            if x.ndim != 1 or len(x) not in (1, size):
                raise ShapeError(f"SinusoidDisturbance {name} has {x.size} entries; expected 1 or {size}")
        self.amplitude, self.omega, self.offset = (np.broadcast_to(x, (size,)).copy() for x in parts)

    def __call__(self, t: float) -> np.ndarray:
        """d(t) [N·m]."""
        return self.offset + self.amplitude * np.sin(self.omega * t)

    def sample(self, times: np.ndarray) -> np.ndarray:
        """D on a grid, ``len(times) × n``."""
        return self.offset + self.amplitude * np.sin(np.outer(np.asarray(times, dtype=float), self.omega))

    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists, for metadata."""
        return {"amplitude": self.amplitude.tolist(), "omega": self.omega.tolist(), "offset": self.offset.tolist()}

    def __repr__(self) -> str:
        return f"SinusoidDisturbance({self.to_dict()})"
