"""The sweep folder: one Parquet file per finished run, written atomically, and its manifest.

Layout of a sweep folder ``DIR``:

- ``sweep.json``: the manifest (base config, expanded axes, seeds, fingerprint);
- ``points/<run key>.parquet``: the rows of one finished run, one row per trial;
- ``traces/<run key>.npz`` (only with ``[output] traces = true``): decimated t, q, e, u per trial;
- ``.pdtilc.lock``, ``.pdtilc-manifest.json``: the lock held by the driver (and by ``--summary``)
  and the list of the summary's outputs (:class:`~pdtilc_pin.app.rundir.RunFolder`).

A file appears under its final name only once complete (written to a dot-prefixed
temporary name, then ``os.replace``), so a killed driver leaves either the whole run or
nothing. A run is done when its file is a whole run file (:func:`check_run_file`: the
Parquet footer reads, the columns are the sweep's, every row is of that run and there is
at least one): resuming skips it, a damaged one is run again (and named), and a result
that arrives twice (a retried task) is written once. Columns of a row:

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
import sys
import typing
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .. import storage
from ..exceptions import SweepError
from ..metrics import TrialMetrics
from .sweep import SweepSpec, read_manifest

__all__ = ["SweepStore", "check_run_file", "metric_columns", "read_table", "row_schema"]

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


def read_run_file(path: Path, schema: pa.Schema | None = None, key: str | None = None) -> pa.Table:
    """The rows of one run file, after checking that it is whole.

    Checked: the Parquet footer and every page read; the columns are ``schema``'s (names and
    types); the row count matches the footer's and is at least 1; every row is of run ``key``.

    Raises:
        SweepError: naming the file and what is wrong with it.

    """
    try:
        handle = pq.ParquetFile(path)
        expected_rows = handle.metadata.num_rows
        table = handle.read()
    except (OSError, ValueError, pa.ArrowException) as err:
        raise SweepError(f"{path} is not a readable Parquet file ({type(err).__name__}: {err})") from err
    if schema is not None and (table.schema.names != schema.names or not _same_types(table.schema, schema)):
        raise SweepError(f"{path} does not have the columns of this sweep (columns {table.schema.names[:6]}...)")
    if table.num_rows < 1 or table.num_rows != expected_rows:
        raise SweepError(f"{path} holds {table.num_rows} rows (its footer says {expected_rows}); a run has at least 1")
    if key is not None and set(table.column("run").to_pylist()) != {key}:
        raise SweepError(f"{path} holds rows of another run than {key}")
    return table


def check_run_file(path: Path, schema: pa.Schema | None = None, key: str | None = None) -> str | None:
    """None if :func:`read_run_file` accepts the file, else why not."""
    try:
        read_run_file(path, schema, key)
    except SweepError as err:
        return str(err)
    return None


def _same_types(a: pa.Schema, b: pa.Schema) -> bool:
    """Column types equal, list item names aside (Parquet calls them ``element``, Arrow ``item``)."""

    def plain(t: pa.DataType) -> pa.DataType:
        return pa.list_(plain(t.value_type)) if pa.types.is_list(t) else t

    return all(plain(x.type) == plain(y.type) for x, y in zip(a, b))


class SweepStore:
    """A sweep folder: manifest check, done-set, atomic writes of finished runs."""

    def __init__(self, folder: str | os.PathLike[str], spec: SweepSpec) -> None:
        self.folder = Path(folder)
        self.spec = spec
        self.points = self.folder / "points"
        self.traces = self.folder / "traces"
        self.schema = row_schema(spec.axes)
        self._kinds = {k: self.schema.field(k).type for k in spec.axes}
        self.damaged: dict[str, str] = {}
        """Run key → why its file is not a whole run (found by :meth:`done`; run again and rewritten)."""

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
        storage.atomic_write(manifest, json.dumps(mine, indent=1, default=str))
        for folder in (self.points, self.traces):
            if folder.is_dir():
                storage.remove_stale_temps(folder)

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the folder's lock (one command per folder, see RunFolder); released when the process ends, even killed.

        Raises:
            OutputFolderError: the folder is not writable, holds foreign files, or is in use
                (:class:`~pdtilc_pin.exceptions.FolderLockedError`, naming the holder).

        """
        from .rundir import RunFolder

        with RunFolder(self.folder, "pdtilc sweep " + " ".join(sys.argv[2:]), kind="sweep"):
            yield

    def done(self) -> set[str]:
        """Keys of the runs whose file is a whole run file; the others go into :attr:`damaged`."""
        keys = set()
        self.damaged = {}
        for p in sorted(self.points.glob("*.parquet")):
            if p.name.startswith("."):
                continue
            key = p.name[: -len(".parquet")]
            problem = check_run_file(p, self.schema, key)
            if problem is None:
                keys.add(key)
            else:
                self.damaged[key] = problem
        return keys

    def path(self, key: str) -> Path:
        """Parquet file of a run."""
        return self.points / f"{key}.parquet"

    def write(self, key: str, params: Mapping[str, Any], rows: list[dict[str, Any]], traces: Any = None) -> bool:
        """Write a finished run (False, and nothing written, if it is already there)."""
        path = self.path(key)
        if path.exists() and key not in self.damaged:
            return False
        if traces:
            self.traces.mkdir(exist_ok=True)
            storage.atomic_write(self.traces / f"{key}.npz", lambda fh: np.savez_compressed(fh, **traces))
        stored = {k: param_value(v, self._kinds[k]) for k, v in params.items()}
        table = pa.Table.from_pylist([{**row, **stored} for row in rows], schema=self.schema)
        # No column statistics and no embedded Arrow schema: a 10-trial run is 8 kB instead of 14 kB.
        storage.atomic_write(path, lambda fh: pq.write_table(table, fh, write_statistics=False, store_schema=False))
        self.damaged.pop(key, None)
        return True


def read_table(folder: str | os.PathLike[str]) -> pa.Table:
    """Every stored row of a sweep folder, as one table (``pyarrow.dataset`` over ``points/``)."""
    points = Path(folder) / "points"
    if not (Path(folder) / MANIFEST).is_file() or not points.is_dir():
        raise SweepError(f"{str(folder)!r} is not a sweep folder (no {MANIFEST} and points/); run `pdtilc sweep` first")
    files = sorted(p for p in points.glob("*.parquet") if not p.name.startswith("."))
    if not files:
        raise SweepError(f"{folder} holds no finished run yet")
    try:
        axes = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))["axes"]
        schema = row_schema(axes)
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SweepError(f"{Path(folder) / MANIFEST} is not a readable sweep manifest ({err})") from err
    tables, damaged = [], []
    for p in files:
        try:
            tables.append(read_run_file(p, schema, p.name[: -len(".parquet")]))
        except SweepError as err:
            damaged.append(str(err))
    if damaged:
        raise SweepError(
            f"{len(damaged)} run file(s) of {folder} are damaged: {'; '.join(damaged[:3])}; run the sweep again "
            "(`pdtilc sweep SPEC --out DIR`): it runs them again and replaces them"
        )
    return pa.concat_tables(tables)
