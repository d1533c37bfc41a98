"""The sweep folder: one Parquet file per finished run, written atomically, and its manifest.

Layout of a sweep folder ``DIR``:

- ``sweep.json``: the manifest (base config, expanded axes, seeds, fingerprint);
- ``points/<run key>.parquet``: the rows of one finished run, one row per trial;
- ``traces/<run key>.npz`` (only with ``[output] traces = true``): decimated t, q, e, u per trial;
- ``.lock``: held (``flock``) by the driver while it writes.

A file appears under its final name only once complete (written to a dot-prefixed
temporary name, then ``os.replace``), so a killed driver leaves either the whole run or
nothing, and a run whose file exists is done: resuming skips it, and a result that
arrives twice (a retried task) is written once. Columns of a row:

- ``point``, ``run``: the point and run hashes; ``seed``: ``run.seed``;
- one column per axis, named by its key path (numbers, strings or booleans as given;
  lists and tables as JSON text);
- ``trial`` (1-based), ``status`` (``ok``, ``diverged`` or ``error``), ``message``,
  ``diverged_trial``, ``diverged_time`` [s], ``run_seconds`` (wall time of the run on its
  worker), ``warnings`` (warnings the run raised, e.g. Theorem 3's condition failing);
- each field of :class:`~pdtilc_pin.metrics.TrialMetrics`: per-joint fields as a list
  column plus ``<name>_max`` and ``<name>_mean`` over joints; scalar fields as they are.

A diverged run keeps the rows of the trials finished before the divergence (status
``diverged``) and one row for the diverging trial, its metrics null.
"""

from __future__ import annotations

import contextlib
import json
import os
import typing
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from ..exceptions import SweepError
from ..metrics import TrialMetrics
from .sweep import SweepSpec, read_manifest

__all__ = ["SweepStore", "metric_columns", "read_table", "row_schema"]

MANIFEST = "sweep.json"
RUN_COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("point", pa.string()),
    ("run", pa.string()),
    ("seed", pa.int64()),
)
STATUS_COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("trial", pa.int64()),
    ("status", pa.string()),
    ("message", pa.string()),
    ("diverged_trial", pa.int64()),
    ("diverged_time", pa.float64()),
    ("run_seconds", pa.float64()),
    ("warnings", pa.string()),
)


def metric_columns() -> list[tuple[str, pa.DataType]]:
    """Columns of the trial metrics: per-joint lists with their max and mean, and scalars."""
    hints = typing.get_type_hints(TrialMetrics)
    cols: list[tuple[str, pa.DataType]] = []
    for f in fields(TrialMetrics):
        if typing.get_origin(hints[f.name]) is list:
            cols += [
                (f.name, pa.list_(pa.float64())),
                (f"{f.name}_max", pa.float64()),
                (f"{f.name}_mean", pa.float64()),
            ]
        else:
            cols.append((f.name, pa.float64()))
    return cols


def param_type(values: Sequence[Any]) -> pa.DataType:
    """Column type of an axis: bool, int64, float64 or string (lists and tables become JSON text)."""
    if all(isinstance(v, bool) for v in values):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return pa.float64()
    return pa.string()


def param_value(value: Any, kind: pa.DataType) -> Any:
    """An axis value as stored in its column."""
    if kind == pa.float64():
        return float(value)
    if kind == pa.string() and not isinstance(value, str):
        return json.dumps(value, sort_keys=True, default=str)
    return value


def row_schema(axes: Mapping[str, Sequence[Any]]) -> pa.Schema:
    """The schema of every file of a sweep with these axes."""
    reserved = {name for name, _ in (*RUN_COLUMNS, *STATUS_COLUMNS, *metric_columns())}
    clash = sorted(set(axes) & reserved)
    if clash:
        raise SweepError(f"axis {clash[0]!r} clashes with a column of the table; reserved names: {sorted(reserved)}")
    return pa.schema([*RUN_COLUMNS, *((k, param_type(v)) for k, v in axes.items()), *STATUS_COLUMNS, *metric_columns()])


