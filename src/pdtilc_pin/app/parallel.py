"""Independent runs on the available cores: a thread pool whose results come back in input order.

The compiled kernel releases the GIL during a trial, so runs that share nothing (each law of a
comparison, each robustness cell, each sensitivity variant, each paper case) overlap on the cores
with threads; each run keeps its own robot (its own ``pin.Data``), law and random generator, so the
results are those of the serial loop bit for bit (tests/test_parallel.py), only their wall time
changes. ``PDTILC_WORKERS`` sets the number of threads (``1``: the serial loop); the default is the
number of cores this process may use.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from ..exceptions import ParameterError

__all__ = ["parallel_imap", "parallel_map", "worker_count"]

T = TypeVar("T")
R = TypeVar("R")


def worker_count() -> int:
    """``PDTILC_WORKERS`` if set (an integer ≥ 1), else the cores this process may run on."""
    raw = os.environ.get("PDTILC_WORKERS")
    if raw is not None and raw.strip():
        try:
            value = int(raw)
        except ValueError:
            value = 0
        if value < 1:
            raise ParameterError(f"PDTILC_WORKERS must be an integer >= 1 (1: serial), got {raw!r}")
        return value
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def parallel_map(fn: Callable[[T], R], items: Iterable[T], *, workers: int | None = None) -> list[R]:
    """``[fn(x) for x in items]``, up to ``workers`` (default :func:`worker_count`) at a time.

    The list is in input order; the first exception raised by ``fn`` is raised here (after the
    runs already started have finished).
    """
    return list(parallel_imap(fn, items, workers=workers))


def parallel_imap(fn: Callable[[T], R], items: Iterable[T], *, workers: int | None = None) -> Iterator[R]:
    """:func:`parallel_map` yielding each result, in input order, as soon as it and those before it are done.

    For progress in order while the runs overlap: the caller prints result k when results 0..k are in.
    """
    todo = list(items)
    n = min(worker_count() if workers is None else workers, len(todo))
    if n <= 1:
        yield from (fn(x) for x in todo)
        return
    with ThreadPoolExecutor(max_workers=n, thread_name_prefix="pdtilc-run") as pool:
        yield from pool.map(fn, todo)
