"""A learning run: trials in sequence, each starting from its own initial state.

Trial k+1 is driven by the law's feedback with the memory u_k; between trials the law's
update turns trial k into u_{k+1} (for the paper's law: the torque applied at each sample
of trial k; u_0 ≡ 0). Initial states default to the paper's
``x0 = (rand(2n) − 0.5)·10``, drawn with ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from . import storage
from .disturbance import guard_disturbance
from .exceptions import (
    ConvergenceConditionWarning,
    DisturbanceError,
    DivergenceError,
    LinearisationError,
    ParameterError,
    ResumeError,
    ShapeError,
)
from .laws import LearningLaw
from .laws.base import TrialModel
from .metrics import DEFAULT_SETTLE_TOL, DEFAULT_TRANSIENT_S, trial_metrics
from .references import sample_reference
from .results import ILCResult
from .robot import Robot, joint_ranges, velocity_limits
from .sim import TrialSetup, run_trial
from .surface import PredefinedTimeSurface
from .trial import DEFAULT_DIVERGENCE_BOUND, TimeGrid

if TYPE_CHECKING:
    from .sim import DigitalSettings, Plant

__all__ = ["ProgressPrinter", "default_initial_states", "paper_initial_states", "run_ilc", "run_setup", "trial_model"]

ProgressFn = Callable[[int, int, "ILCResult"], None]


def paper_initial_states(trials: int, n: int, seed: int | None = None, spread: float = 10.0) -> np.ndarray:
    """The paper's x0 = (rand(2n) − 0.5)·spread per trial: q(0), q̇(0) uniform in ±spread/2."""
    rng = np.random.default_rng(seed)
    return (rng.random((trials, 2 * n)) - 0.5) * spread


def default_initial_states(
    robot: Robot,
    trials: int,
    *,
    center: np.ndarray,
    position_fraction: float = 0.1,
    velocity_fraction: float = 0.1,
    seed: int | None = None,
) -> np.ndarray:
    """Initial states x0 = (q(0), q̇(0)), one row per trial.

    q(0) is uniform in center ± position_fraction·range/2 (clipped to the limits) and
    q̇(0) uniform in ±velocity_fraction·v_max.
    """
    rng = np.random.default_rng(seed)
    lower, upper, span = joint_ranges(robot)
    n = robot.nv
    unit = rng.random((trials, 2 * n)) * 2.0 - 1.0
    q0 = np.clip(center + unit[:, :n] * position_fraction * span / 2, lower, upper)
    v0 = unit[:, n:] * velocity_fraction * velocity_limits(robot)
    return np.hstack([q0, v0])


class ProgressPrinter:
    """Default progress display: one line per finished trial on stderr."""

    def __init__(self, label: str = "", stream: Any = None) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self._start = time.perf_counter()

    def __call__(self, k: int, total: int, result: ILCResult) -> None:
        """Print trial k of total, its mean |e| after Ts and the elapsed time."""
        mae = result.metrics[-1].mae_after_ts
        elapsed = time.perf_counter() - self._start
        eta = elapsed / k * (total - k)
        bar = "#" * int(20 * k / total)
        # Up to 3 joints each; more (Panda's 7) as the worst one, so that the line stays within 100 columns.
        errors = ", ".join(f"{x:.2e}" for x in mae) if len(mae) <= 3 else f"{max(mae):.2e} (worst of {len(mae)})"
        print(
            f"{self.label}[{bar:<20}] trial {k}/{total}  mean|e| after Ts = {errors} rad  "
            f"({elapsed:.1f} s, ~{eta:.0f} s left)",
            file=self.stream,
            flush=True,
        )


