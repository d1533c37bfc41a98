"""Running a sweep on dask.distributed: runs as tasks, results streamed into the sweep folder.

The driver (this process) submits every run not yet in the folder as one task, keyed
``pdtilc-run-<run key>``, and writes each result as it arrives (``as_completed``). Only the
driver writes, each run to its own file under its key (see :mod:`.sweep_store`), so:

- a killed worker: Dask reschedules its task on another worker (and ``retries`` re-runs a
  task that raised); a result that still arrives twice is written once;
- Ctrl-C or a killed driver: the finished runs are on disk, the runs in flight are lost,
  and re-running the same command runs only those.

Cluster: by default an embedded ``LocalCluster`` (one single-threaded worker process per
core, on 127.0.0.1); with ``scheduler = "tcp://HOST:PORT"`` an existing cluster, whose
workers must import ``pdtilc_pin`` (install the package there, or start ``dask worker``
with ``PYTHONPATH`` pointing at ``src/``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TextIO

from ..exceptions import DivergenceError, PdtilcError, SweepError
from .sweep import Run, SweepSpec
from .sweep_store import SweepStore, metric_cells

__all__ = ["RunRecord", "RunTask", "SweepOutcome", "execute_run", "run_sweep"]

TRACE_ARRAYS = ("t", "q", "e", "u")
"""Arrays kept per trial with ``[output] traces = true`` (times [s], q and e [rad], u [N·m])."""

MAX_WARNING_CHARS = 1000


@dataclass(frozen=True)
class RunTask:
    """What a worker needs to run one learning run (pickled to the worker)."""

    key: str
    point: str
    seed: int
    doc: dict[str, Any]
    source_file: str | None = None
    traces: bool = False
    decimate: int = 10


@dataclass
class RunRecord:
    """A finished run: its rows (one per trial) and, if asked for, its decimated traces."""

    key: str
    status: str
    rows: list[dict[str, Any]]
    traces: dict[str, Any] | None = None


def execute_run(task: RunTask) -> RunRecord:
    """Validate and run one config (no output written); a divergence or a config error is an outcome."""
    from .config import parse_config
    from .experiment import run_experiment

    start = time.perf_counter()
    result: Any = None
    error: PdtilcError | None = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            _, result = run_experiment(parse_config(task.doc, source_file=task.source_file), progress=None)
            status = "ok"
        except DivergenceError as err:
            status, error, result = "diverged", err, err.partial
        except PdtilcError as err:
            status, error = "error", err
    seen = dict.fromkeys(str(w.message) for w in caught)
    base = {
        "point": task.point,
        "run": task.key,
        "seed": task.seed,
        "status": status,
        "message": None if error is None else str(error),
        "diverged_trial": error.trial if isinstance(error, DivergenceError) else None,
        "diverged_time": error.time if isinstance(error, DivergenceError) else None,
        "run_seconds": time.perf_counter() - start,
        "warnings": "; ".join(seen)[:MAX_WARNING_CHARS] or None,
    }
    finished = list(result.metrics) if result is not None else []
    rows = [{**base, "trial": k, **metric_cells(asdict(m))} for k, m in enumerate(finished, start=1)]
    if error is not None:
        trial = error.trial if isinstance(error, DivergenceError) else None
        rows.append({**base, "trial": trial, **metric_cells(None)})
    traces = None
    if task.traces and result is not None and len(result.trials):
        step = slice(None, None, task.decimate)
        traces = {
            f"trial{k}_{name}": getattr(trial, name)[step]
            for k, trial in enumerate(result.trials, start=1)
            for name in TRACE_ARRAYS
        }
    return RunRecord(task.key, status, rows, traces)


def _worker_probe() -> str:
    """Run on every worker before the sweep: proves that it imports pdtilc_pin."""
    import pdtilc_pin

    return pdtilc_pin.__version__


@dataclass
class SweepOutcome:
    """What one call of :func:`run_sweep` did.

    Attributes:
        total: runs in the sweep; resumed: runs found done in the folder and skipped;
        written: runs written by this call; duplicates: results that arrived for a run already
        written (a retried task), not written again; statuses: count of each status written;
        failed: (run key, error) of tasks that raised (nothing written: a re-run retries them);
        damaged: run key → why its file in the folder was not a whole run (run again by this call);
        interrupted: stopped by Ctrl-C; wall_s: seconds.

    """

    total: int
    resumed: int = 0
    written: int = 0
    duplicates: int = 0
    statuses: dict[str, int] = field(default_factory=dict)
    failed: list[tuple[str, str]] = field(default_factory=list)
    damaged: dict[str, str] = field(default_factory=dict)
    interrupted: bool = False
    wall_s: float = 0.0

    @property
    def complete(self) -> bool:
        """Every run of the sweep is in the folder."""
        return self.resumed + self.written == self.total


class SweepProgress:
    """Progress bar on a stream: done/total, statuses, failures, runs/s and ETA."""

    def __init__(self, total: int, resumed: int, stream: TextIO | None = None) -> None:
        self.total, self.resumed = total, resumed
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.counts: dict[str, int] = {}
        self.failed = 0
        self.start = self._last = time.perf_counter()
        self._drawn = -1

    def update(self, status: str | None) -> None:
        """Count a finished run (None: a failed task) and redraw if due."""
        if status is None:
            self.failed += 1
        else:
            self.counts[status] = self.counts.get(status, 0) + 1
        now = time.perf_counter()
        if now - self._last >= (0.2 if self.tty else 2.0) or self._finished == self.total - self.resumed:
            self._last = now
            self._draw(now)

    @property
    def _finished(self) -> int:
        return sum(self.counts.values()) + self.failed

    def _draw(self, now: float) -> None:
        done = self.resumed + self._finished
        self._drawn = done
        elapsed = now - self.start
        rate = self._finished / elapsed if elapsed > 0 else 0.0
        left = (self.total - done) / rate if rate > 0 else float("inf")
        eta = time.strftime("%H:%M:%S", time.gmtime(left)) if left != float("inf") else "?"
        bar = "#" * int(24 * done / max(1, self.total))
        counts = " ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        line = (
            f"sweep [{bar:<24}] {done}/{self.total} runs ({self.resumed} resumed) | {counts or 'ok 0'} | "
            f"failed {self.failed} | {rate:.2f} runs/s | ETA {eta}"
        )
        print(("\r" if self.tty else "") + line, end="" if self.tty else "\n", file=self.stream, flush=True)

    def close(self) -> None:
        """Final redraw (if anything changed) and newline."""
        if self._drawn != self.resumed + self._finished:
            self._draw(time.perf_counter())
        if self.tty:
            print(file=self.stream, flush=True)


@contextlib.contextmanager
def _client(address: str | None, workers: int | None) -> Iterator[Any]:
    from dask.distributed import Client, LocalCluster

    if address:
        try:
            client = Client(address, timeout=30)
        except (OSError, TimeoutError) as err:
            raise SweepError(f"cannot reach the Dask scheduler at {address!r}: {err}") from err
        try:
            client.wait_for_workers(1, timeout=120)
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",  # any free port: several sweeps (or users) on one machine
        silence_logs=logging.ERROR,
    )
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM (``kill PID``) stops the driver like Ctrl-C: finished runs kept, the in-flight ones cancelled."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _task(spec: SweepSpec, run: Run) -> RunTask:
    return RunTask(run.key, run.point, run.seed, run.doc, spec.source_file, spec.traces, spec.decimate)


def _collect(
    finished: Iterable[Any], runs: dict[Any, Run], store: SweepStore, outcome: SweepOutcome, bar: SweepProgress | None
) -> None:
    """Write each result as its future finishes; count the tasks that raised."""
    for future in finished:
        run = runs.pop(future)
        status: str | None = None
        if future.status == "finished":
            record: RunRecord = future.result()
            if store.write(run.key, run.params, record.rows, record.traces):
                outcome.written += 1
                outcome.statuses[record.status] = outcome.statuses.get(record.status, 0) + 1
            else:
                outcome.duplicates += 1
            status = record.status
        else:
            error = future.exception() if future.status == "error" else future.status
            outcome.failed.append((run.key, f"{type(error).__name__}: {error}"))
        future.release()
        if bar:
            bar.update(status)


def run_sweep(
    spec: SweepSpec,
    out: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    stream: TextIO | None = None,
) -> SweepOutcome:
    """Run every run of ``spec`` not yet stored in ``out`` on Dask, writing each as it finishes.

    Args:
        scheduler: ``tcp://HOST:PORT`` of an existing cluster (default ``spec.scheduler``; None:
            an embedded ``LocalCluster``).
        workers: size of the embedded cluster (default ``spec.workers``, else one per core).
        progress: draw the progress bar on ``stream`` (stderr by default).

    Raises:
        SweepError: the folder holds another sweep; the scheduler cannot be reached or its
            workers cannot import pdtilc_pin.
        OutputFolderError: the folder is not writable, holds foreign files or is in use
            (:class:`~pdtilc_pin.exceptions.FolderLockedError`), checked before any run.

    """
    start = time.perf_counter()
    store = SweepStore(out, spec)
    with store.lock():
        store.open()
        done = store.done()
        pending = [r for r in spec.runs if r.key not in done]
        outcome = SweepOutcome(total=len(spec.runs), resumed=len(spec.runs) - len(pending))
        outcome.damaged = {k: v for k, v in store.damaged.items() if k in {r.key for r in pending}}
        if not pending:
            outcome.wall_s = time.perf_counter() - start
            return outcome
        with _client(scheduler or spec.scheduler, workers or spec.workers) as client:
            try:
                client.run(_worker_probe)
            except Exception as err:  # noqa: BLE001 - any failure here means the workers cannot run tasks
                raise SweepError(
                    f"the Dask workers cannot import pdtilc_pin ({type(err).__name__}: {err}); install the package "
                    "on every worker, or start `dask worker` with PYTHONPATH=<repo>/src"
                ) from err
            from dask.distributed import as_completed

            bar = SweepProgress(outcome.total, outcome.resumed, stream) if progress else None
            runs = {}
            for run in pending:
                future = client.submit(
                    execute_run, _task(spec, run), key=f"pdtilc-run-{run.key}", retries=spec.retries, pure=False
                )
                runs[future] = run
            try:
                with _terminate_as_interrupt():
                    _collect(as_completed(list(runs)), runs, store, outcome, bar)
            except KeyboardInterrupt:
                outcome.interrupted = True
                client.cancel(list(runs))
            finally:
                if bar:
                    bar.close()
    outcome.wall_s = time.perf_counter() - start
    return outcome


def describe(outcome: SweepOutcome, out: Path) -> str:
    """A few lines for the console after a sweep."""
    statuses = ", ".join(f"{v} {k}" for k, v in sorted(outcome.statuses.items())) or "none"
    lines = [
        f"{outcome.total} runs: {outcome.resumed} already in {out}, {outcome.written} written now ({statuses}), "
        f"{len(outcome.failed)} failed, {outcome.duplicates} duplicate results ignored; {outcome.wall_s:.1f} s"
    ]
    lines += [f"  failed {key}: {msg}" for key, msg in outcome.failed[:5]]
    if outcome.damaged:
        lines.append(f"{len(outcome.damaged)} damaged run file(s) found and run again:")
        lines += [f"  {msg}" for msg in list(outcome.damaged.values())[:5]]
    if outcome.interrupted:
        lines.append("interrupted: the runs in flight are lost; run the same command again to resume")
    elif not outcome.complete:
        lines.append("incomplete: run the same command again to retry the failed runs")
    lines.append(f"table: {out / 'points'} (pyarrow.dataset); summary: pdtilc sweep {out} --summary")
    return "\n".join(lines)
