"""Sweep files (TOML): a base config, axes over its key paths, seeds; expanded into hashed runs.

A sweep is a set of learning runs. Each run is a resolved config document (what a
``pdtilc run`` TOML file parses to) with the axis values set at their key paths
(``"surface.lam"`` → ``doc["surface"]["lam"]``) and ``run.seed`` set per seed. Example::

    base = "paper"                        # a shipped config, or a path relative to this file;
                                          # or an inline [base] table ([base.robot] source = "ur5")
    seeds = 20                            # runs per point: run.seed = base seed + 0 … 19
    combine = "grid"                      # "grid": cartesian product of the axes; "zip": pair them

    [set]                                 # fixed changes to the base, by key path
    "run.duration" = 10.0

    [axes]                                # each value: a list, or a table
    "surface.lam" = [0.3, 0.5, 0.7]
    "gains.margin" = { uniform = [10.0, 40.0], samples = 8 }       # seeded (sample_seed, key)
    "surface.Ts" = { linspace = [2.0, 6.0], samples = 5 }
    "run.dt" = { log_uniform = [1e-4, 1e-2], samples = 4, seed = 3 }

    [success]                             # what the summary calls a successful run
    threshold = 0.004                     # mean |e| after Ts [rad], max over joints …
    from_trial = 2                        # … below threshold on every trial from this one
    tolerance = 1e-3                      # "trials to tolerance" [rad]

    [output]
    dir = "mine"                          # default for --out, relative to this file's folder
    traces = false                        # true: keep decimated t, q, e, u of every trial
    decimate = 10                         # keep every 10th sample

    [dask]
    scheduler = "tcp://10.0.0.5:8786"     # an existing cluster; default: an embedded LocalCluster
    workers = 2                           # LocalCluster size (default: one per core)
    retries = 2                           # re-runs of a task whose worker raised

Every point is validated by :func:`~pdtilc_pin.app.config.parse_config` when the sweep is
read, so a bad key path or value fails before anything runs. A sweep expands to at most
:data:`MAX_RUNS` (100 000) runs, points × seeds, counted from the axis lengths before anything
is expanded; a larger one is refused with the count. The module knows no config
key but ``run.seed``: every section a config accepts can be swept.

Hashes: a run's key is the SHA-256 (first 20 hex digits) of its resolved document in
canonical JSON (sorted keys, no spaces), so it depends on the values, never on the order
in which the file lists them.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import re
import sys
import warnings
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import ConfigError, PdtilcWarning, SweepError
from .config import SECTIONS, _relative_to, parse_config, shipped_configs

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "MAX_RUNS",
    "Run",
    "SuccessRule",
    "SweepSpec",
    "expand_axis",
    "load_sweep",
    "parse_sweep",
    "read_manifest",
    "run_hash",
    "scheduler_address",
    "set_key_path",
]

HASH_VERSION = 1
"""Bumped when the meaning of a run document changes, so old sweep folders are not resumed."""

TOP_KEYS = ("base", "seeds", "combine", "sample_seed", "set", "axes", "success", "output", "dask")
COMBINES = ("grid", "zip")
AXIS_FORMS = ("values", "uniform", "log_uniform", "linspace")
OUTPUT_KEYS = ("dir", "traces", "decimate")
DASK_KEYS = ("scheduler", "workers", "retries")
SUCCESS_KEYS = ("threshold", "from_trial", "tolerance")
MAX_RUNS = 100_000
"""The most runs (points × seeds) a sweep file may expand to; larger sweeps are refused before expansion.

