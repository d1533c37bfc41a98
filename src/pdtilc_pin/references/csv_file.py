"""A joint trajectory read from a CSV file, matched to the URDF's joints by name (``type = "csv"``).

Config::

    [reference]
    type = "csv"
    file = "trajectory.csv"     # relative to the config file's folder
    units = "rad"               # or "deg" (revolute joints; prismatic columns stay in m)
    ends = "rest"               # or "free" (data that do not start and end at rest)

The file: a header row, then one row per sample. The first column is the time [s],
named ``t`` or ``time``, starting at 0 and increasing strictly; then one column per
joint, named as in the URDF, in any order (every actuated joint exactly once). Lines
that are blank or start with ``#`` are skipped. The samples need not lie on the
simulation grid: they are interpolated as in :mod:`~pdtilc_pin.references.sampled`.

A run's metadata stores the samples themselves with the file's name and SHA-256, so a
saved run rebuilds the reference without the file.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..exceptions import ConfigError
from ._params import Params, angle_scale, warn_if_degrees
from .base import register_reference
from .sampled import ENDS, MIN_FREE_SAMPLES, SampledReference

__all__ = ["CsvReference", "read_trajectory_csv"]

UNITS = ("rad", "deg")
TIME_COLUMNS = ("t", "time")


class CsvReference(SampledReference):
    """Samples read from a CSV file (positions in rad or m, columns in the robot's joint order).

    Args:
        times: m strictly increasing times [s]; positions: m × n [rad or m].
        joint_names: the robot's joints, in column order.
        file: the source file's name; sha256: its hash; source_units: ``"rad"`` or ``"deg"``
            as written in the file (``positions`` are already converted).
        ends: ``"rest"`` or ``"free"``.

    """

    name: ClassVar[str] = "csv"
    keys: ClassVar[tuple[str, ...]] = ("file", "units", "ends")

    def __init__(
        self,
        times: object,
        positions: object,
        *,
        joint_names: Sequence[str],
        file: str,
        sha256: str,
        source_units: str = "rad",
        ends: str = "rest",
    ) -> None:
        super().__init__(times, positions, ends=ends, source=file, joint_names=joint_names)
        self.file, self.sha256, self.source_units = file, sha256, source_units

    def to_dict(self) -> dict[str, Any]:
        """The samples (in rad), the joint names, the file's name and SHA-256."""
        return {
            "file": self.file,
            "sha256": self.sha256,
            "source_units": self.source_units,
            "ends": self.ends,
            "joint_names": self.joint_names,
            "times": self.times.tolist(),
            "positions": self.positions.tolist(),
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> CsvReference:
        """Inverse of :meth:`to_dict` (no file needed)."""
        return cls(
            doc["times"],
            doc["positions"],
            joint_names=doc["joint_names"],
            file=doc["file"],
            sha256=doc["sha256"],
            source_units=doc.get("source_units", "rad"),
            ends=doc.get("ends", "rest"),
        )

    @classmethod
    def parse_params(cls, table: Mapping[str, Any], path: str = "reference") -> dict[str, Any]:
        """Check ``file``, ``units`` and ``ends`` (the file itself is read by :meth:`from_params`)."""
        p = Params(table, path, cls.name, cls.keys)
        p.required("file", "the CSV file (header: time, then one column per joint)")
        return {
            "file": p.string("file", ""),
            "units": p.string("units", "rad", UNITS),
            "ends": p.string("ends", "rest", ENDS),
        }

    @classmethod
    def from_params(
        cls, params: Mapping[str, Any], *, robot: Any, base_dir: str | Path | None = None, path: str = "reference"
    ) -> CsvReference:
        """Read the file (a relative path is taken from ``base_dir``) for ``robot``."""
        p = cls.parse_params(params, path)
        file = Path(p["file"])
        if not file.is_absolute() and base_dir is not None:
            file = Path(base_dir) / file
        if not file.is_file():
            raise ConfigError(f"{path}.file: CSV file not found: {str(file)!r}")
        data = file.read_bytes()
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as err:
            raise ConfigError(
                f"{path}.file: {str(file)!r} is not UTF-8 text: byte {data[err.start]:#04x} at offset {err.start} "
                "(save it as UTF-8 or plain ASCII)"
            ) from err
        times, positions = read_trajectory_csv(
            text,
            robot,
            units=p["units"],
            min_rows=2 if p["ends"] == "rest" else MIN_FREE_SAMPLES,
            label=file.name,
            units_key=f"{path}.units",
        )
        return cls(
            times,
            positions,
            joint_names=robot.joint_names,
            file=file.name,
            sha256=hashlib.sha256(data).hexdigest(),
            source_units=p["units"],
            ends=p["ends"],
        )


def _rows(text: str) -> list[tuple[int, list[str]]]:
    """(line number, cells) of the lines that are neither blank nor ``#`` comments."""
    out = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = next(csv.reader(io.StringIO(line)))
        out.append((number, [c.strip() for c in cells]))
    return out


def read_trajectory_csv(
    text: str,
    robot: Any,
    *,
    units: str = "rad",
    min_rows: int = 2,
    label: str = "CSV",
    units_key: str = "reference.units",
) -> tuple[np.ndarray, np.ndarray]:
    """(times [s], positions m × n [rad or m] in ``robot.joint_names`` order) from CSV text.

    Raises:
        ConfigError: a missing or unknown joint column (both lists named), a bad header,
            a cell that is not a finite number, times that do not increase strictly from 0,
            fewer than ``min_rows`` rows, or values that fit the joint limits only as degrees.

    Warns:
        PdtilcWarning: ``units = "rad"`` and a revolute joint beyond ±2π (degrees read as radians?).

    """
    rows = _rows(text)
    if not rows:
        raise ConfigError(f"{label}: empty file; expected a header row: time, then one column per joint")
    header_line, header = rows[0]
    if header[0].lower() not in TIME_COLUMNS:
        raise ConfigError(
            f"{label}, line {header_line}: the first column must be the time [s], named 't' or 'time'; "
            f"got {header[0]!r}"
        )
    columns = header[1:]
    seen: set[str] = set()
    for col in columns:
        if col in seen:
            raise ConfigError(f"{label}, line {header_line}: column {col!r} appears twice")
        seen.add(col)
    joints = list(robot.joint_names)
    missing = [j for j in joints if j not in seen]
    unknown = [c for c in columns if c not in joints]
    if missing or unknown:
        problem = "; ".join(
            part
            for part in (
                f"no column for joints {missing}" if missing else "",
                f"columns {unknown} are not joints of the robot" if unknown else "",
            )
            if part
        )
        raise ConfigError(
            f"{label}: {problem}; the CSV's joint columns are {columns} and robot {robot.name!r} has joints {joints}"
        )
    values = np.empty((len(rows) - 1, len(header)))
    for r, (line, cells) in enumerate(rows[1:]):
        if len(cells) != len(header):
            raise ConfigError(f"{label}, line {line}: {len(cells)} values; the header has {len(header)} columns")
        for c, cell in enumerate(cells):
            try:
                x = float(cell)
            except ValueError:
                raise ConfigError(f"{label}, line {line}, column {header[c]!r}: {cell!r} is not a number") from None
            if not math.isfinite(x):
                raise ConfigError(f"{label}, line {line}, column {header[c]!r}: {cell!r} is not a finite number")
            values[r, c] = x
    if len(values) < min_rows:
        raise ConfigError(
            f"{label}: {len(values)} data row{'s' if len(values) != 1 else ''}; "
            f"the trajectory needs at least {min_rows}"
        )
    times = [float(x) for x in values[:, 0]]
    if times[0] != 0.0:
        raise ConfigError(f"{label}, line {rows[1][0]}: the first time is {times[0]!r} s; it must be 0")
    for r in range(1, len(times)):
        if not times[r] > times[r - 1]:
            raise ConfigError(
                f"{label}, line {rows[r + 1][0]}: time {times[r]!r} s does not follow {times[r - 1]!r} s; "
                "times must increase strictly"
            )
    order = [columns.index(j) + 1 for j in joints]
    scale = angle_scale(robot, units)
    positions = values[:, order] * scale
    if units == "rad":
        _refuse_degrees(positions, robot, label, units_key)
        warn_if_degrees(positions, robot, label, units_key)
    return np.array(times), positions


def _refuse_degrees(positions: np.ndarray, robot: Any, label: str, units_key: str) -> None:
    """Values outside a revolute joint's limits as rad but inside them as degrees: the units are wrong."""
    lower, upper = robot.position_limits
    revolute = angle_scale(robot, "deg") != 1.0
    as_deg = positions * math.pi / 180.0
    bounded = np.isfinite(lower) & np.isfinite(upper) & (upper > lower) & revolute
    for j in np.flatnonzero(bounded):
        outside = (positions[:, j] < lower[j]) | (positions[:, j] > upper[j])
        fits_deg = np.all((as_deg[:, j] >= lower[j]) & (as_deg[:, j] <= upper[j]))
        if outside.any() and fits_deg:
            worst = float(positions[np.argmax(np.abs(positions[:, j])), j])
            raise ConfigError(
                f"{label}: column {robot.joint_names[j]!r} reaches {worst:g} rad, outside the joint's limits "
                f"[{lower[j]:.4g}, {upper[j]:.4g}] rad, but fits them as degrees; "
                f'if the file is in degrees, set {units_key} = "deg"'
            )


register_reference(CsvReference)
