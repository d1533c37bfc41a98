"""Batched Monte Carlo: B independent learning runs (different seeds) advanced together.

The runs share a thread pool and one :class:`~pdtilc_pin.sim.setup.TrialSetup`. The compiled
kernel releases the GIL, so on a machine with c cores up to c trials run at once; each run gets
its own Pinocchio data (and each trial its own plant data), so nothing is shared between threads
but the models.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from .exceptions import ParameterError
from .laws import LearningLaw
from .learning import run_setup
from .metrics import DEFAULT_SETTLE_TOL, DEFAULT_TRANSIENT_S
from .results import ILCResult
from .robot import Robot
from .sim import DigitalSettings, Plant, TrialSetup
from .surface import PredefinedTimeSurface
from .trial import DEFAULT_DIVERGENCE_BOUND

__all__ = ["run_ilc_batch", "run_setup_batch"]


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
    digital: DigitalSettings | None = None,
    plant: Plant | Robot | None = None,
    initial_states: Sequence[np.ndarray | None] | None = None,
    resume: Sequence[ILCResult | None] | None = None,
    divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
    settle_tol: float = DEFAULT_SETTLE_TOL,
    transient_s: float = DEFAULT_TRANSIENT_S,
) -> list[ILCResult]:
    """Run one learning run per seed, concurrently; results in the order of ``seeds``.

    Each run is exactly ``run_ilc(..., seed=seed)`` with the same options (digital mode, plant,
    engine); batching changes the wall time only. ``initial_states`` and ``resume``, when given,
    hold one entry per seed (None: the seed's random states / a fresh run).
    """
    setup = TrialSetup.build(
        robot,
        reference,
        surface,
        duration=duration,
        dt=dt,
        disturbance=disturbance,
        digital=digital,
        plant=plant,
        engine=engine,
        divergence_bound=divergence_bound,
    )
    return run_setup_batch(
        setup,
        law,
        seeds=seeds,
        trials=trials,
        workers=workers,
        initial_states=initial_states,
        resume=resume,
        settle_tol=settle_tol,
        transient_s=transient_s,
    )


def run_setup_batch(
    setup: TrialSetup,
    law: LearningLaw,
    *,
    seeds: Sequence[int],
    trials: int,
    workers: int | None = None,
    initial_states: Sequence[np.ndarray | None] | None = None,
    resume: Sequence[ILCResult | None] | None = None,
    settle_tol: float = DEFAULT_SETTLE_TOL,
    transient_s: float = DEFAULT_TRANSIENT_S,
) -> list[ILCResult]:
    """:func:`run_ilc_batch` on a :class:`~pdtilc_pin.sim.setup.TrialSetup`: one run per seed, in parallel."""
    seeds = list(seeds)
    if not seeds:
        raise ParameterError("seeds must name at least one run, got an empty sequence")
    for name, given in (("initial_states", initial_states), ("resume", resume)):
        if given is not None and len(given) != len(seeds):
            raise ParameterError(f"{name} must hold one entry per seed ({len(seeds)}), got {len(given)}")
    states = list(initial_states) if initial_states is not None else [None] * len(seeds)
    resumes = list(resume) if resume is not None else [None] * len(seeds)
    workers = workers or min(len(seeds), os.cpu_count() or 1)

    def one(i: int) -> ILCResult:
        own = dataclasses.replace(setup, robot=replace(setup.robot, data=setup.robot.model.createData()))
        return run_setup(
            own,
            law,
            trials=trials,
            initial_states=states[i],
            seed=seeds[i],
            resume=resumes[i],
            settle_tol=settle_tol,
            transient_s=transient_s,
        )

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, range(len(seeds))))
