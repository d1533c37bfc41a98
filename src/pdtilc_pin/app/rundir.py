"""The output folder of a run: checked first, locked, checkpointed after every trial, published whole.

Life of ``OUT`` during ``pdtilc run`` (and ``pdtilc paper``, without the checkpoint):

1. before any trial: ``OUT`` is created if needed and must be a writable folder
   (:class:`~pdtilc_pin.exceptions.OutputFolderError` otherwise); ``OUT/.pdtilc.lock``
   is taken, so a second run into ``OUT`` refuses, naming the holder
   (:class:`~pdtilc_pin.exceptions.FolderLockedError`);
2. after every trial: ``OUT/checkpoint/`` gets that trial's ``trial{k}.npz`` and a new
   ``metrics.json``, each written atomically; ``pdtilc run CONFIG --resume`` loads it,
   refuses it if the resolved config differs, and continues bit-identically;
3. at the end: the saved run, figures and report are written into a hidden staging
   folder, then moved into ``OUT``; whatever the previous run there wrote and this one did
   not (older figures, a ``run_partial``), and the checkpoint, are then removed. The list
   of what a run wrote is kept in ``OUT/.pdtilc-manifest.json``; ``pdtilc view OUT`` reads
   only the results it names.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from types import TracebackType
from typing import Any

from .. import storage
from ..exceptions import DisturbanceError, DivergenceError, OutputFolderError, ResultFormatError, ResumeError
from ..learning import ProgressPrinter
from ..results import ILCResult
from .config import ExperimentConfig

__all__ = ["CHECKPOINT", "MANIFEST", "RunFolder", "check_output_folder", "config_fingerprint", "manifest_results"]

CHECKPOINT = "checkpoint"
MANIFEST = ".pdtilc-manifest.json"
# What pdtilc writes into an output folder, for folders from before the manifest existed.
_LEGACY_OUTPUTS = (
    "run",
    "case1",
    "case2",
    "run_partial",
    "case1_partial",
    "case2_partial",
    "REPORT.md",
    "trials.html",
    "mae_vs_trial.png",
    "*_tracking.png",
    "*_tracking_trial*.png",
    "*_control_trial*.png",
    "*_settling.png",
)
# Keys of the resolved config that do not change the trials.
_NOT_FINGERPRINTED = ("out", "html", "source_file")


def check_output_folder(out: Path) -> Path:
    """Create ``out`` if needed and make sure it is a folder this process can write into.

    Raises:
        OutputFolderError: ``out`` (or a parent) is a file, cannot be created, or is not writable.

    """
    out = Path(out)
    for parent in (out, *out.parents):
        if parent.exists() and not parent.is_dir():
            raise OutputFolderError(f"output folder {str(out)!r} cannot be used: {str(parent)!r} is a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputFolderError(f"output folder {str(out)!r} cannot be created: {err.strerror or err}") from err
    try:
        fd, probe = tempfile.mkstemp(prefix=".pdtilc-write-probe-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise OutputFolderError(
            f"output folder {str(out)!r} is not writable: {err.strerror or err}; choose another folder (--out)"
        ) from err
    return out


def config_fingerprint(config: ExperimentConfig) -> tuple[str, dict[str, Any]]:
    """(sha256, the fingerprinted values) of the resolved config and the robot file's bytes."""
    values = {k: v for k, v in asdict(config).items() if k not in _NOT_FINGERPRINTED}
    values = json.loads(json.dumps(values, default=str))
    source = Path(config.robot_source())
    if source.suffix.lower() in (".urdf", ".xml") and source.is_file():
        values["robot_file_sha256"] = hashlib.sha256(source.read_bytes()).hexdigest()
    digest = hashlib.sha256(json.dumps(values, sort_keys=True).encode("utf-8")).hexdigest()
    return digest, values


def manifest_results(folder: Path) -> list[str] | None:
    """Names of the saved results the last completed run wrote into ``folder`` (None: no manifest)."""
    try:
        doc = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    names = doc.get("results") if isinstance(doc, dict) else None
    return [n for n in names if isinstance(n, str)] if isinstance(names, list) else None


