"""File safety: atomic writes, folder swaps, a folder lock, and the memory a run needs.

A reader never sees a half-written file: every file is written beside its final name
(``.NAME.tmp-PID``), flushed and fsynced, then renamed over the old one (``os.replace``
is atomic on POSIX and Windows), and the folder entry is fsynced. A folder is swapped
the same way: the new one is built completely beside the old one, which is renamed
aside only then and removed once the new one is in place.

The lock is an advisory ``fcntl.flock`` on ``FOLDER/.pdtilc.lock`` holding the holder's
pid, host and command; the kernel drops it when the holder dies (even by SIGKILL), so a
lock file left behind is detected as stale and taken over. Where ``fcntl`` is missing,
the lock falls back to exclusive creation plus a liveness check of the recorded pid.

Nothing here follows a symbolic link where it writes: the lock file and every temporary
file are opened with ``O_NOFOLLOW`` (a temporary one also ``O_EXCL``), a lock path that is
a link, a folder or not a regular file is refused with
:class:`~pdtilc_pin.exceptions.OutputFolderError`, and :func:`remove_path` unlinks a link
instead of removing what it points to. :func:`remove_entry` removes an entry of a folder by
name and refuses any name that is not one plain entry (``""``, ``.``, ``..``, a path).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import socket
import stat
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from .exceptions import FolderLockedError, MemoryLimitError, OutputFolderError, ParameterError

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "FAULT_ENV",
    "LOCK_NAME",
    "MEMORY_LIMIT_ENV",
    "FolderLock",
    "atomic_write",
    "check_run_memory",
    "entry_name_ok",
    "fault_point",
    "memory_limit",
    "recover_folder",
    "remove_entry",
    "remove_path",
    "remove_stale_temps",
    "replace_folder",
    "run_memory_bytes",
    "staged_folder",
    "temp_sibling",
]

FAULT_ENV = "PDTILC_TEST_FAULT"
"""Test hook: ``PDTILC_TEST_FAULT=NAME`` makes :func:`fault_point` ``NAME`` SIGKILL the process."""

MEMORY_LIMIT_ENV = "PDTILC_MEMORY_LIMIT_GB"
"""Environment variable overriding the default memory limit of a run [GiB]."""

LOCK_NAME = ".pdtilc.lock"

# Open flags that never follow a symbolic link at the last component (0 where the OS has none).
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)

# Arrays a finished trial keeps, per sample: q, v, qdd, u, e, edot, s, sdot (n each), t and ρ (1 each).
_KEPT_PER_SAMPLE_N, _KEPT_PER_SAMPLE_1 = 8, 2
# Scratch of the trial being simulated, per half-step sample: q_d, q̇_d, q̈_d, u_k, d (n each), decay (1);
# per sample: M(q) and M⁻¹ (n² each).
_SCRATCH_PER_HALF_N, _SCRATCH_PER_HALF_1, _SCRATCH_PER_SAMPLE_NN = 5, 1, 2


def fault_point(name: str) -> None:
    """SIGKILL this process when ``$PDTILC_TEST_FAULT == name`` (used by the fault tests only)."""
    if os.environ.get(FAULT_ENV) == name:
        sys.stdout.flush()
        sys.stderr.flush()
        os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(60)  # pragma: no cover - SIGKILL does not return


def temp_sibling(path: Path, tag: str = "tmp") -> Path:
    """A hidden name beside ``path`` for this process: ``.NAME.TAG-PID``."""
    return path.with_name(f".{path.name}.{tag}-{os.getpid()}")


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse fsync on a folder
        pass
    finally:
        os.close(fd)


def atomic_write(path: str | Path, write: Callable[[IO[bytes]], object] | bytes | str) -> Path:
    """Write ``path`` atomically: into ``.NAME.tmp-PID`` beside it, fsync, rename over ``path``.

    Args:
        write: the bytes or text (UTF-8) to write, or a function that writes into the open binary file.

    """
    path = Path(path)
    tmp = temp_sibling(path)
    try:
        with os.fdopen(_create_exclusive(tmp), "wb") as fh:
            if isinstance(write, str):
                fh.write(write.encode("utf-8"))
            elif isinstance(write, bytes):
                fh.write(write)
            else:
                write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)
    return path


def _create_exclusive(tmp: Path) -> int:
    """Create ``tmp`` anew for writing, never through a symbolic link or into a file left there."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC | getattr(os, "O_BINARY", 0)
    try:
        return os.open(tmp, flags, 0o666)
    except FileExistsError:  # a leftover of a killed process of the same pid (or a planted link): replace it
        remove_path(tmp)
        return os.open(tmp, flags, 0o666)


