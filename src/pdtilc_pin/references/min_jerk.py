"""A minimum-jerk point-to-point move, then hold (``type = "min_jerk"``).

q_d(t) = q_0 + (q_1 − q_0)·p(s), s = clip((t − t_0)/T, 0, 1), p(s) = 10s³ − 15s⁴ + 6s⁵,
so q̇_d = (q_1 − q_0)·p'(s)/T and q̈_d = (q_1 − q_0)·p''(s)/T², with p'(s) = 30s²(1 − s)²
and p''(s) = 60s(1 − s)(1 − 2s): q̇_d and q̈_d vanish at both ends, so holding q_0 before
t_0 and q_1 after t_0 + T keeps the reference C².

Config::

    [reference]
    type = "min_jerk"
    start = [0.0, -1.2, ...]   # q_0 [rad]; default: mid-range of every joint
    goal = [0.5, -0.8, ...]    # q_1 [rad]
    move_time = 2.0            # T [s]
    start_time = 0.0           # t_0 [s]
    units = "rad"              # or "deg" (revolute joints)
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..exceptions import ConfigError, ParameterError, ShapeError
from ..robot import home_configuration
from ._params import Params, angle_scale, per_joint
from .base import register_reference

__all__ = ["MinJerkReference"]

UNITS = ("rad", "deg")


class MinJerkReference:
    """From ``start`` to ``goal`` [rad or m] in ``move_time`` [s], beginning at ``start_time`` [s]."""

    name: ClassVar[str] = "min_jerk"
    keys: ClassVar[tuple[str, ...]] = ("start", "goal", "move_time", "start_time", "units")

    def __init__(self, start: object, goal: object, move_time: float, start_time: float = 0.0) -> None:
        q0 = np.atleast_1d(np.asarray(start, dtype=float))
        q1 = np.atleast_1d(np.asarray(goal, dtype=float))
        if q0.ndim != 1 or q0.shape != q1.shape:
            raise ShapeError(
                f"MinJerkReference start and goal must be vectors of one length, got {q0.shape}, {q1.shape}"
            )
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(q1))):
            raise ParameterError(f"MinJerkReference start and goal must be finite, got {q0.tolist()}, {q1.tolist()}")
        if not (np.isfinite(move_time) and move_time > 0):
            raise ParameterError(f"MinJerkReference move_time must be > 0 [s], got {move_time!r}")
        if not (np.isfinite(start_time) and start_time >= 0):
            raise ParameterError(f"MinJerkReference start_time must be >= 0 [s], got {start_time!r}")
        self.start, self.goal = q0, q1
        self.move_time, self.start_time = float(move_time), float(start_time)

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.start)

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, q̇_d, q̈_d) on a grid, each ``len(times) × n``."""
        T = self.move_time
        s = np.clip((np.atleast_1d(np.asarray(times, dtype=float)) - self.start_time) / T, 0.0, 1.0)[:, None]
        delta = self.goal - self.start
        p = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
        dp = 30.0 * s**2 * (1.0 - s) ** 2
        ddp = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
        return self.start + delta * p, delta * dp / T, delta * ddp / T**2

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
        """Plain values, for metadata."""
        return {
            "start": self.start.tolist(),
            "goal": self.goal.tolist(),
            "move_time": self.move_time,
            "start_time": self.start_time,
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> MinJerkReference:
        """Inverse of :meth:`to_dict`."""
        return cls(doc["start"], doc["goal"], doc["move_time"], doc.get("start_time", 0.0))

    @classmethod
    def parse_params(cls, table: Mapping[str, Any], path: str = "reference") -> dict[str, Any]:
        """Check ``start``, ``goal``, ``move_time``, ``start_time`` and ``units`` (no robot needed)."""
        p = Params(table, path, cls.name, cls.keys)
        p.required("goal", "the configuration to move to, one entry per joint")
        p.required("move_time", "the duration of the move [s]")
        return {
            "start": p.vector("start"),
            "goal": p.vector("goal"),
            "move_time": p.number("move_time", None, lo=0.0, lo_open=True),
            "start_time": p.number("start_time", 0.0, lo=0.0),
            "units": p.string("units", "rad", UNITS),
        }

    @classmethod
    def from_params(
        cls, params: Mapping[str, Any], *, robot: Any, base_dir: str | Path | None = None, path: str = "reference"
    ) -> MinJerkReference:
        """The move for ``robot``; ``start`` defaults to the mid-range of every joint."""
        p = cls.parse_params(params, path)
        n = robot.nv
        scale = angle_scale(robot, p["units"])
        goal = per_joint(p["goal"], n, f"{path}.goal")
        start = per_joint(p["start"], n, f"{path}.start")
        if goal is None:  # pragma: no cover - parse_params requires it
            raise ConfigError(f"{path}.goal is required")
        start = home_configuration(robot) if start is None else start * scale
        return cls(start, goal * scale, p["move_time"], p["start_time"])


register_reference(MinJerkReference)
