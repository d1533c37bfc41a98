"""Batched Monte Carlo: B independent learning runs (different seeds) advanced together.

The runs share a thread pool. The compiled kernel is called through ctypes, which
releases the GIL, so on a machine with c cores up to c trials run at once; each run
gets its own Pinocchio data, so nothing is shared between threads but the model.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

from .exceptions import ParameterError
from .laws import LearningLaw
from .learning import run_ilc
from .results import ILCResult
from .robot import Robot
from .surface import PredefinedTimeSurface

__all__ = ["run_ilc_batch"]


def run_ilc_batch(
    robot: Robot,
    reference: object,
    surface: PredefinedTimeSurface,
    law: LearningLaw,
    *,
    seeds: Sequence[int],
    trials: int,
    duration: float,
    dt: float = 1e-3,
    disturbance: Callable[..., object] | None = None,
    workers: int | None = None,
    engine: str = "auto",
) -> list[ILCResult]:
    """Run one learning run per seed, concurrently; results in the order of ``seeds``.

    Each run is exactly ``run_ilc(..., seed=seed)``: batching changes the wall time only.
    """
    if not seeds:
        raise ParameterError("seeds must name at least one run, got an empty sequence")
    workers = workers or min(len(seeds), os.cpu_count() or 1)

    def one(seed: int) -> ILCResult:
        own = replace(robot, data=robot.model.createData())
        return run_ilc(
            own,
            reference,
            surface,
            law,
            trials=trials,
            duration=duration,
            dt=dt,
            seed=seed,
            disturbance=disturbance,
            engine=engine,
        )

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, seeds))