def remove_path(path: Path) -> None:
    """Remove a file or a folder tree; nothing if it is absent. A symbolic link is unlinked, never followed."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def entry_name_ok(name: object) -> bool:
    """True for a plain, visible name of one entry of a folder: not empty, ``.``, ``..``, hidden or a path.

    Only such names are ever removed or replaced on a manifest's word: ``FOLDER/NAME`` is then
    an entry of ``FOLDER`` itself, never the folder, a parent or a path outside it.
    """
    if not isinstance(name, str) or not name or name.startswith(".") or "\0" in name:
        return False
    separators = {os.sep, "/", "\\"} | ({os.altsep} if os.altsep else set())
    return not any(sep in name for sep in separators) and not (len(name) >= 2 and name[1] == ":")


def remove_entry(folder: Path, name: object) -> bool:
    """Remove the entry ``name`` of ``folder`` (a link is unlinked, not followed); False if the name is refused.

    A name refused by :func:`entry_name_ok` (``""``, ``"."``, ``".."``, an absolute or relative
    path, a hidden name) is never removed: a manifest naming it cannot make this remove ``folder``,
    a parent, or anything outside ``folder``.
    """
    if not entry_name_ok(name):
        return False
    assert isinstance(name, str)
    remove_path(Path(folder) / name)
    return True


def replace_folder(new: Path, final: Path) -> Path:
    """Put the complete folder ``new`` at ``final``, replacing what was there.

    The old ``final`` is renamed to ``.NAME.old-PID`` first, then ``new`` renamed to
    ``final``, then the old one removed: at every instant ``final`` is either the old
    complete folder, absent with the old one beside it (see :func:`recover_folder`), or
    the new complete folder.
    """
    aside = temp_sibling(final, "old")
    had_old = final.exists()
    if had_old:
        remove_path(aside)
        os.replace(final, aside)
    fault_point("replace-folder")
    os.replace(new, final)
    _fsync_dir(final.parent)
    if had_old:
        remove_path(aside)
    return final


def recover_folder(final: Path) -> bool:
    """Undo an interrupted :func:`replace_folder`: put a ``.NAME.old-PID`` back if ``final`` is missing.

    Returns True when a folder was put back.
    """
    if final.exists():
        return False
    asides = sorted(final.parent.glob(f".{final.name}.old-*"), key=lambda p: p.stat().st_mtime)
    if not asides:
        return False
    os.replace(asides[-1], final)
    _fsync_dir(final.parent)
    return True


def remove_stale_temps(folder: Path) -> list[Path]:
    """Remove the ``.*.tmp-PID`` / ``.old-PID`` / ``.staging-PID`` / ``.trash-PID`` leftovers of dead processes."""
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    for entry in folder.iterdir():
        name = entry.name
        if not name.startswith(".") or "-" not in name:
            continue
        stem, _, pid = name.rpartition("-")
        if not pid.isdigit() or not stem.endswith((".tmp", ".old", ".staging", ".trash")):
            continue
        if int(pid) != os.getpid() and not _pid_alive(int(pid)):
            if stem.endswith(".old") and not (folder / stem[1:].rsplit(".", 1)[0]).exists():
                continue  # still the only copy: recover_folder puts it back
            remove_path(entry)
            removed.append(entry)
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - alive, owned by someone else
        return True
    except OSError:  # pragma: no cover
        return False
    return True


class FolderLock:
    """An exclusive lock on a folder, held by one process at a time.

    Use as a context manager. A second holder gets :class:`FolderLockedError` naming the
    first one's pid, host, command and start time.
    """

    def __init__(self, folder: str | Path, command: str = "") -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.command = command or " ".join(sys.argv)
        self._fh: IO[str] | None = None
        self.took_over: dict[str, Any] | None = None

    def holder(self) -> dict[str, Any] | None:
        """What the lock file records (pid, host, command, started), or None (a link is not followed)."""
        try:
            fd = os.open(self.path, os.O_RDONLY | _NOFOLLOW | _CLOEXEC)
        except OSError:
            return None
        try:
            with os.fdopen(fd, "rb") as fh:
                info = json.loads(fh.read(65536).decode("utf-8"))
        except (OSError, ValueError):
            return None
        return info if isinstance(info, dict) else None

    def _open(self) -> IO[str]:
        """Open (create) the lock file, refusing a symbolic link, a folder or anything but a regular file."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | _NOFOLLOW | _CLOEXEC, 0o644)
        except IsADirectoryError:
            raise self._not_a_file("is a folder") from None
        except OSError as err:
            if self.path.is_symlink():
                raise self._not_a_file("is a symbolic link (pdtilc does not follow it)") from None
            raise OutputFolderError(
                f"cannot open the lock file {str(self.path)!r}: {err.strerror or err}; choose another folder (--out)"
            ) from err
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise self._not_a_file("is not a regular file")
        return os.fdopen(fd, "a+", encoding="utf-8")

    def _not_a_file(self, what: str) -> OutputFolderError:
        return OutputFolderError(
            f"the lock file {str(self.path)!r} {what}; pdtilc writes its lock there: remove it, "
            "or choose another folder (--out)"
        )

    def _refuse(self) -> FolderLockedError:
        info = self.holder() or {}
        return FolderLockedError(
            f"output folder {str(self.folder)!r} is in use by another run: pid {info.get('pid', '?')} on host "
            f"{info.get('host', '?')}, command {info.get('command', '?')!r}, started {info.get('started', '?')}; "
            "wait for it to finish, or choose another folder (--out)",
            holder=info,
        )

    def acquire(self) -> FolderLock:
        """Take the lock or raise :class:`FolderLockedError`."""
        for _ in range(10):
            if fcntl is None:  # pragma: no cover - Windows
                self._acquire_by_creation()
                break
            fh = self._open()
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                fh.close()
                raise self._refuse() from None
            # The file may have been unlinked by the previous holder between our open and our flock.
            try:
                same = os.fstat(fh.fileno()).st_ino == os.lstat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._fh = fh
                break
            fh.close()
        else:  # pragma: no cover - ten races in a row
            raise self._refuse()
        self.took_over = self.holder()
        self._write_info()
        return self

    def _acquire_by_creation(self) -> None:  # pragma: no cover - Windows
        try:
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_RDWR)
        except FileExistsError:
            info = self.holder() or {}
            same_host = info.get("host") == socket.gethostname()
            if same_host and isinstance(info.get("pid"), int) and not _pid_alive(info["pid"]):
                self.path.unlink()
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_RDWR)
            else:
                raise self._refuse() from None
        self._fh = os.fdopen(fd, "a+", encoding="utf-8")

    def _write_info(self) -> None:
        assert self._fh is not None
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": self.command,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        self._fh.seek(0)
        self._fh.truncate()
        self._fh.write(json.dumps(info) + "\n")
        self._fh.flush()

    def release(self) -> None:
        """Drop the lock and remove the lock file."""
        if self._fh is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        self._fh.close()  # closing drops the flock
        self._fh = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()


