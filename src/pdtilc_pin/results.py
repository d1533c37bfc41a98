"""ILCResult: the trials of a learning run, their metrics, and a lossless save format.

Folder layout written by :meth:`ILCResult.save`:

- ``trials.npz``: arrays ``trial{k}_{name}`` for k = 1..K and each name in
  :attr:`Trial.ARRAYS`, float64 and bit-exact, each stored losslessly compressed (``"arrays":
  "delta5-zz-shuffle-zlib"``, :func:`encode_array`): the 64-bit patterns of each column,
  differenced 5 times along time as integers (exact, modulo 2⁶⁴), zigzag-mapped, split
  into byte planes and deflated. A 10-trial 20 s run of the paper's arm: 28.8 MB raw,
  7.7 MB so (benchmarks/storage.json). Plus ``reference_{field}``: a user reference's samples
  (times, positions, velocities, accelerations), which ``meta.reference`` then names instead of
  holding them (``"@npz"``), so that ``metrics.json`` stays a few kB.
- ``metrics.json``: ``{"format": 2, "arrays": ..., "meta": {...}, "trials": [{"trial": k, ...}, ...]}``
  with the per-trial metric dicts under the names of :class:`TrialMetrics`.

Format 1 (raw float64 arrays, samples in the JSON) is still read. A checkpoint
(:meth:`ILCResult.save_trials_from`) has ``"layout": "per-trial"`` in ``metrics.json`` and one
``trial{k}.npz`` per trial instead of ``trials.npz``, raw (a checkpoint is written after every
trial, where compressing would cost more than the trial).
Saves are atomic (see :mod:`pdtilc_pin.storage`) and :meth:`ILCResult.load` checks
every file against the format before returning.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
import zlib
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from . import storage
from .exceptions import OutputFolderError, PdtilcError, ResultFormatError
from .metrics import OPTIONAL_KEYS, TrialMetrics
from .references import describe_reference, reference_from_dict
from .surface import PredefinedTimeSurface
from .trial import Trial

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["ILCResult", "saved_reference"]

FORMAT_VERSION = 2
READ_FORMATS = (1, 2)
CODEC = "delta5-zz-shuffle-zlib"
"""The lossless array encoding of ``trials.npz`` (:func:`encode_array`); ``"raw"``: plain float64."""
_DELTA_ORDER = 5  # measured on the paper's run: order 4 8.3 MB, 5 7.7 MB, 6 7.6 MB (zlib level 6)
_ZLIB_LEVEL = 6
_REFERENCE_FIELDS = ("times", "positions", "velocities", "accelerations")
MAX_REFERENCE_VALUES = 50_000_000
"""The most values one saved reference array may declare (400 MB of float64): a larger claim is refused."""


def encode_array(a: np.ndarray) -> np.ndarray:
    """float64 array (samples × …) → uint8 bytes; :func:`decode_array` gives it back bit for bit.

    Per column c (the array as samples × columns, column-major): the 64-bit patterns b_i as
    int64, differenced ``_DELTA_ORDER`` times, d = Δ⁵b (wrapping modulo 2⁶⁴, so exactly
    invertible by 5 cumulative sums), zigzag z = (d << 1) ^ (d >> 63) (small |d| → small z),
    the 8 byte planes of z one after another, deflated (zlib).
    """
    a = np.asarray(a, dtype=np.float64)
    a = a.astype("<f8", copy=False)  # the bit patterns as little-endian words, whatever the machine
    x = np.ascontiguousarray(a.reshape(a.shape[0], -1).T).view("<i8") if a.ndim else a.reshape(1, 1).view("<i8")
    d = x.copy()
    for _ in range(_DELTA_ORDER):
        d[:, 1:] = d[:, 1:] - d[:, :-1]
    z = ((d << 1) ^ (d >> 63)).view("<u8")
    planes = np.ascontiguousarray(z.reshape(-1).view(np.uint8).reshape(-1, 8).T)
    return np.frombuffer(zlib.compress(planes.tobytes(), _ZLIB_LEVEL), dtype=np.uint8)


def decode_array(blob: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """The float64 array of ``shape`` that :func:`encode_array` turned into ``blob``.

    Raises:
        ValueError: the blob does not inflate to exactly the bytes of ``shape`` (it is never
            inflated past them: a small blob cannot claim gigabytes).

    """
    size = 8 * math.prod(shape)
    inflater = zlib.decompressobj()
    raw = inflater.decompress(np.asarray(blob, dtype=np.uint8).tobytes(), size)
    if len(raw) != size or inflater.unconsumed_tail or not inflater.eof:
        raise ValueError(f"it does not inflate to the {size} bytes of shape {shape}")
    rows = shape[0] if shape else 1
    cols = size // 8 // rows if rows else 0
    planes = np.frombuffer(raw, dtype=np.uint8).reshape(8, -1)
    z = np.ascontiguousarray(planes.T).view("<u8").reshape(cols, rows)
    d = (z >> np.uint64(1)).view("<i8") ^ -(z & np.uint64(1)).view("<i8")
    for _ in range(_DELTA_ORDER):
        d = np.cumsum(d, axis=1, dtype=np.int64)
    return np.ascontiguousarray(d.view("<f8").T).reshape(shape).astype(np.float64, copy=False)


def _describe(obj: object) -> object:
    if obj is None:
        return None
    to_dict = getattr(obj, "to_dict", None)
    if callable(to_dict):
        return {"type": type(obj).__name__, **to_dict()}
    return repr(obj)


def saved_reference(meta: dict[str, Any]) -> Any:
    """The reference a run used, rebuilt from its metadata (``meta["reference"]``).

    A registered type (sinusoid, waypoints, csv, min_jerk) rebuilds from its parameters
    or samples; a user's Python reference from its samples on the run's grid (type
    ``sampled``), so q_d(t_i) = q(t_i) − e(t_i) holds again on the saved trials' times.

    Raises:
        ResultFormatError: the metadata has no reference description this version reads
            (e.g. a run saved before references were described).

    """
    doc = meta.get("reference")
    if not isinstance(doc, dict) or "type" not in doc:
        raise ResultFormatError(f"the saved run does not describe its reference in a rebuildable form: {doc!r}")
    if doc["type"] == "SinusoidReference":  # runs saved before the registry named types
        doc = {**doc, "type": "sinusoid"}
    try:
        return reference_from_dict(doc)
    except (KeyError, TypeError, ValueError) as err:
        raise ResultFormatError(f"the saved reference of type {doc['type']!r} cannot be rebuilt: {err}") from err


@dataclass(eq=False)
class ILCResult:
    """Trials and metrics of one learning run.

    Attributes:
        trials: the simulated trials, in order.
        metrics: one :class:`TrialMetrics` per trial.
        meta: robot name, joint names, surface and law parameters, dt, duration,
            disturbance, seed (JSON-ready).

    """

    trials: list[Trial] = field(default_factory=list)
    metrics: list[TrialMetrics] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def empty(
        cls,
        *,
        robot: Any,
        reference: object,
        surface: PredefinedTimeSurface,
        law: object,
        dt: float,
        duration: float,
        disturbance: object,
        seed: int | None,
    ) -> ILCResult:
        """A result with no trial yet and the run's metadata."""
        meta = {
            "robot": robot.name,
            "joint_names": robot.joint_names,
            "locked_joints": robot.locked_joints,
            "urdf_path": str(robot.urdf_path) if robot.urdf_path else None,
            "reference": describe_reference(reference, np.arange(int(round(duration / dt)) + 1) * dt),
            "surface": {
                "Ts": surface.Ts,
                "lam": surface.lam,
                "a": surface.a,
                "b": surface.b,
                "alpha": surface.alpha,
                "t_delta": surface.t_delta,
                "eps": surface.eps,
            },
            "law": _describe(law),
            "dt": dt,
            "duration": duration,
            "disturbance": _describe(disturbance),
            "seed": seed,
        }
        return cls(meta=meta)

    def append(self, trial: Trial, metrics: TrialMetrics) -> None:
        """Add a finished trial."""
        self.trials.append(trial)
        self.metrics.append(metrics)

    def __len__(self) -> int:
        return len(self.trials)

    @property
    def surface(self) -> PredefinedTimeSurface:
        """The surface the run used."""
        return PredefinedTimeSurface(**self.meta["surface"])

    def _stack(self, name: str) -> np.ndarray:
        return np.array([getattr(m, name) for m in self.metrics], dtype=float)

    @property
    def mae_after_ts(self) -> np.ndarray:
        """Trials × n: mean |e| over [Ts, T] [rad]."""
        return self._stack("mae_after_ts")

    @property
    def max_error_after_ts(self) -> np.ndarray:
        """Trials × n: max |e| over [Ts, T] [rad]."""
        return self._stack("max_error_after_ts")

    @property
    def rms_surface(self) -> np.ndarray:
        """Trials × n: RMS of S [rad/s]."""
        return self._stack("rms_surface")

    @property
    def settling_time(self) -> np.ndarray:
        """Trials × n: measured settling time [s]."""
        return self._stack("settling_time")

    @property
    def settling_bound(self) -> np.ndarray:
        """Trials × n: the predefined-time bound for each trial's e(0) [s]."""
        return self._stack("settling_bound")

    @property
    def peak_torque(self) -> np.ndarray:
        """Trials × n: max |u| [N·m]."""
        return self._stack("peak_torque")

    @property
    def peak_torque_after_transient(self) -> np.ndarray:
        """Trials × n: max |u| after the transient window [N·m]."""
        return self._stack("peak_torque_after_transient")

    @property
    def rho_max(self) -> np.ndarray:
        """trials: max ρ((I − M⁻¹·H2)⁻¹) along each trial."""
        return self._stack("rho_max")

    # -- figures (matplotlib, imported only when one is asked for) --------------------
    # The one implementation is app-side (app/plots.py, also the CLI's PNGs); these methods reach it
    # lazily: the one core → app import, allowed by name in tests/test_fence.py and pyproject.toml.
    def plot_tracking(self, trials: Sequence[int] | None = None, *, title: str | None = None) -> Figure:
        """Each joint q [rad] against its reference q_d = q − e, one row per trial (default: the last).

        Returns a :class:`matplotlib.figure.Figure` (lines labelled "reference" and "joint" per
        axes); ``fig.savefig("tracking.png")`` writes it.
        """
        from .app.plots import tracking_figure

        return tracking_figure(self, trials, title)

    def plot_error(self, *, label: str = "run", threshold: float | None = None) -> Figure:
        """Mean |e| over [Ts, T] [rad] against trial k, log scale, one line per joint ("<label>: <joint>").

        The line of joint j has x = 1..K and y = :attr:`mae_after_ts`[:, j]; ``threshold`` adds a
        horizontal line.
        """
        from .app.plots import mae_figure

        return mae_figure({label: self}, threshold)

    def plot_torque(self, trial: int | None = None, *, limits: Sequence[float] | None = None) -> Figure:
        """Applied torque u [N·m] against t [s] at ``trial`` (default: the last), one line per joint.

        ``limits``: ±limits[j] per joint, dotted, in the legend.
        """
        from .app.plots import control_figure

        return control_figure(self, trial, None, limits)

    # -- persistence -----------------------------------------------------------------
    def _metrics_doc(self, layout: str) -> dict[str, Any]:
        doc: dict[str, Any] = {"format": FORMAT_VERSION, "meta": self.meta}
        if layout != LAYOUT_SINGLE:
            doc["layout"] = layout
        doc["trials"] = [{"trial": k, **m.to_dict()} for k, m in enumerate(self.metrics, start=1)]
        return doc

    def _arrays(self, ks: Iterable[int]) -> dict[str, np.ndarray]:
        return {f"trial{k}_{name}": getattr(self.trials[k - 1], name) for k in ks for name in Trial.ARRAYS}

    def save(self, folder: str | Path) -> Path:
        """Write ``trials.npz`` and ``metrics.json`` into ``folder``, atomically.

        Both files are written into a hidden folder beside ``folder``, flushed to disk, and
        the folder is then renamed into place: a reader (or a run killed at any instant)
        finds either the previous complete result or the new complete one, never a mix.
        """
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise OutputFolderError(f"cannot save a result into {str(folder)!r}: it is a file, not a folder")
        try:
            folder.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputFolderError(f"cannot create the folder {str(folder.parent)!r}: {err}") from err
        try:
            with storage.staged_folder(folder) as staging:
                # Plain zlib barely compresses float64 trajectories (29 MB → 23 MB); encode_array's
                # time differences first make them 7.7 MB, losslessly.
                plain = self._arrays(range(1, len(self) + 1))
                # zlib releases the GIL: the arrays are encoded on every core.
                with ThreadPoolExecutor(max_workers=min(len(plain), os.cpu_count() or 1) or 1) as pool:
                    arrays = dict(zip(plain, pool.map(encode_array, plain.values())))
                doc_dict = self._metrics_doc(LAYOUT_SINGLE)
                doc_dict["arrays"] = CODEC
                reference = doc_dict["meta"].get("reference")
                if isinstance(reference, dict) and reference.get("type") == "sampled":
                    moved = dict(reference)
                    for name in _REFERENCE_FIELDS:
                        if isinstance(moved.get(name), list):
                            values = np.asarray(moved[name], dtype=float)
                            arrays[f"reference_{name}"] = encode_array(values)
                            moved[name] = {"@npz": list(values.shape)}  # its own sample count, not the grid's
                    doc_dict["meta"] = {**doc_dict["meta"], "reference": moved}
                storage.atomic_write(staging / NPZ_NAME, partial(_savez, arrays=arrays))
                storage.fault_point("save-npz")
                doc = json.dumps(doc_dict, indent=2) + "\n"
                storage.atomic_write(staging / METRICS_NAME, doc)
                storage.replace_folder(staging, folder)
        except OSError as err:
            raise OutputFolderError(f"cannot save the result into {str(folder)!r}: {err}") from err
        return folder

    def save_trials_from(self, folder: str | Path, first: int = 1) -> Path:
        """Checkpoint layout: write ``trial{k}.npz`` for k = first..K, then ``metrics.json``, each atomically.

        Trials already on disk (k < first) are kept, so saving after every trial costs one
        trial's arrays. ``metrics.json`` is replaced last: it names the trials that count, and a
        ``trial{k}.npz`` written before a kill but not yet named there is ignored (and rewritten).
        """
        folder = Path(folder)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            for k in range(max(1, int(first)), len(self) + 1):
                arrays = self._arrays([k])
                storage.atomic_write(folder / f"trial{k}.npz", partial(_savez, arrays=arrays))
            storage.fault_point("checkpoint-json")
            doc = json.dumps(self._metrics_doc(LAYOUT_PER_TRIAL), indent=2) + "\n"
            storage.atomic_write(folder / METRICS_NAME, doc)
        except OSError as err:
            raise OutputFolderError(f"cannot write the checkpoint into {str(folder)!r}: {err}") from err
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> ILCResult:
        """Read a folder written by :meth:`save` (or :meth:`save_trials_from`), checking everything.

        Raises:
            ResultFormatError: a missing, truncated, empty or foreign file; a ``metrics.json``
                that is not an object or lacks a field; arrays of the wrong shape or non-finite
                where the format forbids it; trial counts that differ between the files. The
                message names the file and the problem.

        """
        folder = Path(folder)
        metrics_path = folder / METRICS_NAME
        if not folder.is_dir():
            raise ResultFormatError(f"{str(folder)!r} is not a saved ILC result: it is not a folder")
        doc = _read_metrics(metrics_path)
        meta = _check_meta(doc["meta"], metrics_path)
        n = len(meta["joint_names"])
        samples = int(round(meta["duration"] / meta["dt"])) + 1
        entries = doc["trials"]
        _check_size(len(entries), samples, n, metrics_path)
        result = cls(meta=meta)
        layout = doc.get("layout", LAYOUT_SINGLE)
        codec = doc.get("arrays", "raw")
        if codec not in ("raw", CODEC) or (codec == CODEC and layout != LAYOUT_SINGLE):
            raise ResultFormatError(
                f"{metrics_path}: arrays {codec!r} is unknown for layout {layout!r}; this version reads 'raw' "
                f"and {CODEC!r} (layout {LAYOUT_SINGLE!r})"
            )
        if layout == LAYOUT_SINGLE:
            with _open_npz(folder / NPZ_NAME) as npz:
                names = [f for f in npz.files if not f.startswith("reference_")]
                _restore_reference(meta, npz, folder / NPZ_NAME)
                found = _trial_numbers(names, folder / NPZ_NAME)
                if found != set(range(1, len(entries) + 1)):
                    raise ResultFormatError(
                        f"{folder / NPZ_NAME} holds trials {_ranges(found)} but {metrics_path} lists "
                        f"{len(entries)} trial(s): the two files do not belong together"
                    )
                for k, entry in enumerate(entries, start=1):
                    trial = _read_trial(npz, k, n, samples, folder / NPZ_NAME, encoded=codec == CODEC)
                    result.append(trial, _read_metrics_entry(entry, k, n, metrics_path))
        elif layout == LAYOUT_PER_TRIAL:
            for k, entry in enumerate(entries, start=1):
                path = folder / f"trial{k}.npz"
                with _open_npz(path) as npz:
                    if _trial_numbers(npz.files, path) != {k}:
                        raise ResultFormatError(f"{path} does not hold exactly the arrays of trial {k}")
                    trial = _read_trial(npz, k, n, samples, path)
                result.append(trial, _read_metrics_entry(entry, k, n, metrics_path))
        else:
            raise ResultFormatError(
                f"{metrics_path}: layout {layout!r} is unknown; "
                f"valid layouts are {LAYOUT_SINGLE!r}, {LAYOUT_PER_TRIAL!r}"
            )
        return result