A run's resolved document takes about 3.5 KiB and every point is validated (≈ 40 ms on the
shipped sweep), so 100 000 runs hold ≈ 350 MiB and validate in at most about an hour; split a
larger study into several sweep files.
"""
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
"""Dask address schemes a ``scheduler`` address may have (none: tcp)."""
_ADDRESS = re.compile(r"(?:(?P<scheme>[A-Za-z]+)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(?P<port>\d+)")


@dataclass(frozen=True)
class SuccessRule:
    """What the summary calls success, and its tolerance.

    A run succeeds if it did not diverge and, on every trial k ≥ ``from_trial``, max over
    joints of the mean |e| over [Ts, T] is below ``threshold`` [rad]. ``tolerance`` [rad]
    defines "trials to tolerance": the first trial whose
    max-over-joints mean |e| after Ts is below it.
    """

    threshold: float = 0.004
    from_trial: int = 2
    tolerance: float = 1e-3


@dataclass(frozen=True)
class Run:
    """One learning run of a sweep: a point (axis values) and a seed.

    Attributes:
        point: hash of the point's document (the same for all its seeds).
        key: hash of the run's document (the point with ``run.seed`` set); the store's key.
        seed: the run's ``run.seed``.
        params: axis key path → value (TOML value) of this point.
        doc: the resolved config document.

    """

    point: str
    key: str
    seed: int
    params: dict[str, Any]
    doc: dict[str, Any]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: its runs and the options of the store, the summary and Dask."""

    runs: tuple[Run, ...]
    axes: dict[str, list[Any]]
    seeds: int
    combine: str
    base: dict[str, Any]
    success: SuccessRule = field(default_factory=SuccessRule)
    out: str | None = None
    traces: bool = False
    decimate: int = 10
    scheduler: str | None = None
    workers: int | None = None
    retries: int = 2
    source_file: str | None = None

    @property
    def points(self) -> int:
        """Number of points (runs / seeds)."""
        return len(self.runs) // self.seeds

    def fingerprint(self) -> str:
        """Hash of what the stored rows depend on: the run keys and the trace options.

        Dask settings and the summary's success rule are left out: changing them keeps the folder valid.
        """
        return _digest({"runs": sorted(r.key for r in self.runs), "traces": self.traces, "decimate": self.decimate})

    def manifest(self) -> dict[str, Any]:
        """JSON-ready description written to the sweep folder."""
        return {
            "format": 1,
            "fingerprint": self.fingerprint(),
            "source_file": self.source_file,
            "base": self.base,
            "axes": self.axes,
            "seeds": self.seeds,
            "combine": self.combine,
            "points": self.points,
            "runs": len(self.runs),
            "success": {"threshold": self.success.threshold, "from_trial": self.success.from_trial,
                        "tolerance": self.success.tolerance},
            "traces": self.traces,
            "decimate": self.decimate,
        }  # fmt: skip


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False, default=str)


def _digest(obj: Any) -> str:
    return hashlib.sha256(_canonical({"v": HASH_VERSION, "x": obj}).encode("utf-8")).hexdigest()[:20]


def run_hash(doc: Mapping[str, Any]) -> str:
    """Key of a resolved config document: SHA-256 of its canonical JSON, 20 hex digits."""
    return _digest(doc)


def set_key_path(doc: dict[str, Any], path: str, value: Any) -> None:
    """Set ``doc[a][b]... = value`` for ``path = "a.b..."``, creating missing tables."""
    parts = path.split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError(
            f"key path {path!r} must be section.key (e.g. 'surface.lam'); valid sections are: {', '.join(SECTIONS)}"
        )
    if parts[0] not in SECTIONS:
        raise ConfigError(f"key path {path!r}: unknown section [{parts[0]}]; valid sections are: {', '.join(SECTIONS)}")
    table = doc
    for i, part in enumerate(parts[:-1]):
        child = table.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"key path {path!r}: {'.'.join(parts[: i + 1])} is a value, not a table")
        table = child
    table[parts[-1]] = copy.deepcopy(value)


def _number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _count(table: Mapping[str, Any], key: str, where: str) -> int:
    n = table.get(key)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"{where}.{key} must be an integer >= 1, got {n!r}")
    if n > MAX_RUNS:
        raise ConfigError(f"{where}.{key} = {n} is above the {MAX_RUNS} runs a sweep may have (MAX_RUNS)")
    return n


def _samples_key(spec: Mapping[str, Any], where: str) -> Mapping[str, Any]:
    """``linspace``'s count under the one name every axis form uses, ``samples`` (``num``: deprecated alias)."""
    if "num" not in spec:
        return spec
    if "samples" in spec:
        raise ConfigError(f"{where}: give the count once, as samples (num is its deprecated alias); got both")
    warnings.warn(
        f"{where}: 'num' is deprecated, write samples = {spec['num']!r} (every axis form counts with 'samples')",
        PdtilcWarning,
        stacklevel=4,
    )
    return {**spec, "samples": spec["num"]}


def _run_count(axes: Mapping[str, list[Any]], combine: str, seeds: int) -> int:
    """Points × seeds, computed from the axis lengths without expanding the product."""
    lengths = [len(v) for v in axes.values()]
    if combine == "zip":
        points = max(lengths, default=1)
    else:
        points = math.prod(lengths)
    return points * seeds