def run_memory_bytes(trials: int, steps: int, n: int) -> int:
    """Bytes a run keeps and uses: trials × (N+1) × (8n + 2) × 8 for the kept trials, plus one trial's scratch.

    ``N`` is the number of steps of a trial and ``n`` the number of joints; the scratch is
    the half-step inputs (2N+1) × (5n + 1) and the stacked M(q), M⁻¹ (N+1) × 2n², 8 bytes each.
    """
    samples = steps + 1
    kept = trials * samples * (_KEPT_PER_SAMPLE_N * n + _KEPT_PER_SAMPLE_1)
    scratch = (2 * steps + 1) * (
        _SCRATCH_PER_HALF_N * n + _SCRATCH_PER_HALF_1
    ) + samples * _SCRATCH_PER_SAMPLE_NN * n * n
    return 8 * (kept + scratch)


def memory_limit() -> int:
    """The most bytes a run may need: ``$PDTILC_MEMORY_LIMIT_GB`` GiB, else 80 % of the physical memory."""
    raw = os.environ.get(MEMORY_LIMIT_ENV)
    if raw:
        try:
            gib = float(raw)
        except ValueError:
            gib = math.nan
        if not (math.isfinite(gib) and gib > 0):
            raise ParameterError(f"{MEMORY_LIMIT_ENV} must be a positive number of GiB, got {raw!r}")
        return int(gib * 2**30)
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        total = 16 * 2**30
    return int(0.8 * total)


def check_run_memory(trials: int, steps: int, n: int, *, limit: int | None = None, what: str = "this run") -> int:
    """Raise :class:`MemoryLimitError` when :func:`run_memory_bytes` exceeds ``limit``; return the estimate."""
    need = run_memory_bytes(int(trials), int(steps), int(n))
    cap = memory_limit() if limit is None else int(limit)
    if need > cap:
        raise MemoryLimitError(
            f"{what} needs about {_human(need)} ({trials} trials × {steps + 1} samples × {n} joints, float64), "
            f"above the limit of {_human(cap)}; use fewer trials, a shorter duration or a larger dt "
            f"(or raise ${MEMORY_LIMIT_ENV})",
            needed=need,
            limit=cap,
        )
    return need


def _human(nbytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if nbytes < 1024 or unit == "PiB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1024
    return f"{nbytes:.3g} PiB"  # pragma: no cover


@contextlib.contextmanager
def staged_folder(final: Path) -> Iterator[Path]:
    """A fresh ``.NAME.staging-PID`` beside ``final``, removed on error."""
    staging = temp_sibling(final, "staging")
    remove_path(staging)
    staging.mkdir(parents=True)
    try:
        yield staging
    except BaseException:
        remove_path(staging)
        raise
