"""The sinusoid reference q_d,i(t) = offset_i + amplitude_i·sin(ω_i·t + φ_i) (``type = "sinusoid"``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..exceptions import ConfigError, ParameterError, ShapeError
from ..robot import Robot, home_configuration, joint_ranges, velocity_limits
from ._params import Params, per_joint
from .base import register_reference

__all__ = ["SinusoidReference"]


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

    name: ClassVar[str] = "sinusoid"
    keys: ClassVar[tuple[str, ...]] = (
        "preset",
        "amplitude",
        "omega",
        "phase",
        "offset",
        "amplitude_fraction",
        "speed_fraction",
    )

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

    @classmethod
    def parse_params(cls, table: Mapping[str, Any], path: str = "reference") -> dict[str, Any]:
        """Check ``preset``, the per-joint lists and the fractions (no robot needed).

        Keys: ``preset`` ("auto" or "paper"), ``amplitude`` [rad], ``omega`` [rad/s],
        ``phase`` [rad], ``offset`` [rad] (1 or n entries each), ``amplitude_fraction`` in
        (0, 0.5] and ``speed_fraction`` in (0, 1] (see :func:`default_reference`).
        """
        p = Params(table, path, cls.name, cls.keys)
        out: dict[str, Any] = {"preset": p.string("preset", "auto", ("auto", "paper"))}
        for key in ("amplitude", "omega", "phase", "offset"):
            if p.has(key):
                out[key] = p.vector(key)
        fractions = {"amplitude_fraction": (0.15, 0.5), "speed_fraction": (0.25, 1.0)}
        for key, (default, hi) in fractions.items():
            value = p.number(key, default, lo=0.0, lo_open=True)
            if value is not None and value > hi:
                raise ConfigError(f"{p.key(key)} must lie in (0.0, {hi}], got {value!r}")
            out[key] = value
        return out

    @classmethod
    def from_params(
        cls, params: Mapping[str, Any], *, robot: Any, base_dir: str | Path | None = None, path: str = "reference"
    ) -> SinusoidReference:
        """The paper's preset, or :func:`default_reference` with the given keys overriding."""
        p = cls.parse_params(params, path)
        n = robot.nv
        if p["preset"] == "paper":
            if n != 2:
                raise ConfigError(f"{path}.preset = 'paper' is the 2-joint [sin 3t, cos 3t]; robot has {n} joints")
            return cls.paper()
        base = default_reference(robot, amplitude_fraction=p["amplitude_fraction"], speed_fraction=p["speed_fraction"])
        parts = {k: per_joint(p.get(k), n, f"{path}.{k}") for k in ("amplitude", "omega", "phase", "offset")}
        return cls(**{k: (v if v is not None else getattr(base, k)) for k, v in parts.items()})

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> SinusoidReference:
        """Inverse of :meth:`to_dict`."""
        return cls(**{k: doc[k] for k in ("amplitude", "omega", "phase", "offset")})


register_reference(SinusoidReference)


def default_reference(
    robot: Robot,
    *,
    amplitude_fraction: float = 0.15,
    max_amplitude: float = 0.5,
    max_omega: float = 1.5,
    speed_fraction: float = 0.25,
    offset: np.ndarray | None = None,
) -> SinusoidReference:
    """q_d,i = home_i + A_i·sin(ω_i·t + φ_i), inside the limits and slow enough to follow.

    A_i = min(amplitude_fraction·range_i, max_amplitude) [rad], ω_i = min(max_omega,
    speed_fraction·v_max,i / A_i) [rad/s], ω_i spread over [0.7, 1]·ω_i, φ_i = i·2π/n.
    """
    _, _, span = joint_ranges(robot)
    n = robot.nv
    amplitude = np.minimum(amplitude_fraction * span, max_amplitude)
    omega = np.minimum(max_omega, speed_fraction * velocity_limits(robot) / np.maximum(amplitude, 1e-9))
    omega = omega * np.linspace(1.0, 0.7, n)
    phase = np.arange(n) * 2.0 * math.pi / max(n, 1)
    home = home_configuration(robot) if offset is None else np.asarray(offset, dtype=float)
    return SinusoidReference(amplitude=amplitude, omega=omega, phase=phase, offset=home)