NPZ_NAME, METRICS_NAME = "trials.npz", "metrics.json"
LAYOUT_SINGLE, LAYOUT_PER_TRIAL = "single", "per-trial"

# Arrays that must be finite: everything but ρ (NaN for laws without it, inf where 1 − μ = 0).
_FINITE_ARRAYS = frozenset(Trial.ARRAYS) - {"rho"}
# Metric fields: (per joint?, allowed non-finite values).
_METRIC_FIELDS: dict[str, tuple[bool, str]] = {
    "mae_after_ts": (True, ""),
    "max_error_after_ts": (True, ""),
    "rms_surface": (True, ""),
    "settling_time": (True, "inf"),
    "settling_bound": (True, ""),
    "peak_torque": (True, ""),
    "peak_torque_after_transient": (True, "nan"),
    "max_torque_step_after_transient": (True, "nan"),
    "torque_variation_after_transient": (True, "nan"),
    "rho_max": (False, "nan inf"),
    "settle_tol": (False, ""),
    "transient_s": (False, ""),
}


def _savez(fh: IO[bytes], arrays: dict[str, np.ndarray]) -> None:
    np.savez(fh, **arrays)  # type: ignore[arg-type]


def _read_metrics(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ResultFormatError(f"{str(path.parent)!r} is not a saved ILC result: {path.name} is missing")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ResultFormatError(f"{path} is not valid JSON: {err}") from err
    except RecursionError:
        raise ResultFormatError(
            f"{path} nests arrays or objects deeper than the JSON reader follows; metrics.json is flat "
            "(format, meta, trials)"
        ) from None
    if not isinstance(doc, dict):
        raise ResultFormatError(f"{path} must hold a JSON object with format, meta and trials; got a {_kind(doc)}")
    if doc.get("format") not in READ_FORMATS:
        raise ResultFormatError(
            f"{path} has format {doc.get('format')!r}; this version reads formats {', '.join(map(str, READ_FORMATS))}"
        )
    for key, kind in (("meta", dict), ("trials", list)):
        if key not in doc:
            raise ResultFormatError(f"{path} lacks the field {key!r} (it has {sorted(doc)})")
        if not isinstance(doc[key], kind):
            raise ResultFormatError(f"{path}: {key!r} must be a JSON {kind.__name__}, got a {_kind(doc[key])}")
    return doc


def _kind(value: object) -> str:
    return {dict: "object", list: "list", str: "string", bool: "boolean", type(None): "null"}.get(
        type(value), type(value).__name__
    )


def _positive(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0


def _check_meta(meta: dict[str, Any], path: Path) -> dict[str, Any]:
    names = meta.get("joint_names")
    if not isinstance(names, list) or not names or not all(isinstance(x, str) for x in names):
        raise ResultFormatError(f"{path}: meta.joint_names must be a non-empty list of joint names, got {names!r}")
    for key in ("dt", "duration"):
        if not _positive(meta.get(key)):
            raise ResultFormatError(f"{path}: meta.{key} must be a positive number [s], got {meta.get(key)!r}")
    steps = meta["duration"] / meta["dt"]
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ResultFormatError(f"{path}: meta.duration / meta.dt = {steps!r} is not a whole number of steps")
    surface = meta.get("surface")
    if not isinstance(surface, dict):
        raise ResultFormatError(f"{path}: meta.surface must be an object of surface parameters, got {surface!r}")
    try:
        PredefinedTimeSurface(**surface)
    except (PdtilcError, TypeError) as err:
        raise ResultFormatError(f"{path}: meta.surface is not a valid surface: {err}") from err
    return meta


def _open_npz(path: Path) -> Any:
    if not path.is_file():
        raise ResultFormatError(f"{str(path.parent)!r} is not a saved ILC result: {path.name} is missing")
    try:
        npz = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise ResultFormatError(f"{path} is not a readable .npz archive (truncated, empty or not npz): {err}") from err
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise ResultFormatError(f"{path} is a single .npy array, not an .npz archive of trials")
    return npz


def _trial_numbers(keys: Iterable[str], path: Path) -> set[int]:
    found = set()
    for key in keys:
        head, _, name = key.partition("_")
        if not head.startswith("trial") or not head[5:].isdigit() or name not in Trial.ARRAYS:
            raise ResultFormatError(
                f"{path} holds an array {key!r} that is not trial{{k}}_{{{'|'.join(Trial.ARRAYS)}}}"
            )
        found.add(int(head[5:]))
    return found


def _ranges(ks: set[int]) -> str:
    return f"{min(ks)}..{max(ks)} ({len(ks)})" if ks else "none"


def _restore_reference(meta: dict[str, Any], npz: Any, path: Path) -> None:
    """Put a user reference's samples, saved in the npz (``"@npz"``), back into ``meta`` as lists."""
    reference = meta.get("reference")
    if not isinstance(reference, dict):
        return
    n = len(meta["joint_names"])
    for name in _REFERENCE_FIELDS:
        marker = reference.get(name)
        if marker == "@npz":  # the first format-2 files: samples on the run's grid
            samples = int(round(meta["duration"] / meta["dt"])) + 1
            shape: tuple[int, ...] = (samples,) if name == "times" else (samples, n)
        elif isinstance(marker, dict) and set(marker) == {"@npz"}:
            dims = marker["@npz"]
            want = 1 if name == "times" else 2
            if (
                not isinstance(dims, list)
                or len(dims) != want
                or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in dims)
                or (want == 2 and dims[1] != n)
                or math.prod(dims) > MAX_REFERENCE_VALUES
            ):
                raise ResultFormatError(
                    f"{path}: metrics.json's meta.reference.{name} must be {{'@npz': "
                    f"{'[samples]' if want == 1 else f'[samples, {n}]'}}} with at most {MAX_REFERENCE_VALUES} "
                    f"values, got {marker!r}"
                )
            shape = tuple(dims)
        else:
            continue
        key = f"reference_{name}"
        if key not in npz.files:
            raise ResultFormatError(f"{path} lacks the array {key!r} that metrics.json's meta.reference names")
        reference[name] = _read_encoded(npz, key, shape, path, f"meta.reference.{name}").tolist()


def _read_encoded(npz: Any, key: str, shape: tuple[int, ...], path: Path, why: str) -> np.ndarray:
    """The float64 array of ``shape`` encoded in member ``key``: its header checked before it is read."""
    _check_encoded_header(npz, key, 8 * math.prod(shape), path)
    try:
        return decode_array(npz[key], shape)
    except ValueError as err:
        raise ResultFormatError(
            f"{path}: array {key!r} is not an encoded array of shape {shape} ({why}): {err}"
        ) from err


def _read_trial(npz: Any, k: int, n: int, samples: int, path: Path, *, encoded: bool = False) -> Trial:
    shapes = _trial_shapes(samples, n)
    arrays = {}
    for name in Trial.ARRAYS:
        key = f"trial{k}_{name}"
        try:
            if encoded:
                arr = _read_encoded(npz, key, shapes[name], path, f"{samples} samples of {n} joints, from meta")
            else:
                _check_header(npz, key, shapes[name], path, f"{samples} samples of {n} joints, from meta")
                arr = npz[key]
        except KeyError:
            raise ResultFormatError(f"{path} lacks the array {key!r} of trial {k}") from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as err:
            raise ResultFormatError(f"{path}: array {key!r} is unreadable (truncated or corrupt): {err}") from err
        if arr.dtype != np.float64:
            raise ResultFormatError(f"{path}: array {key!r} has dtype {arr.dtype}; float64 is expected")
        if arr.shape != shapes[name]:
            raise ResultFormatError(
                f"{path}: array {key!r} has shape {arr.shape}; {shapes[name]} is expected "
                f"({samples} samples of {n} joints, from meta)"
            )
        if name in _FINITE_ARRAYS and not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0].tolist()
            raise ResultFormatError(f"{path}: array {key!r} has a non-finite value at index {bad}; it must be finite")
        arrays[name] = arr
    if not np.all(np.diff(arrays["t"]) > 0) or arrays["t"][0] != 0.0:
        raise ResultFormatError(f"{path}: array 'trial{k}_t' must start at 0 and increase")
    return Trial(**arrays)


