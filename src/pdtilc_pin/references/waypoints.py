"""Joint positions at given times, joined by a C² quintic spline (``type = "waypoints"``).

Config::

    [reference]
    type = "waypoints"
    times = [0.0, 1.5, 3.0]                      # [s], strictly increasing, from 0
    positions = [[0.0, -1.2, 1.0, ...], ...]     # one row per time, one entry per joint [rad]
    velocities = [[0.0, ...], ...]               # optional, same shape [rad/s]
    units = "rad"                                # or "deg" (revolute joints)

Without velocities the spline starts and ends at rest (q̇ = q̈ = 0) and passes through
every waypoint; with velocities it is the quintic Hermite interpolant through each
(q_i, q̇_i), with q̈_i from central differences (0 at the ends). After the last waypoint
the reference holds it.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..exceptions import ConfigError
from ._params import Params, angle_scale, warn_if_degrees
from .base import register_reference
from .sampled import SampledReference

__all__ = ["WaypointReference"]

UNITS = ("rad", "deg")


class WaypointReference(SampledReference):
    """q_d through waypoints (t_i, q_i[, q̇_i]), at rest at both ends unless velocities are given.

    Args:
        times: m ≥ 2 strictly increasing times [s].
        positions: m × n [rad or m]; velocities: optional m × n [rad/s or m/s].

    """

    name: ClassVar[str] = "waypoints"
    keys: ClassVar[tuple[str, ...]] = ("times", "positions", "velocities", "units")

    def __init__(self, times: object, positions: object, velocities: object | None = None) -> None:
        super().__init__(times, positions, velocities, ends="rest")

    def to_dict(self) -> dict[str, Any]:
        """Plain lists: ``times``, ``positions`` and ``velocities`` (or None)."""
        return {
            "times": self.times.tolist(),
            "positions": self.positions.tolist(),
            "velocities": None if self.velocities is None else self.velocities.tolist(),
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> WaypointReference:
        """Inverse of :meth:`to_dict`."""
        return cls(doc["times"], doc["positions"], doc.get("velocities"))

    @classmethod
    def parse_params(cls, table: Mapping[str, Any], path: str = "reference") -> dict[str, Any]:
        """Check ``times``, ``positions``, ``velocities`` and ``units`` (no robot needed)."""
        p = Params(table, path, cls.name, cls.keys)
        p.required("times", "the waypoint times [s], e.g. [0.0, 1.5, 3.0]")
        p.required("positions", "one list of joint positions per waypoint time")
        times = p.vector("times") or []
        if len(times) < 2:
            raise ConfigError(f"{p.key('times')} needs at least 2 waypoints, got {len(times)}: {times!r}")
        if times[0] < 0:
            raise ConfigError(f"{p.key('times')} must start at 0 s or later, got {times[0]!r}")
        for i in range(1, len(times)):
            if not times[i] > times[i - 1]:
                raise ConfigError(
                    f"{p.key('times')} must increase strictly; entry {i + 1} is {times[i]!r} after {times[i - 1]!r}"
                )
        out: dict[str, Any] = {"times": times, "units": p.string("units", "rad", UNITS)}
        for key in ("positions", "velocities"):
            rows = p.rows(key)
            if rows is not None and len(rows) != len(times):
                raise ConfigError(
                    f"{p.key(key)} has {len(rows)} rows; {p.key('times')} has {len(times)} (one per time)"
                )
            out[key] = rows
        if out["velocities"] is not None and len(out["velocities"][0]) != len(out["positions"][0]):
            raise ConfigError(
                f"{p.key('velocities')} rows have {len(out['velocities'][0])} entries; "
                f"{p.key('positions')} rows have {len(out['positions'][0])}"
            )
        return out

    @classmethod
    def from_params(
        cls, params: Mapping[str, Any], *, robot: Any, base_dir: str | Path | None = None, path: str = "reference"
    ) -> WaypointReference:
        """The waypoint reference for ``robot`` (rows must have one entry per joint).

        Warns (:class:`~pdtilc_pin.exceptions.PdtilcWarning`) when ``units = "rad"`` and a revolute
        joint's waypoints exceed ±2π: degrees read as radians.
        """
        p = cls.parse_params(params, path)
        n = robot.nv
        width = len(p["positions"][0])
        if width != n:
            raise ConfigError(
                f"{path}.positions rows have {width} entries; robot {robot.name!r} has {n} joints {robot.joint_names}"
            )
        scale = angle_scale(robot, p["units"])
        positions = np.asarray(p["positions"]) * scale
        if p["units"] == "rad":
            warn_if_degrees(positions, robot, f"{path}.positions", f"{path}.units")
        velocities = None if p["velocities"] is None else np.asarray(p["velocities"]) * scale
        return cls(p["times"], positions, velocities)


register_reference(WaypointReference)