def _interval(value: object, where: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ConfigError(f"{where} must be [low, high], got {value!r}")
    lo, hi = (_number(x, where) for x in value)
    if not lo < hi:
        raise ConfigError(f"{where} must have low < high, got {value!r}")
    return lo, hi


def expand_axis(key: str, spec: object, *, sample_seed: int = 0) -> list[Any]:
    """The values of one axis.

    Forms: a list; ``{values = [...]}``; ``{linspace = [lo, hi], samples = n}`` (n evenly spaced,
    ends included; ``num`` is a deprecated alias of ``samples``, with a :class:`PdtilcWarning`);
    ``{uniform = [lo, hi], samples = n}``; ``{log_uniform = [lo, hi], samples = n}`` (lo > 0; log10
    uniform): every form counts with ``samples``.
    Random forms draw from ``numpy.random.default_rng([seed, crc32(key)])``
    with ``seed`` from the table, else ``sample_seed``: the same file gives the same values, and
    two axes never share their draws. ``samples`` is at most :data:`MAX_RUNS`, checked
    before any value is drawn.
    """
    where = f"axes.{key!r}"
    if isinstance(spec, list):
        values = spec
    elif isinstance(spec, Mapping):
        forms = [f for f in AXIS_FORMS if f in spec]
        allowed = {"values": {"values"}, "linspace": {"linspace", "samples", "num"}}
        if len(forms) != 1:
            raise ConfigError(f"{where} must have exactly one of {', '.join(AXIS_FORMS)}; got keys {sorted(spec)}")
        form = forms[0]
        valid = allowed.get(form, {form, "samples", "seed"})
        extra = sorted(set(spec) - valid)
        if extra:
            raise ConfigError(f"{where}: unknown key {extra[0]!r} for {form}; valid keys are {sorted(valid)}")
        if form == "values":
            values = spec["values"]
        elif form == "linspace":
            lo, hi = _interval(spec["linspace"], f"{where}.linspace")
            values = [float(x) for x in np.linspace(lo, hi, _count(_samples_key(spec, where), "samples", where))]
        else:
            lo, hi = _interval(spec[form], f"{where}.{form}")
            n = _count(spec, "samples", where)
            seed = spec.get("seed", sample_seed)
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                raise ConfigError(f"{where}.seed must be a non-negative integer, got {seed!r}")
            rng = np.random.default_rng([seed, zlib.crc32(key.encode("utf-8"))])
            if form == "uniform":
                values = [float(x) for x in rng.uniform(lo, hi, n)]
            else:
                if lo <= 0:
                    raise ConfigError(f"{where}.log_uniform needs low > 0, got {spec[form]!r}")
                values = [float(x) for x in 10.0 ** rng.uniform(math.log10(lo), math.log10(hi), n)]
    else:
        raise ConfigError(f"{where} must be a list of values or a table ({', '.join(AXIS_FORMS)}); got {spec!r}")
    if not isinstance(values, list) or not values:
        raise ConfigError(f"{where} must give at least one value, got {values!r}")
    return list(values)


def _section(doc: Mapping[str, Any], name: str, keys: tuple[str, ...]) -> dict[str, Any]:
    table = doc.get(name, {})
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{name}] must be a table, got {table!r}")
    extra = sorted(set(table) - set(keys))
    if extra:
        raise ConfigError(f"unknown key {name}.{extra[0]}; valid keys in [{name}] are: {', '.join(keys)}")
    return dict(table)