def run_ilc(
    robot: Robot,
    reference: object,
    surface: PredefinedTimeSurface,
    law: LearningLaw,
    *,
    trials: int,
    duration: float,
    dt: float = 1e-3,
    initial_states: np.ndarray | None = None,
    seed: int | None = None,
    disturbance: Callable[..., object] | None = None,
    progress: ProgressFn | bool | None = None,
    divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
    settle_tol: float = DEFAULT_SETTLE_TOL,
    transient_s: float = DEFAULT_TRANSIENT_S,
    engine: str = "auto",
    resume: ILCResult | None = None,
    digital: DigitalSettings | None = None,
    plant: Plant | Robot | None = None,
) -> ILCResult:
    """Run ``trials`` learning trials of ``duration`` seconds and return an :class:`ILCResult`.

    Args:
        initial_states: ``trials × 2n`` array (q then q̇ per row); None draws the
            paper's random states from ``seed``.
        disturbance: d(t) or d(t, q, v) [N·m] added to the joint torques.
        progress: a callable ``(k, trials, result_so_far)``, True for the default
            printer, or None/False for silence.
        engine: ``"auto"`` (the compiled kernel where it applies), ``"compiled"`` or
            ``"python"`` (the reference implementation); both give the same trials.
        resume: a partial result of this very run (same robot, law, reference, initial
            states): its trials are kept as trials 1..m and the run continues with trial
            m + 1, the memory rebuilt by replaying the law's update over the saved trials,
            so the continued run is bit-identical to an uninterrupted one.
        digital: run every trial in digital mode (:mod:`pdtilc_pin.sim.digital`), on the control
            grid ``digital.period`` (``dt`` is then ignored), against ``plant`` (default ``robot``).
        plant: the digital mode's plant: a :class:`~pdtilc_pin.sim.plant.Plant` (e.g. MuJoCo's,
            :meth:`~pdtilc_pin.sim.setup.PlantSettings.build`) or a Robot.

    Raises:
        ParameterError, ShapeError: bad arguments (named in the message).
        DivergenceError: a trial diverged; ``err.partial`` holds the finished trials.
        DisturbanceError: the disturbance raised or gave non-finite torques (``err.partial`` too).
        MemoryLimitError: the trials would not fit in memory (estimated before allocating).
        ResumeError: ``resume`` comes from another run (robot, surface, law, grid or initial states).

    """
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ParameterError(f"trials must be an integer >= 1, got {trials!r}")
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
    return run_setup(
        setup,
        law,
        trials=trials,
        initial_states=initial_states,
        seed=seed,
        progress=progress,
        settle_tol=settle_tol,
        transient_s=transient_s,
        resume=resume,
    )


def run_setup(
    setup: TrialSetup,
    law: LearningLaw,
    *,
    trials: int,
    initial_states: np.ndarray | None = None,
    seed: int | None = None,
    progress: ProgressFn | bool | None = None,
    settle_tol: float = DEFAULT_SETTLE_TOL,
    transient_s: float = DEFAULT_TRANSIENT_S,
    resume: ILCResult | None = None,
) -> ILCResult:
    """:func:`run_ilc` on a :class:`~pdtilc_pin.sim.setup.TrialSetup` (the same arguments, the same result)."""
    robot, reference, surface, grid = setup.robot, setup.reference, setup.surface, setup.grid
    disturbance = setup.disturbance
    n = robot.nv
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ParameterError(f"trials must be an integer >= 1, got {trials!r}")
    duration = grid.duration
    storage.check_run_memory(int(trials), grid.steps, n)
    if not surface.Ts < duration:
        raise ParameterError(
            f"the predefined time Ts = {surface.Ts!r} s must be shorter than the trial duration "
            f"{duration!r} s, or no error after Ts is measured"
        )
    if law.n != n:
        raise ShapeError(f"the learning law is sized for {law.n} joints; robot {robot.name!r} has {n}")
    if initial_states is None:
        x0s = paper_initial_states(int(trials), n, seed)
    else:
        x0s = np.asarray(initial_states, dtype=float)
        if x0s.shape != (trials, 2 * n):
            raise ShapeError(
                f"initial_states must have shape ({trials}, {2 * n}) (trials × (q, q̇)), got shape {x0s.shape}"
            )
    if progress is True:
        progress = ProgressPrinter()
    result = ILCResult.empty(
        robot=robot,
        reference=reference,
        surface=surface,
        law=law,
        dt=grid.dt,
        duration=grid.duration,
        disturbance=disturbance,
        seed=seed if initial_states is None else None,
    )
    if setup.digital is not None:
        result.meta["digital"] = setup.digital.to_dict()
        result.meta["plant_mass"] = setup.true_plant.total_mass
        result.meta["plant"] = setup.true_plant.name
    if law.needs_linearisation:
        law.bind(trial_model(setup))
    memory = np.zeros((grid.steps + 1, n))
    # the memory's anti-windup bound: the actuator's torque limit, for a torque-interface law only
    torque_law = getattr(law, "interface", "torque") == "torque"
    limit = setup.digital.torque_limit if setup.digital is not None and torque_law else None
    first = 1
    if resume is not None:
        _resume_into(result, resume, x0s, grid, n)
        first = len(resume) + 1
        for trial in result.trials:  # the memory as the law's update built it, trial by trial
            memory = law.next_memory(memory, trial, limit=limit)
    guarded = dataclasses.replace(setup, disturbance=guard_disturbance(disturbance))
    for k in range(first, int(trials) + 1):
        try:
            trial = run_trial(guarded, law, x0s[k - 1], memory, trial_index=k)
        except DivergenceError as err:
            err.partial = result
            raise
        except DisturbanceError as err:
            raise DisturbanceError(f"trial {k}: {err}", trial=k, time=err.time, partial=result) from err
        except np.linalg.LinAlgError as err:  # M(q) singular somewhere along the trial (an engine's ρ or solve)
            raise DivergenceError(
                f"trial {k}: M(q) is singular along the trial ({err})", trial=k, time=math.nan, partial=result
            ) from err
        metrics = trial_metrics(trial, surface, settle_tol=settle_tol, transient_s=transient_s)
        if metrics.rho_max >= 1.0:
            where = int(np.argmax(trial.rho >= 1.0))
            warnings.warn(
                ConvergenceConditionWarning(
                    f"trial {k}: {law.rho_label} = {trial.rho[where]:.4g} ≥ 1 at t = {trial.t[where]:.4g} s "
                    f"(max {metrics.rho_max:.4g} along the trial); the {law.name or type(law).__name__} law's "
                    f"convergence condition fails: {law.convergence_hint()}"
                ),
                stacklevel=3,
            )
        result.append(trial, metrics)
        try:
            memory = law.next_memory(memory, trial, limit=limit)
        except LinearisationError as err:  # the finished trials are kept
            raise LinearisationError(f"trial {k}: {err}", sample=err.sample, trial=k, partial=result) from err
        if progress:
            progress(k, int(trials), result)
    return result


