"""A reference given by samples, interpolated so that q_d, q̇_d, q̈_d are continuous (``type = "sampled"``).

Two interpolants, both piecewise quintic and C² (q_d, q̇_d, q̈_d continuous):

- positions only: the quintic interpolating spline through (t_i, q_i) (scipy's
  ``make_interp_spline``, k = 5; C⁴ inside). ``ends = "rest"`` clamps q̇ = q̈ = 0 at the
  first and last sample (from 2 samples on; with 2 it is the minimum-jerk move);
  ``ends = "free"`` uses not-a-knot ends (6 samples or more) for data that do not start
  and end at rest;
- positions, velocities (and accelerations): the quintic Hermite interpolant matching
  q_i, q̇_i, q̈_i at every sample (scipy's ``BPoly.from_derivatives``), exact at the samples.
  Missing accelerations are the central differences of the velocities (0 at rest ends).

Before the first and after the last sample the reference holds that sample's position
with q̇_d = q̈_d = 0, which keeps it C² when the ends are at rest.

This type is metadata-only (no config keys): it stores a user's Python reference by its
samples on the run's grid, and is the base of the ``waypoints`` and ``csv`` types.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from scipy.interpolate import PPoly, make_interp_spline

from ..exceptions import ConfigError, ParameterError, ShapeError
from .base import register_reference

__all__ = ["ENDS", "SampledReference", "quintic_hermite"]

ENDS = ("rest", "free")
"""``rest``: q̇ = q̈ = 0 at the first and last sample; ``free``: not-a-knot ends."""

MIN_FREE_SAMPLES = 6  # a not-a-knot quintic spline needs k + 1 samples


def _times(times: object, what: str) -> np.ndarray:
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        raise ShapeError(f"{what} times must be a list of at least 2 times [s], got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ParameterError(f"{what} times must be finite, got {t[~np.isfinite(t)][0]!r}")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise ParameterError(
            f"{what} times must increase strictly; sample {i + 1} is at t = {t[i + 1]!r} s after t = {t[i]!r} s"
        )
    return t


def _samples(values: object, m: int, what: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1 and n in (None, 1):
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] != m or (n is not None and arr.shape[1] != n):
        expected = f"({m}, {n if n is not None else 'n'})"
        raise ShapeError(
            f"{what} must have shape {expected} (one row per sample, one column per joint), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        i, j = np.argwhere(~np.isfinite(arr))[0]
        raise ParameterError(f"{what} must be finite; sample {i + 1}, joint {j + 1} is {arr[i, j]!r}")
    return arr


def quintic_hermite(t: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> PPoly:
    """The piecewise quintic matching q, q̇, q̈ at every t_i (m samples × n joints), as a scipy ``PPoly``.

    On [t_i, t_i + h] with τ = t − t_i: q(τ) = q_i + v_i·τ + a_i·τ²/2 + c3·τ³ + c4·τ⁴ + c5·τ⁵, where, with
    Δ = q_{i+1} − q_i − v_i·h − a_i·h²/2, Δv = v_{i+1} − v_i − a_i·h and Δa = a_{i+1} − a_i,
    c3 = (10Δ − 4Δv·h + Δa·h²/2)/h³, c4 = (−15Δ + 7Δv·h − Δa·h²)/h⁴, c5 = (6Δ − 3Δv·h + Δa·h²/2)/h⁵.
    """
    h = np.diff(t)[:, None]
    q0, v0, a0 = q[:-1], v[:-1], a[:-1]
    dq = q[1:] - q0 - v0 * h - 0.5 * a0 * h**2
    dv = v[1:] - v0 - a0 * h
    da = a[1:] - a0
    c3 = (10.0 * dq - 4.0 * dv * h + 0.5 * da * h**2) / h**3
    c4 = (-15.0 * dq + 7.0 * dv * h - da * h**2) / h**4
    c5 = (6.0 * dq - 3.0 * dv * h + 0.5 * da * h**2) / h**5
    return PPoly(np.stack([c5, c4, c3, 0.5 * a0, v0, q0]), t)


class SampledReference:
    """q_d through samples (t_i, q_i[, q̇_i[, q̈_i]]), C² piecewise quintic; held outside [t_0, t_m].

    Args:
        times: m strictly increasing times [s].
        positions: m × n joint positions [rad or m].
        velocities, accelerations: optional m × n [rad/s, rad/s²]; see the module docstring.
        ends: ``"rest"`` or ``"free"`` (positions-only interpolation).
        source: where the samples came from (a file name, a qualified class name).
        joint_names: the joints the columns belong to, if known.

    """

    name: ClassVar[str] = "sampled"
    keys: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        times: object,
        positions: object,
        velocities: object | None = None,
        accelerations: object | None = None,
        *,
        ends: str = "rest",
        source: str | None = None,
        joint_names: Sequence[str] | None = None,
    ) -> None:
        what = type(self).__name__
        if ends not in ENDS:
            raise ParameterError(f"{what} ends must be one of {', '.join(map(repr, ENDS))}; got {ends!r}")
        t = _times(times, what)
        q = _samples(positions, len(t), f"{what} positions")
        n = q.shape[1]
        v = None if velocities is None else _samples(velocities, len(t), f"{what} velocities", n)
        a = None if accelerations is None else _samples(accelerations, len(t), f"{what} accelerations", n)
        if a is not None and v is None:
            raise ParameterError(f"{what}: accelerations need velocities too")
        if joint_names is not None and len(joint_names) != n:
            raise ShapeError(f"{what} has {n} columns but {len(joint_names)} joint names {list(joint_names)}")
        self.times, self.positions, self.velocities, self.accelerations = t, q, v, a
        self.ends, self.source = ends, source
        self.joint_names = list(joint_names) if joint_names is not None else None
        self._curve = self._interpolant()
        self._d1 = self._curve.derivative(1)
        self._d2 = self._curve.derivative(2)

    def _interpolant(self) -> Any:
        t, q, v = self.times, self.positions, self.velocities
        n = q.shape[1]
        if v is None:
            if self.ends == "rest":
                zero = [(1, np.zeros(n)), (2, np.zeros(n))]
                return make_interp_spline(t, q, k=5, bc_type=(zero, zero))
            if len(t) < MIN_FREE_SAMPLES:
                raise ParameterError(
                    f"{type(self).__name__} with ends = 'free' needs at least {MIN_FREE_SAMPLES} samples, "
                    f"got {len(t)}; use ends = 'rest' or give more samples"
                )
            return make_interp_spline(t, q, k=5)
        a = self.accelerations
        if a is None:
            a = np.gradient(v, t, axis=0)
            if self.ends == "rest":
                a[0] = a[-1] = 0.0
        return quintic_hermite(t, q, v, a)

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.positions.shape[1])

    @property
    def end_time(self) -> float:
        """The last sample's time [s]; the reference holds after it."""
        return float(self.times[-1])

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, q̇_d, q̈_d) on a grid, each ``len(times) × n`` [rad, rad/s, rad/s²]."""
        tt = np.atleast_1d(np.asarray(times, dtype=float))
        inside = np.clip(tt, self.times[0], self.times[-1])
        q = np.asarray(self._curve(inside), dtype=float)
        v = np.asarray(self._d1(inside), dtype=float)
        a = np.asarray(self._d2(inside), dtype=float)
        held = (tt < self.times[0]) | (tt > self.times[-1])
        v[held] = 0.0
        a[held] = 0.0
        return q, v, a

    def position(self, t: float) -> np.ndarray:
        """q_d(t) [rad]."""
        return self.sample(np.array([t]))[0][0]

    def velocity(self, t: float) -> np.ndarray:
        """q̇_d(t) [rad/s]."""
        return self.sample(np.array([t]))[1][0]

    def acceleration(self, t: float) -> np.ndarray:
        """q̈_d(t) [rad/s²]."""
        return self.sample(np.array([t]))[2][0]

    def to_dict(self) -> dict[str, Any]:
        """Plain lists, for metadata (:meth:`from_dict` rebuilds the same interpolant)."""
        return {
            "times": self.times.tolist(),
            "positions": self.positions.tolist(),
            "velocities": None if self.velocities is None else self.velocities.tolist(),
            "accelerations": None if self.accelerations is None else self.accelerations.tolist(),
            "ends": self.ends,
            "source": self.source,
            "joint_names": self.joint_names,
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> SampledReference:
        """Inverse of :meth:`to_dict`."""
        return cls(
            doc["times"],
            doc["positions"],
            doc.get("velocities"),
            doc.get("accelerations"),
            ends=doc.get("ends", "rest"),
            source=doc.get("source"),
            joint_names=doc.get("joint_names"),
        )

    @classmethod
    def parse_params(cls, table: Mapping[str, Any], path: str = "reference") -> dict[str, Any]:
        """Not a config type: a sampled reference comes from metadata or Python."""
        raise ConfigError(f"{path}.type = 'sampled' is set from Python or saved runs, not from a config file")

    @classmethod
    def from_params(
        cls, params: Mapping[str, Any], *, robot: Any, base_dir: str | Path | None = None, path: str = "reference"
    ) -> SampledReference:
        """Not a config type (see :meth:`parse_params`)."""
        raise ConfigError(f"{path}.type = 'sampled' is set from Python or saved runs, not from a config file")

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({len(self.times)} samples over [{self.times[0]:g}, {self.times[-1]:g}] s, "
            f"{self.n} joints, ends={self.ends!r}" + (f", source={self.source!r})" if self.source else ")")
        )


register_reference(SampledReference)
