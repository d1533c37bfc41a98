"""The output folder of a command: checked first, locked, claimed, checkpointed, published whole.

Every command that writes a folder (``run``, ``paper``, ``compare``, ``robustness``, ``sweep``)
goes through :class:`RunFolder`. Life of ``OUT``:

1. before anything is computed: ``OUT`` is created if needed and must be a writable folder
   (:class:`~pdtilc_pin.exceptions.OutputFolderError` otherwise); ``OUT/.pdtilc.lock``
   is taken, so a second command into ``OUT`` refuses, naming the holder
   (:class:`~pdtilc_pin.exceptions.FolderLockedError`). ``OUT/.pdtilc-manifest.json`` says
   which command owns the folder and which of its entries that command wrote. A folder
   without a manifest is claimed only if it holds nothing but other pdtilc folders (or, for
   a sweep, its own data): one with foreign files is refused, never cleaned; one owned by
   another command is refused (``compare`` never replaces a run's ``REPORT.md``);
2. after every trial of ``run``: ``OUT/checkpoint/`` gets that trial's ``trial{k}.npz`` and a
   new ``metrics.json``, each written atomically; ``pdtilc run CONFIG --resume`` loads it,
   refuses it if the resolved config differs, and continues bit-identically;
3. at the end, :meth:`RunFolder.publish`: every output is written into the hidden
   ``OUT/.outputs.staging-PID/``; the manifest, rewritten atomically with the new list and
   a ``publishing`` note (the staging folder, the old outputs to drop), is the commit point;
   then each output is moved into ``OUT`` (the old one into ``OUT/.outputs.trash-PID/``), the
   old outputs not written again are dropped, the note is removed, staging, trash and the
   checkpoint are removed. A kill before the commit leaves the old set (the staging folder is
   discarded by the next command); a kill after it leaves the new set, which readers
   (:func:`current_outputs`, ``pdtilc view``) find through the note and the next command into
   ``OUT`` completes. Only names the manifest lists are ever removed or replaced, and only
   names that are one plain entry of ``OUT`` (:func:`pdtilc_pin.storage.entry_name_ok`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import sys
import tempfile
import time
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

__all__ = [
    "CHECKPOINT",
    "KINDS",
    "MANIFEST",
    "RunFolder",
    "check_output_folder",
    "config_fingerprint",
    "current_outputs",
    "manifest_results",
    "read_manifest",
    "write_file_into",
]

CHECKPOINT = "checkpoint"
MANIFEST = ".pdtilc-manifest.json"
MANIFEST_FORMAT = 2
KINDS = ("run", "paper", "compare", "robustness", "sweep", "dryrun")
"""The commands that own an output folder (the manifest's ``kind``)."""
SWEEP_MANIFEST = "sweep.json"
# Entries a command keeps in its folder beside its published outputs (never published, never dropped).
_DATA: dict[str, tuple[str, ...]] = {"sweep": (SWEEP_MANIFEST, "points", "traces")}
# What a sweep folder from before the manifest holds besides its data: the summary (claimed as outputs).
_SWEEP_LEGACY = ("SUMMARY.md", "summary.json", "sweep_*.png")
_STAGING_RE = re.compile(r"\.outputs\.staging-\d+")
_CHECKPOINT_FILE_RE = re.compile(r"(trial\d+\.npz|metrics\.json|\..*\.tmp-\d+)")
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


def read_manifest(folder: str | Path, *, strict: bool = False) -> dict[str, Any] | None:
    """The manifest of an output folder, its names checked (None: no manifest).

    Returns ``{"kind", "outputs", "results", "publishing"}``: names refused by
    :func:`~pdtilc_pin.storage.entry_name_ok` are dropped, so no caller ever acts on them;
    ``publishing`` is ``{"staging", "remove"}`` while a publication is being completed, else None.

    Raises:
        OutputFolderError: with ``strict``, a manifest that is not readable JSON of this form.

    """
    path = Path(folder) / MANIFEST
    if not os.path.lexists(path):
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(doc, dict):
            raise ValueError(f"a JSON {type(doc).__name__}, not an object")
    except (OSError, ValueError) as err:
        if not strict:
            return None
        raise OutputFolderError(
            f"{str(path)!r} is not a readable pdtilc manifest ({err}); it says which files pdtilc may replace "
            "there: remove the folder's pdtilc outputs and the manifest by hand, or choose another folder (--out)"
        ) from err

    def names(value: object) -> list[str]:
        return [n for n in value if storage.entry_name_ok(n)] if isinstance(value, list) else []

    outputs, results = names(doc.get("outputs")), names(doc.get("results"))
    kind = doc.get("kind")
    if kind not in KINDS:  # a manifest of format 1 (run and paper only)
        kind = "paper" if any(r.startswith("case") for r in results) else "run"
    publishing = doc.get("publishing")
    if isinstance(publishing, dict) and _STAGING_RE.fullmatch(str(publishing.get("staging", ""))):
        publishing = {"staging": str(publishing["staging"]), "remove": names(publishing.get("remove"))}
    else:
        publishing = None
    return {"kind": kind, "outputs": outputs, "results": [r for r in results if r in outputs],
            "publishing": publishing}  # fmt: skip


def _staging_of(folder: Path, doc: dict[str, Any]) -> Path | None:
    """The staging folder a manifest's ``publishing`` note names, if it is a real folder of ``folder``."""
    publishing = doc.get("publishing")
    if not publishing:
        return None
    staging = folder / publishing["staging"]
    return staging if staging.is_dir() and not staging.is_symlink() else None


def current_outputs(folder: str | Path) -> dict[str, Path] | None:
    """Where each output of the folder's current (last committed) set is (None: no manifest).

    While a publication is being completed, an output not yet moved is read from the staging
    folder: a reader sees the new set whole, never a mix of old and new, and never a staging,
    trash or ``.old`` copy.
    """
    folder = Path(folder)
    doc = read_manifest(folder)
    if doc is None:
        return None
    staging = _staging_of(folder, doc)
    located = {}
    for name in doc["outputs"]:
        pending = staging / name if staging is not None else None
        located[name] = pending if pending is not None and os.path.lexists(pending) else folder / name
    return located


def manifest_results(folder: str | Path) -> dict[str, Path] | None:
    """Where the saved results (``run``, ``case1``, ...) of the folder's current set are (None: no manifest)."""
    doc = read_manifest(folder)
    located = current_outputs(folder)
    if doc is None or located is None:
        return None
    return {name: located[name] for name in doc["results"]}


def _nested_pdtilc_folder(path: Path) -> bool:
    """A folder another pdtilc command owns (it has a manifest or is a sweep folder)."""
    owned = (path / MANIFEST).is_file() or (path / SWEEP_MANIFEST).is_file()
    return path.is_dir() and not path.is_symlink() and owned


def write_file_into(path: str | Path, write: Callable[[Path], object], command: str = "") -> Path:
    """Write one file the user named (``pdtilc view --html``): folder checked, locked, file written atomically.

    The folder is checked (and created) before ``write`` runs; ``write(tmp)`` writes the file
    under a temporary name, renamed over ``path`` once complete. Into a pdtilc output folder the
    file is also listed in its manifest, so the folder's next publication replaces or drops it
    like the rest of its outputs.

    Raises:
        OutputFolderError: the folder is not writable or in use, or ``path`` is a folder.

    """
    path = Path(path)
    folder = check_output_folder(path.parent)
    if path.is_dir() and not path.is_symlink():
        raise OutputFolderError(f"{str(path)!r} is a folder; give the name of the file to write")
    with storage.FolderLock(folder, command or " ".join(["pdtilc", *sys.argv[1:]])):
        tmp = storage.temp_sibling(path)
        try:
            write(tmp)
            os.replace(tmp, path)
        except OSError as err:
            raise OutputFolderError(f"cannot write {str(path)!r} ({err}); nothing was replaced") from err
        finally:
            storage.remove_path(tmp)
        doc = read_manifest(folder)
        if doc is not None and storage.entry_name_ok(path.name) and path.name not in doc["outputs"]:
            doc["outputs"] = sorted([*doc["outputs"], path.name])
            _write_manifest(folder, doc)
    return path


def _write_manifest(folder: Path, doc: dict[str, Any]) -> None:
    body = {"format": MANIFEST_FORMAT, "kind": doc["kind"], "outputs": doc["outputs"], "results": doc["results"]}
    if doc.get("publishing"):
        body["publishing"] = doc["publishing"]
    storage.atomic_write(folder / MANIFEST, json.dumps(body, indent=2) + "\n")


class RunFolder:
    """An output folder held by one command: ``with RunFolder(out, command, kind="run") as folder: ...``.

    Entering checks the folder, takes its lock, completes (or discards) an interrupted
    publication and claims the folder for ``kind`` (see the module docstring); all of it
    before the command computes anything.
    """

    def __init__(self, out: str | Path, command: str = "", *, kind: str = "run") -> None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        self.out = Path(out)
        self.kind = kind
        self.lock = storage.FolderLock(self.out, command or " ".join(["pdtilc", *sys.argv[1:]]))
        self._written: set[int] = set()
        self._doc: dict[str, Any] = {"kind": kind, "outputs": [], "results": [], "publishing": None}
        self._step = 0

    @property
    def checkpoint_dir(self) -> Path:
        """``OUT/checkpoint``: the finished trials of the run in progress."""
        return self.out / CHECKPOINT

    def __enter__(self) -> RunFolder:
        check_output_folder(self.out)
        self.lock.acquire()
        try:
            self._recover()
            if self.kind == "run":
                self._check_checkpoint()
            self._claim()
        except BaseException:
            self.lock.release()
            raise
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

    # -- what is ours -----------------------------------------------------------------
    def _recover(self) -> None:
        """Complete a committed publication, put back a folder left aside by a killed swap, drop dead temporaries."""
        doc = read_manifest(self.out, strict=True)
        if doc is not None and doc["publishing"]:
            self._doc = doc
            self._complete(doc)
        for entry in list(self.out.iterdir()):  # a kill inside storage.replace_folder: put the old folder back
            name = entry.name
            if name.startswith(".") and ".old-" in name:
                final = name[1:].rsplit(".old-", 1)[0]
                if storage.entry_name_ok(final):
                    storage.recover_folder(self.out / final)
        storage.remove_stale_temps(self.out)

    def _claim(self) -> None:
        """Refuse a folder with foreign content or of another command; write the manifest of a new folder."""
        doc = read_manifest(self.out, strict=True)
        if doc is not None:
            if doc["kind"] != self.kind:
                shown = ", ".join(doc["outputs"][:6]) or "no outputs yet"
                raise OutputFolderError(
                    f"output folder {str(self.out)!r} holds the outputs of `pdtilc {doc['kind']}` ({shown}); "
                    f"`pdtilc {self.kind}` would replace them: choose another folder (--out)"
                )
            self._doc = doc
            return
        claimed: list[str] = []
        if self.kind == "sweep" and (self.out / SWEEP_MANIFEST).is_file():
            claimed = sorted({p.name for pattern in _SWEEP_LEGACY for p in self.out.glob(pattern)})
        data = set(_DATA.get(self.kind, ())) | set(claimed)
        foreign = []
        for entry in sorted(self.out.iterdir()):
            name = entry.name
            if name.startswith(".") or name in data or _nested_pdtilc_folder(entry):
                continue
            if self.kind == "run" and name == CHECKPOINT and self._checkpoint_is_ours():
                continue
            foreign.append(name + ("/" if entry.is_dir() else ""))
        if foreign:
            shown = ", ".join(foreign[:8]) + (f" and {len(foreign) - 8} more" if len(foreign) > 8 else "")
            raise OutputFolderError(
                f"output folder {str(self.out)!r} holds files pdtilc did not list as its own ({shown}) and no "
                f"{MANIFEST}; pdtilc replaces only what it wrote and never cleans a folder: choose an empty or new "
                "folder (--out), or move those files away (outputs of a pdtilc older than the manifest included)"
            )
        self._doc = {"kind": self.kind, "outputs": claimed, "results": [], "publishing": None}
        _write_manifest(self.out, self._doc)

    def _claim_name(self, name: str) -> str:
        """A name for a new output outside a publication (a ``*_partial``): ``name`` unless a foreign entry has it."""
        chosen, k = name, 1
        while os.path.lexists(self.out / chosen) and chosen not in self._doc["outputs"]:
            k += 1
            chosen = f"{name}-{k}"
        if chosen not in self._doc["outputs"]:
            self._doc["outputs"] = sorted([*self._doc["outputs"], chosen])
            _write_manifest(self.out, self._doc)
        return chosen

    def _checkpoint_is_ours(self) -> bool:
        cp = self.checkpoint_dir
        if cp.is_symlink() or not cp.is_dir():
            return False
        return all(
            _CHECKPOINT_FILE_RE.fullmatch(entry.name) and entry.is_file() and not entry.is_symlink()
            for entry in cp.iterdir()
        )

    def _check_checkpoint(self) -> None:
        cp = self.checkpoint_dir
        if not os.path.lexists(cp):
            return
        if cp.is_symlink() or not cp.is_dir():
            what = "a symbolic link (pdtilc does not follow it)" if cp.is_symlink() else "not a folder"
            raise OutputFolderError(f"{str(cp)!r} is {what}; pdtilc keeps its checkpoint there: remove it")
        if not self._checkpoint_is_ours():
            raise OutputFolderError(
                f"{str(cp)!r} holds files pdtilc did not write (a checkpoint holds only trial<k>.npz and "
                "metrics.json); move them away or choose another folder (--out)"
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
        self._check_checkpoint()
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
            folder = err.partial.save(self.out / self._claim_name(name))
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
            message = str(err)
            for name in moved:
                final = self._claim_name(name)
                storage.replace_folder(staging / name, self.out / final)
                message = message.replace(str(staging / name), str(self.out / final))
            raise type(err)(
                message.replace(str(staging), str(self.out)), trial=err.trial, time=err.time, partial=err.partial
            ) from err

    # -- publication -----------------------------------------------------------------
    def publish(self, write: Callable[[Path], object], results: list[str], *, kept: str | None = None) -> list[Path]:
        """Write the outputs with ``write(staging)`` and make them the folder's current set, as one step.

        The old set stays whole until the commit (the manifest rewritten with the new list);
        from the commit on the new set is what every reader sees, and the next command into the
        folder completes a publication a kill interrupted (see the module docstring).

        Args:
            write: writes every output of the command into the folder it is given.
            results: names of the saved results among them (``run``, ``case1``, ...), for ``pdtilc view``.
            kept: where the data already saved is, for the message of a failed write (a full disk).

        Raises:
            OutputFolderError: writing failed (the old outputs are intact, and so is ``kept``), or an
                output's name is taken in ``OUT`` by an entry pdtilc did not write (the new outputs
                are then left in ``OUT/unpublished-…``, nothing replaced).

        """
        self._step = 0
        staging = storage.temp_sibling(self.out / "outputs", "staging")
        storage.remove_path(staging)
        staging.mkdir()
        try:
            try:
                write(staging)
            except OSError as err:
                saved = f"; {kept}" if kept else ""
                raise OutputFolderError(
                    f"writing the outputs into {str(self.out)!r} failed ({err}); nothing there was replaced: the "
                    f"previous outputs in {str(self.out)!r} are intact{saved}"
                ) from err
            self._fault()
            names = sorted(e.name for e in staging.iterdir() if storage.entry_name_ok(e.name))
            taken = [n for n in names if os.path.lexists(self.out / n) and n not in self._doc["outputs"]]
            if taken:
                aside = f"unpublished-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"  # not listed: kept
                os.replace(staging, self.out / aside)
                raise OutputFolderError(
                    f"output folder {str(self.out)!r} holds {', '.join(taken)}, which pdtilc did not write there; "
                    f"nothing was replaced: the new outputs are in {str(self.out / aside)!r}"
                )
            doc = {
                "kind": self.kind,
                "outputs": names,
                "results": [r for r in results if r in names],
                "publishing": {
                    "staging": staging.name,
                    "remove": sorted(set(self._doc["outputs"]) - set(names)),
                },
            }
        except BaseException:
            storage.remove_path(staging)
            raise
        _write_manifest(self.out, doc)  # the commit point
        self._doc = doc
        self._fault()
        self._complete(doc)
        return [self.out / name for name in names]

    def _complete(self, doc: dict[str, Any]) -> None:
        """Move a committed set into place, drop the old outputs it does not have, clear the note (idempotent)."""
        try:
            self._move_into_place(doc)
        except OSError as err:
            raise OutputFolderError(
                f"the new outputs of {str(self.out)!r} are committed but could not all be moved into place ({err}); "
                "`pdtilc view` reads them where they are, and the next pdtilc command into the folder finishes the move"
            ) from err

    def _move_into_place(self, doc: dict[str, Any]) -> None:
        staging = _staging_of(self.out, doc)
        trash = storage.temp_sibling(self.out / "outputs", "trash")
        for name in doc["outputs"]:
            source, target = (staging / name if staging is not None else None), self.out / name
            if source is None or not os.path.lexists(source):
                continue  # moved already
            if os.path.lexists(target):
                self._to_trash(target, trash)
                self._fault()
            os.replace(source, target)
            self._fault()
        for name in doc["publishing"]["remove"]:
            if os.path.lexists(self.out / name):
                self._to_trash(self.out / name, trash)
                self._fault()
        self._doc = {**doc, "publishing": None}
        _write_manifest(self.out, self._doc)
        self._fault()
        if staging is not None:
            storage.remove_path(staging)
        storage.remove_path(trash)
        if doc["kind"] == "run" and self._checkpoint_is_ours():
            storage.remove_path(self.checkpoint_dir)
        self._fault()

    @staticmethod
    def _to_trash(target: Path, trash: Path) -> None:
        trash.mkdir(exist_ok=True)
        aside = trash / target.name
        storage.remove_path(aside)
        os.replace(target, aside)

    def _fault(self) -> None:
        """Test hook: ``PDTILC_TEST_FAULT=publish-step-N`` kills the process at the N-th step of a publication."""
        self._step += 1
        storage.fault_point(f"publish-step-{self._step}")
