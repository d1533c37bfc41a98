"""Reading a reference type's parameter table, every error naming its key path."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..exceptions import ConfigError, PdtilcWarning

_NUMBER = (int, float, np.integer, np.floating)


def _is_number(x: object) -> bool:
    return isinstance(x, _NUMBER) and not isinstance(x, bool) and math.isfinite(float(x))  # type: ignore[arg-type]


class Params:
    """A reference type's table: unknown keys refused, values checked with ``path.key`` in every message."""

    def __init__(self, table: object, path: str, type_name: str, keys: tuple[str, ...]) -> None:
        if not isinstance(table, Mapping):
            raise ConfigError(f"[{path}] must be a table, got {type(table).__name__} {table!r}")
        unknown = [k for k in table if k not in keys]
        if unknown:
            raise ConfigError(
                f"{path}.{unknown[0]} is not a key of reference type {type_name!r}; its keys are: {', '.join(keys)}"
            )
        self.table, self.path = dict(table), path

    def key(self, key: str) -> str:
        return f"{self.path}.{key}"

    def has(self, key: str) -> bool:
        return key in self.table and self.table[key] is not None

    def required(self, key: str, what: str) -> None:
        if not self.has(key):
            raise ConfigError(f"{self.key(key)} is required: {what}")

    def number(
        self, key: str, default: float | None, *, lo: float | None = None, lo_open: bool = False
    ) -> float | None:
        if not self.has(key):
            return default
        value = self.table[key]
        if not _is_number(value):
            raise ConfigError(f"{self.key(key)} must be a finite number, got {type(value).__name__} {value!r}")
        value = float(value)
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise ConfigError(f"{self.key(key)} must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
        return value

    def string(self, key: str, default: str, choices: tuple[str, ...] | None = None) -> str:
        if not self.has(key):
            return default
        value = self.table[key]
        if not isinstance(value, str):
            raise ConfigError(f"{self.key(key)} must be a string, got {type(value).__name__} {value!r}")
        if choices is not None and value not in choices:
            raise ConfigError(f"{self.key(key)} must be one of {', '.join(map(repr, choices))}; got {value!r}")
        return value

    def vector(self, key: str) -> list[float] | None:
        """A number or a non-empty list of finite numbers."""
        if not self.has(key):
            return None
        value = self.table[key]
        items = [value] if _is_number(value) else value
        if isinstance(items, np.ndarray):
            items = items.tolist()
        if not isinstance(items, (list, tuple)) or not items or not all(_is_number(x) for x in items):
            raise ConfigError(f"{self.key(key)} must be a number or a non-empty list of numbers, got {value!r}")
        return [float(x) for x in items]

    def rows(self, key: str) -> list[list[float]] | None:
        """A non-empty list of equal-length, non-empty lists of finite numbers."""
        if not self.has(key):
            return None
        value = self.table[key]
        if isinstance(value, np.ndarray):
            value = value.tolist()
        ok = isinstance(value, (list, tuple)) and value and all(isinstance(r, (list, tuple)) and r for r in value)
        if not ok or not all(_is_number(x) for r in value for x in r):
            raise ConfigError(f"{self.key(key)} must be a list of lists of numbers (one list per point), got {value!r}")
        if len({len(r) for r in value}) != 1:
            raise ConfigError(
                f"{self.key(key)} rows must all have the same length (one entry per joint), "
                f"got lengths {[len(r) for r in value]}"
            )
        return [[float(x) for x in r] for r in value]


def per_joint(values: list[float] | None, n: int, key: str) -> np.ndarray | None:
    """Broadcast 1 or n entries to n joints."""
    if values is None:
        return None
    if len(values) not in (1, n):
        raise ConfigError(f"{key} has {len(values)} entries; the robot has {n} joints (give 1 or {n})")
    return np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()


def angle_scale(robot: Any, units: str) -> np.ndarray:
    """Per-joint factor to rad (revolute) or m (prismatic): π/180 on revolute joints for ``deg``."""
    revolute = np.array([j.shortname().startswith("JointModelR") for j in list(robot.model.joints)[1:]])
    return np.where(revolute, math.pi / 180.0, 1.0) if units == "deg" else np.ones(robot.nv)


def warn_if_degrees(positions: np.ndarray, robot: Any, label: str, units_key: str) -> None:
    """Warn (:class:`PdtilcWarning`) when a revolute joint's positions given in rad exceed 2π in magnitude.

    More than a full turn is rarely meant on an arm; it is what degrees read as radians look like
    (10° is 10 rad), and wide joint limits (two_link's ±4π) do not catch it.
    """
    revolute = angle_scale(robot, "deg") != 1.0
    for j in np.flatnonzero(revolute):
        peak = float(np.max(np.abs(positions[:, j]), initial=0.0))
        if peak > 2.0 * math.pi:
            warnings.warn(
                f"{label}: joint {robot.joint_names[j]!r} reaches |q| = {peak:g} rad, more than a full turn (2π); "
                f'if the values are in degrees, set {units_key} = "deg"',
                PdtilcWarning,
                stacklevel=3,
            )