def trial_model(setup: TrialSetup) -> TrialModel:
    """What a model-based law linearises with: the controller's model, q_d, the grid, how the trial is simulated."""
    qd, vd, _ = sample_reference(setup.reference, setup.grid.half_times, setup.robot.nv)
    digital = setup.digital
    if digital is None:
        return TrialModel(setup.robot, setup.grid, qd, vd, "ideal", surface=setup.surface)
    return TrialModel(
        setup.robot,
        setup.grid,
        qd,
        vd,
        "digital",
        substeps=digital.substeps,
        sensor_delay=digital.sensor_delay,
        actuator_delay=digital.actuator_delay,
        surface=setup.surface,
    )


_RESUME_META = ("robot", "joint_names", "surface", "law", "dt", "duration", "reference", "disturbance")


def _resume_into(result: ILCResult, resume: ILCResult, x0s: np.ndarray, grid: TimeGrid, n: int) -> None:
    """Copy the trials of ``resume`` into ``result`` after checking they belong to this run."""
    if not isinstance(resume, ILCResult):
        raise ResumeError(f"resume must be an ILCResult (e.g. ILCResult.load(checkpoint)), got {type(resume).__name__}")
    if len(resume) > len(x0s):
        raise ResumeError(f"resume holds {len(resume)} trials; this run has only {len(x0s)}")
    for key in _RESUME_META:
        ours = json.loads(json.dumps(result.meta.get(key), default=str))
        if _comparable(resume.meta.get(key)) != _comparable(ours):
            raise ResumeError(
                f"cannot resume: the saved run has {key} = {resume.meta.get(key)!r}, this run has {ours!r}"
            )
    for k, trial in enumerate(resume.trials, start=1):
        if trial.u.shape != (grid.steps + 1, n) or not np.array_equal(trial.x0, x0s[k - 1]):
            raise ResumeError(f"cannot resume: trial {k} of the saved run started from another initial state")
        result.append(trial, resume.metrics[k - 1])


def _comparable(described: object) -> object:
    """A described object, or None for a repr with a memory address (a plain function differs in every process)."""
    return None if isinstance(described, str) and " at 0x" in described else described