def _read_toml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ConfigError(f"file not found: {str(path)!r}")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path} is not valid TOML: {err}") from err
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{path} is not UTF-8 text (byte {err.object[err.start]:#04x} at offset {err.start}); save it as UTF-8"
        ) from err
    except OSError as err:
        raise ConfigError(f"cannot read {str(path)!r}: {err}") from err


def scheduler_address(address: str | None, where: str = "--scheduler") -> str | None:
    """``address`` when it is a Dask scheduler address ``[SCHEME://]HOST:PORT``, else :class:`ConfigError`.

    SCHEME is one of :data:`SCHEDULER_SCHEMES` (default tcp), HOST a name, an IPv4 address or
    a bracketed IPv6 one, PORT in 1..65535. None (a local cluster) passes.
    """
    if address is None:
        return None
    match = _ADDRESS.fullmatch(address) if isinstance(address, str) else None
    scheme = match["scheme"] if match else None
    if match is None or (scheme is not None and scheme not in SCHEDULER_SCHEMES) or not 0 < int(match["port"]) < 65536:
        raise ConfigError(
            f"{where} {address!r} is not a Dask scheduler address: expected [SCHEME://]HOST:PORT such as "
            f"'tcp://10.0.0.5:8786', with SCHEME one of {', '.join(SCHEDULER_SCHEMES)} and PORT in 1..65535"
        )
    return address


def read_manifest(path: str | os.PathLike[str], *, require: tuple[str, ...] = ()) -> dict[str, Any]:
    """The JSON object of a sweep folder's ``sweep.json``, or :class:`SweepError` naming the file and the fault.

    Refused: an unreadable or non-UTF-8 file, invalid or too deeply nested JSON, anything but an
    object, and an object whose fields named in ``require`` are missing or not JSON objects
    (``success`` is also checked as a ``[success]`` table).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as err:
        raise SweepError(f"{path} is not UTF-8 text (byte {err.object[err.start]:#04x} at offset {err.start})") from err
    except (OSError, ValueError) as err:
        raise SweepError(f"{path} cannot be read as the sweep's manifest (JSON): {err}") from err
    except RecursionError:
        raise SweepError(f"{path} nests deeper than the JSON reader follows: it is not a sweep manifest") from None
    if not isinstance(doc, dict):
        raise SweepError(f"{path} must hold a JSON object (the sweep's manifest), got {type(doc).__name__}")
    for key in require:
        if not isinstance(doc.get(key), dict):
            raise SweepError(f"{path}: field {key!r} must be a JSON object, got {doc.get(key)!r}")
    if "success" in require:
        extra = sorted(set(doc["success"]) - set(SUCCESS_KEYS))
        if extra:
            raise SweepError(f"{path}: success has unknown key {extra[0]!r}; its keys are {', '.join(SUCCESS_KEYS)}")
        try:
            success_rule(doc["success"], f"{path}: success")
        except ConfigError as err:
            raise SweepError(str(err)) from err
    return doc


def _base_document(raw: object, sweep_file: Path | None) -> tuple[dict[str, Any], str | None]:
    """The base config document and the file its relative paths are resolved against."""
    if raw is None:
        raise ConfigError('a sweep needs a base config: base = "paper" / "path/to/run.toml", or a [base] table')
    if isinstance(raw, Mapping):
        return copy.deepcopy(dict(raw)), str(sweep_file) if sweep_file else None
    if not isinstance(raw, str):
        raise ConfigError(f"base must be a config path, a shipped config name or a table, got {raw!r}")
    shipped = shipped_configs()
    path = Path(raw)
    if not path.is_absolute() and sweep_file is not None:
        path = sweep_file.parent / path
    if not path.is_file() and raw in shipped:
        path = shipped[raw]
    if not path.is_file():
        raise ConfigError(
            f"base config {raw!r} not found (looked for {str(path)!r}); shipped configs: {sorted(shipped)}"
        )
    return _read_toml(path), str(path.resolve())


def _points(axes: dict[str, list[Any]], combine: str) -> list[dict[str, Any]]:
    keys = list(axes)
    if combine == "zip":
        lengths = {k: len(v) for k, v in axes.items()}
        if len(set(lengths.values())) > 1:
            raise ConfigError(f"combine = 'zip' needs axes of equal length, got {lengths}")
        rows = list(zip(*axes.values())) if axes else [()]
    else:
        rows = list(itertools.product(*axes.values()))
    return [dict(zip(keys, row)) for row in rows]


def parse_sweep(doc: Mapping[str, Any], *, source_file: str | None = None) -> SweepSpec:
    """Validate a sweep document and expand it into runs (every run's config is validated)."""
    extra = sorted(set(doc) - set(TOP_KEYS))
    if extra:
        raise ConfigError(f"unknown sweep key {extra[0]!r}; valid keys are: {', '.join(TOP_KEYS)}")
    sweep_file = Path(source_file) if source_file else None
    base, base_file = _base_document(doc.get("base"), sweep_file)
    seeds = doc.get("seeds", 1)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"seeds must be an integer >= 1 (runs per point), got {seeds!r}")
    if seeds > MAX_RUNS:
        raise ConfigError(f"seeds = {seeds} is above the {MAX_RUNS} runs a sweep may have (MAX_RUNS)")
    combine = doc.get("combine", "grid")
    if combine not in COMBINES:
        raise ConfigError(f"combine must be one of {', '.join(map(repr, COMBINES))}; got {combine!r}")
    sample_seed = doc.get("sample_seed", 0)
    if isinstance(sample_seed, bool) or not isinstance(sample_seed, int) or sample_seed < 0:
        raise ConfigError(f"sample_seed must be a non-negative integer, got {sample_seed!r}")

    fixed = doc.get("set", {})
    if not isinstance(fixed, Mapping):
        raise ConfigError(f"[set] must be a table of key path = value, got {fixed!r}")
    for key, value in fixed.items():
        set_key_path(base, str(key), value)
    raw_axes = doc.get("axes", {})
    if not isinstance(raw_axes, Mapping):
        raise ConfigError(f"[axes] must be a table of key path = values, got {raw_axes!r}")
    axes = {str(k): expand_axis(str(k), v, sample_seed=sample_seed) for k, v in raw_axes.items()}
    total = _run_count(axes, combine, seeds)
    if total > MAX_RUNS:
        shape = (" × " if combine == "grid" else " zipped with ").join(f"{len(v)} ({k})" for k, v in axes.items())
        raise ConfigError(
            f"the sweep expands to {total} runs ({shape or '1 point'}, × {seeds} seeds), above the limit of "
            f"{MAX_RUNS} runs (MAX_RUNS); use fewer axis values or seeds, or split it into several sweep files"
        )
    try:
        parse_config(base, source_file=base_file)
    except ConfigError as err:
        raise ConfigError(f"the base config is invalid: {err}") from err

    runs: list[Run] = []
    for params in _points(axes, combine):
        point_doc = copy.deepcopy(base)
        for key, value in params.items():
            set_key_path(point_doc, key, value)
        try:
            parse_config(point_doc, source_file=base_file)
        except ConfigError as err:
            raise ConfigError(f"sweep point {params}: {err}") from err
        point = run_hash(point_doc)
        first_seed = point_doc.get("run", {}).get("seed", 0)
        for i in range(seeds):
            run_doc = copy.deepcopy(point_doc)
            set_key_path(run_doc, "run.seed", first_seed + i)
            runs.append(Run(point, run_hash(run_doc), first_seed + i, dict(params), run_doc))
    keys = [r.key for r in runs]
    if len(set(keys)) != len(keys):
        raise ConfigError("the sweep lists the same run twice (repeated axis values?); every point must differ")

    out = _section(doc, "output", OUTPUT_KEYS)
    dask = _section(doc, "dask", DASK_KEYS)
    succ = _section(doc, "success", SUCCESS_KEYS)
    return SweepSpec(
        runs=tuple(runs),
        axes=axes,
        seeds=seeds,
        combine=combine,
        base=base,
        success=success_rule(succ),
        out=_relative_to(_string(out, "dir", "output"), source_file),
        traces=_boolean(out, "traces", "output"),
        decimate=_integer(out, "decimate", 10, "output", lo=1),
        scheduler=scheduler_address(_string(dask, "scheduler", "dask"), "dask.scheduler"),
        workers=_integer(dask, "workers", None, "dask", lo=1),
        retries=_integer(dask, "retries", 2, "dask", lo=0) or 0,
        source_file=base_file,
    )


def success_rule(table: Mapping[str, Any], name: str = "success") -> SuccessRule:
    """The :class:`SuccessRule` of a ``[success]`` table (absent keys: the defaults), checked key by key."""
    return SuccessRule(
        threshold=_positive(table, "threshold", 0.004, name),
        from_trial=_integer(table, "from_trial", 2, name, lo=1),
        tolerance=_positive(table, "tolerance", 1e-3, name),
    )


def _positive(table: Mapping[str, Any], key: str, default: float, name: str) -> float:
    if key not in table:
        return default
    value = _number(table[key], f"{name}.{key}")
    if value <= 0:
        raise ConfigError(f"{name}.{key} must be > 0, got {value!r}")
    return value


def _integer(table: Mapping[str, Any], key: str, default: Any, name: str, *, lo: int) -> Any:
    if key not in table:
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ConfigError(f"{name}.{key} must be an integer >= {lo}, got {value!r}")
    return value


def _string(table: Mapping[str, Any], key: str, name: str) -> str | None:
    value = table.get(key)
    if value is not None and not isinstance(value, str):
        raise ConfigError(f"{name}.{key} must be a string, got {value!r}")
    return value


def _boolean(table: Mapping[str, Any], key: str, name: str) -> bool:
    value = table.get(key, False)
    if not isinstance(value, bool):
        raise ConfigError(f"{name}.{key} must be true or false, got {value!r}")
    return value


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Read, validate and expand a sweep TOML file."""
    path = Path(path)
    return parse_sweep(_read_toml(path), source_file=str(path.resolve()))