class RunFolder:
    """An output folder held by this run: ``with RunFolder(out, command) as folder: ...``."""

    def __init__(self, out: str | Path, command: str = "") -> None:
        self.out = Path(out)
        self.lock = storage.FolderLock(self.out, command or " ".join(["pdtilc", *sys.argv[1:]]))
        self._written: set[int] = set()

    @property
    def checkpoint_dir(self) -> Path:
        """``OUT/checkpoint``: the finished trials of the run in progress."""
        return self.out / CHECKPOINT

    def __enter__(self) -> RunFolder:
        check_output_folder(self.out)
        self.lock.acquire()
        for entry in list(self.out.iterdir()):  # a run killed inside a folder swap: put the old folder back
            name = entry.name
            if name.startswith(".") and ".old-" in name:
                storage.recover_folder(self.out / name[1:].rsplit(".old-", 1)[0])
        storage.remove_stale_temps(self.out)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.lock.release()
        if exc_type is KeyboardInterrupt and self._written:
            print(
                f"\ninterrupted: {len(self._written)} finished trial(s) are saved in {self.checkpoint_dir}; "
                "the same command with --resume continues the run",
                file=sys.stderr,
            )

    # -- checkpoint ------------------------------------------------------------------
    def load_checkpoint(self, fingerprint: tuple[str, dict[str, Any]]) -> ILCResult:
        """The checkpoint to resume, after checking it was made with the same resolved config.

        Raises:
            ResumeError: no checkpoint, an unreadable one, or one from another config (the keys that differ).

        """
        digest, values = fingerprint
        if not (self.checkpoint_dir / "metrics.json").is_file():
            raise ResumeError(
                f"nothing to resume in {str(self.out)!r}: no {CHECKPOINT}/ there (a run leaves one when it is "
                "interrupted); run without --resume to start afresh"
            )
        try:
            saved = ILCResult.load(self.checkpoint_dir)
        except ResultFormatError as err:
            raise ResumeError(f"the checkpoint cannot be resumed: {err}") from err
        if saved.meta.get("config_hash") != digest:
            old = saved.meta.get("resolved_config") or {}
            differ = sorted(k for k in set(old) | set(values) if old.get(k) != values.get(k))
            shown = ", ".join(f"{k}: {old.get(k)!r} → {values.get(k)!r}" for k in differ[:6]) or "unknown"
            raise ResumeError(
                f"the checkpoint in {str(self.checkpoint_dir)!r} was made with another configuration ({shown}); "
                "resume with the same config and overrides, or run without --resume to start afresh"
            )
        self._written = set(range(1, len(saved) + 1))
        return saved

    def discard_checkpoint(self) -> int:
        """Remove an old checkpoint before a fresh run; returns how many trials it held."""
        count = 0
        with contextlib.suppress(ResultFormatError, OSError):
            count = len(ILCResult.load(self.checkpoint_dir))
        storage.remove_path(self.checkpoint_dir)
        self._written = set()
        return count

    def checkpointer(
        self, fingerprint: tuple[str, dict[str, Any]], extra_meta: dict[str, Any], printer: ProgressPrinter | None
    ) -> Callable[[int, int, ILCResult], None]:
        """A ``run_ilc`` progress callback that saves the trials so far, then prints the progress line."""
        digest, values = fingerprint
        meta = {**extra_meta, "config_hash": digest, "resolved_config": values}

        def progress(k: int, total: int, result: ILCResult) -> None:
            snapshot = ILCResult(trials=result.trials, metrics=result.metrics, meta={**result.meta, **meta})
            first = min(set(range(1, len(result) + 1)) - self._written, default=len(result) + 1)
            snapshot.save_trials_from(self.checkpoint_dir, first)
            self._written |= set(range(1, len(result) + 1))
            storage.fault_point(f"after-checkpoint-{k}")
            if printer is not None:
                printer(k, total, result)

        return progress

    @contextlib.contextmanager
    def keep_partial(self, name: str) -> Iterator[None]:
        """On divergence or a failing disturbance, save the finished trials into ``OUT/name`` and say so."""
        try:
            yield
        except (DivergenceError, DisturbanceError) as err:
            if err.partial is None or len(err.partial) == 0:
                raise
            folder = err.partial.save(self.out / name)
            storage.remove_path(self.checkpoint_dir)  # the same trials; resuming would fail the same way
            raise type(err)(
                f"{err} — the {len(err.partial)} trial(s) finished before it are saved in {folder}",
                trial=err.trial,
                time=err.time,
                partial=err.partial,
            ) from err

    @contextlib.contextmanager
    def keep_partial_from(self, staging: Path) -> Iterator[None]:
        """On divergence, move the ``*_partial`` results already saved in ``staging`` into ``OUT``."""
        try:
            yield
        except (DivergenceError, DisturbanceError) as err:
            moved = [part.name for part in sorted(staging.glob("*_partial")) if part.is_dir()]
            if not moved:
                raise
            for name in moved:
                storage.replace_folder(staging / name, self.out / name)
            raise type(err)(
                str(err).replace(str(staging), str(self.out)), trial=err.trial, time=err.time, partial=err.partial
            ) from err

    # -- publication -----------------------------------------------------------------
    def publish(self, write: Callable[[Path], object], results: list[str]) -> list[Path]:
        """Write the outputs with ``write(staging)``, move them into ``OUT``, drop the previous run's leftovers.

        Args:
            write: writes every output of the run into the folder it is given.
            results: names of the saved results among them (``run``, ``case1``, ...), for ``pdtilc view``.

        """
        with storage.staged_folder(self.out / ".outputs") as staging:
            write(staging)
            storage.fault_point("publish")
            names = sorted(entry.name for entry in staging.iterdir())
            for name in names:
                source, target = staging / name, self.out / name
                if source.is_dir():
                    storage.replace_folder(source, target)
                else:
                    os.replace(source, target)
            storage.remove_path(staging)
        for stale in self._previous_outputs() - set(names):
            storage.remove_path(self.out / stale)
        storage.remove_path(self.checkpoint_dir)
        doc = {"outputs": names, "results": [r for r in results if r in names]}
        storage.atomic_write(self.out / MANIFEST, json.dumps(doc, indent=2) + "\n")
        return [self.out / name for name in names]

    def _previous_outputs(self) -> set[str]:
        try:
            doc = json.loads((self.out / MANIFEST).read_text(encoding="utf-8"))
            listed = doc.get("outputs") if isinstance(doc, dict) else None
        except (OSError, ValueError):
            listed = None
        found = {p.name for pattern in _LEGACY_OUTPUTS for p in self.out.glob(pattern)}
        if isinstance(listed, list):
            found |= {n for n in listed if isinstance(n, str) and "/" not in n and not n.startswith(".")}
        return found