def metric_cells(metrics: Mapping[str, Any] | None) -> dict[str, Any]:
    """The metric columns of one trial (nulls for a trial without metrics)."""
    cells: dict[str, Any] = {}
    for name, kind in metric_columns():
        if metrics is None:
            cells[name] = None
        elif pa.types.is_list(kind):
            values = [float(x) for x in metrics[name]]
            cells[name] = values
            cells[f"{name}_max"] = float(np.max(values)) if values else None
            cells[f"{name}_mean"] = float(np.mean(values)) if values else None
        elif name in metrics:
            cells[name] = float(metrics[name])
    return cells


def _atomic_write(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


class SweepStore:
    """A sweep folder: manifest check, done-set, atomic writes of finished runs."""

    def __init__(self, folder: str | os.PathLike[str], spec: SweepSpec) -> None:
        self.folder = Path(folder)
        self.spec = spec
        self.points = self.folder / "points"
        self.traces = self.folder / "traces"
        self.schema = row_schema(spec.axes)
        self._kinds = {k: self.schema.field(k).type for k in spec.axes}

    def open(self) -> None:
        """Create the folder or check that it holds this sweep; remove stale temporary files."""
        self.points.mkdir(parents=True, exist_ok=True)
        manifest = self.folder / MANIFEST
        mine = self.spec.manifest()
        if manifest.is_file():
            theirs = read_manifest(manifest)
            if theirs.get("fingerprint") != mine["fingerprint"]:
                differ = ", ".join(
                    k for k in ("base", "axes", "seeds", "combine", "traces", "decimate") if theirs.get(k) != mine[k]
                )
                raise SweepError(
                    f"{self.folder} holds another sweep ({theirs.get('runs')} runs, fingerprint "
                    f"{theirs.get('fingerprint')}); this spec has {mine['runs']} runs "
                    f"(fingerprint {mine['fingerprint']}), differing in: {differ or 'the run documents'}. "
                    "Write it to another --out folder (resuming needs the same spec)."
                )
        # Written anew each time: what the fingerprint leaves out (the success rule) follows the spec.
        _atomic_write(manifest, lambda p: p.write_text(json.dumps(mine, indent=1, default=str), encoding="utf-8"))
        for folder in (self.points, self.traces):
            for stale in folder.glob(".*.tmp-*") if folder.is_dir() else ():
                stale.unlink()

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the folder's lock (one driver per folder); released when the process ends, even killed."""
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            yield
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        with open(self.folder / ".lock", "w") as handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError as err:
                raise SweepError(f"another pdtilc sweep is writing into {self.folder}; wait for it or stop it") from err
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def done(self) -> set[str]:
        """Keys of the runs whose file exists."""
        return {p.name[: -len(".parquet")] for p in self.points.glob("*.parquet") if not p.name.startswith(".")}

    def path(self, key: str) -> Path:
        """Parquet file of a run."""
        return self.points / f"{key}.parquet"

    def write(self, key: str, params: Mapping[str, Any], rows: list[dict[str, Any]], traces: Any = None) -> bool:
        """Write a finished run (False, and nothing written, if it is already there)."""
        path = self.path(key)
        if path.exists():
            return False
        if traces:
            self.traces.mkdir(exist_ok=True)
            target = self.traces / f"{key}.npz"

            def save(p: Path) -> None:
                with open(p, "wb") as handle:
                    np.savez_compressed(handle, **traces)

            _atomic_write(target, save)
        stored = {k: param_value(v, self._kinds[k]) for k, v in params.items()}
        table = pa.Table.from_pylist([{**row, **stored} for row in rows], schema=self.schema)
        # No column statistics and no embedded Arrow schema: a 10-trial run is 8 kB instead of 14 kB.
        _atomic_write(path, lambda p: pq.write_table(table, p, write_statistics=False, store_schema=False))
        return True


def read_table(folder: str | os.PathLike[str]) -> pa.Table:
    """Every stored row of a sweep folder, as one table (``pyarrow.dataset`` over ``points/``)."""
    points = Path(folder) / "points"
    if not (Path(folder) / MANIFEST).is_file() or not points.is_dir():
        raise SweepError(f"{str(folder)!r} is not a sweep folder (no {MANIFEST} and points/); run `pdtilc sweep` first")
    files = sorted(p for p in points.glob("*.parquet") if not p.name.startswith("."))
    if not files:
        raise SweepError(f"{folder} holds no finished run yet")
    return ds.dataset([str(p) for p in files], format="parquet").to_table()