def _npy_header(npz: Any, key: str, path: Path) -> tuple[tuple[int, ...], Any, int, int, str]:
    """(shape, dtype, header length, member size, member name) of ``key``'s .npy header, read alone."""
    names = npz.zip.namelist()
    member = key if key in names else f"{key}.npy"
    if member not in names:
        raise KeyError(key)
    info = npz.zip.getinfo(member)
    with npz.zip.open(member) as fh:
        try:
            version = np.lib.format.read_magic(fh)
        except ValueError as err:
            raise ResultFormatError(f"{path}: member {member!r} is not a .npy array: {err}") from err
        if version == (1, 0):
            found, _fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version in ((2, 0), (3, 0)):
            found, _fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:  # pragma: no cover - read_magic accepts only the versions above today
            raise ResultFormatError(f"{path}: member {member!r} has .npy format version {version}, unknown")
        header = fh.tell()
    return tuple(found), dtype, header, info.file_size, member


def _check_encoded_header(npz: Any, key: str, raw_bytes: int, path: Path) -> None:
    """Refuse an encoded member that is not uint8 bytes, or longer than deflate can make ``raw_bytes``.

    Read from the .npy header before the member is: a header can declare gigabytes, which numpy
    would allocate (deflate's worst case is the input plus 5 bytes per 16 kB block plus 6).
    """
    found, dtype, header, size, member = _npy_header(npz, key, path)
    bound = raw_bytes + 5 * (raw_bytes // 16383 + 1) + 6
    if dtype != np.uint8 or len(found) != 1:
        raise ResultFormatError(
            f"{path}: array {key!r} must be encoded bytes (uint8, {CODEC}), got {dtype} of shape {found}"
        )
    if found[0] > bound:
        raise ResultFormatError(
            f"{path}: array {key!r} holds {found[0]} encoded bytes; at most {bound} encode {raw_bytes} bytes of float64"
        )
    if size != header + found[0]:
        raise ResultFormatError(
            f"{path}: member {member!r} holds {size} bytes; its header says {header + found[0]}: "
            "it is truncated or padded"
        )


def _check_header(npz: Any, key: str, shape: tuple[int, ...], path: Path, why: str) -> None:
    """Read only the .npy header of ``key`` and refuse a dtype or shape other than float64 ``shape``.

    Run before the array is read: a small compressed member can declare (and decompress to)
    gigabytes, and numpy allocates what the header declares before anything else is checked.
    A member that is not .npy at all is refused too (numpy would return its whole decompressed bytes).
    """
    found, dtype, header, size, member = _npy_header(npz, key, path)
    if dtype != np.float64:
        raise ResultFormatError(f"{path}: array {key!r} has dtype {dtype}; float64 is expected")
    if tuple(found) != shape:
        raise ResultFormatError(f"{path}: array {key!r} has shape {tuple(found)}; {shape} is expected ({why})")
    body = 8 * math.prod(shape)
    if size != header + body:
        raise ResultFormatError(
            f"{path}: member {member!r} holds {size} bytes; its header says {header + body} "
            f"({header} of header, {body} of float64 data): it is truncated or padded"
        )


def _trial_shapes(samples: int, n: int) -> dict[str, tuple[int, ...]]:
    """The shape of every array of one saved trial."""
    shapes: dict[str, tuple[int, ...]] = {name: (samples, n) for name in Trial.ARRAYS}
    shapes.update(t=(samples,), rho=(samples,), x0=(2 * n,), s0=(n,))
    return shapes


def _check_size(trials: int, samples: int, n: int, path: Path) -> None:
    """Refuse metadata that describes more float64 data than the memory limit allows, before reading any array.

    The arrays take 8 bytes × trials × Σ over :attr:`Trial.ARRAYS` of their sizes; the limit is
    :func:`pdtilc_pin.storage.memory_limit` (``$PDTILC_MEMORY_LIMIT_GB``, else 80 % of the memory).
    """
    need = 8 * trials * sum(math.prod(shape) for shape in _trial_shapes(samples, n).values())
    cap = storage.memory_limit()
    if need > cap:
        raise ResultFormatError(
            f"{path} describes {trials} trials × {samples} samples × {n} joints, {need / 2**30:.3g} GiB "
            f"of float64 arrays, above the memory limit of {cap / 2**30:.3g} GiB "
            f"(${storage.MEMORY_LIMIT_ENV}); it is not a result this machine can load"
        )


def _read_metrics_entry(entry: object, k: int, n: int, path: Path) -> TrialMetrics:
    if not isinstance(entry, dict):
        raise ResultFormatError(f"{path}: trials[{k - 1}] must be an object, got a {_kind(entry)}")
    if entry.get("trial") != k:
        raise ResultFormatError(f"{path}: trials[{k - 1}] has trial = {entry.get('trial')!r}; {k} is expected")
    values = {key: v for key, v in entry.items() if key != "trial"}
    for key in OPTIONAL_KEYS:  # older saves: NaN
        values.setdefault(key, [math.nan] * n)
    if set(values) != set(_METRIC_FIELDS):
        missing, extra = sorted(set(_METRIC_FIELDS) - set(values)), sorted(set(values) - set(_METRIC_FIELDS))
        raise ResultFormatError(f"{path}: trial {k}'s metrics lack {missing} / have unknown {extra}")
    out: dict[str, Any] = {}
    for key, (per_joint, allowed) in _METRIC_FIELDS.items():
        raw = values[key]
        items = raw if per_joint else [raw]
        if not isinstance(items, list) or (per_joint and len(items) != n):
            expect = f"a list of {n} numbers" if per_joint else "a number"
            raise ResultFormatError(f"{path}: trial {k}'s {key} must be {expect}, got {raw!r}")
        nums = [_metric_number(x, allowed, f"{path}: trial {k}'s {key}") for x in items]
        out[key] = nums if per_joint else nums[0]
    return TrialMetrics(**out)


def _metric_number(x: object, allowed: str, where: str) -> float:
    if isinstance(x, str) and x in ("inf", "-inf", "nan"):
        value = float(x)
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        value = float(x)
    else:
        raise ResultFormatError(f"{where} holds {x!r}; a number is expected")
    if math.isnan(value) and "nan" not in allowed or math.isinf(value) and "inf" not in allowed:
        raise ResultFormatError(f"{where} holds {x!r}; it must be finite" + (f" or {allowed}" if allowed else ""))
    return value
