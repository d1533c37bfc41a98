"""One trial, either mode, any engine: the engine registry and the dispatcher.

The ideal mode (:mod:`~pdtilc_pin.sim.ideal`) solves the algebraic loop exactly at every RK4
stage; the digital mode (:mod:`~pdtilc_pin.sim.digital`) runs the controller every period
against a plant. ``"auto"`` hands a trial to the compiled kernel (:mod:`~pdtilc_pin.sim.compiled`)
where it applies, else to numpy.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from .. import kernel
from ..controller import _rho_along
from ..disturbance import depends_on_state, sample_disturbance
from ..exceptions import DivergenceError, ParameterError, PdtilcWarning, ShapeError
from ..laws import LearningLaw
from ..references import sample_reference
from ..robot import Robot
from ..surface import PredefinedTimeSurface
from ..trial import DEFAULT_DIVERGENCE_BOUND, TimeGrid, Trial
from .compiled import _run_compiled, compiled_digital, run_digital_trial_compiled
from .digital import DigitalSettings, digital_instability, draw_trial_noise, run_digital_trial
from .ideal import _run_python, _StageInputs
from .plant import FRICTION_WIDTH, PinocchioPlant, Plant, as_plant
from .setup import TrialSetup

__all__ = ["ENGINES", "run_trial", "simulate_trial"]


ENGINES = ("auto", "compiled", "python")
"""``auto``: the compiled kernel when it applies, else Python; ``compiled``/``python``: force one."""


def simulate_trial(
    robot: Robot,
    reference: object,
    surface: PredefinedTimeSurface,
    law: LearningLaw,
    x0: np.ndarray,
    u_memory: np.ndarray | None,
    grid: TimeGrid,
    *,
    disturbance: Callable[..., object] | None = None,
    divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
    trial_index: int = 1,
    engine: str = "auto",
    digital: DigitalSettings | None = None,
    plant: Plant | Robot | None = None,
) -> Trial:
    """Run one trial from x0 = (q(0), q̇(0)) with memory u_k (None: u_0 ≡ 0): :func:`run_trial` of a :class:`TrialSetup`.

    Args:
        engine: ``"auto"`` (compiled kernel when it applies), ``"compiled"`` or ``"python"``.
            Both compute the same trial; the Python one is the reference implementation
            and also serves laws without a generic form and state-dependent disturbances.
        digital: run the sampled-data (digital) mode instead of the ideal one: the
            :class:`~pdtilc_pin.controller.Controller` every ``digital.period`` (= ``grid.dt``),
            against ``plant`` (default: ``robot``, the controller's model); see :mod:`pdtilc_pin.sim.digital`.
        plant: a :class:`~pdtilc_pin.sim.plant.Plant` or a Robot (digital mode only).

    Raises:
        DivergenceError: the state turned non-finite or left ``divergence_bound``
            (the message gives the trial and the time).

    """
    if engine not in ENGINES:
        raise ParameterError(f"engine must be one of {ENGINES}, got {engine!r}")
    if plant is not None and plant.nv != robot.nv:
        raise ShapeError(f"the plant has {plant.nv} joints; the controller's model has {robot.nv}")
    setup = TrialSetup(
        robot,
        reference,
        surface,
        grid,
        disturbance=disturbance,
        digital=digital,
        plant=None if plant is None else as_plant(plant),
        engine=engine,
        divergence_bound=divergence_bound,
    )
    return run_trial(setup, law, x0, u_memory, trial_index=trial_index)


def run_trial(
    setup: TrialSetup, law: LearningLaw, x0: np.ndarray, u_memory: np.ndarray | None, *, trial_index: int = 1
) -> Trial:
    """One trial of ``setup`` under ``law`` from x0 = (q(0), q̇(0)) with memory u_k (None: u_0 ≡ 0)."""
    robot, reference, grid, engine = setup.robot, setup.reference, setup.grid, setup.engine
    disturbance, divergence_bound = setup.disturbance, setup.divergence_bound
    n = robot.nv
    if engine not in ENGINES:
        raise ParameterError(f"engine must be one of {ENGINES}, got {engine!r}")
    if law.n != n:
        raise ShapeError(f"the learning law is sized for {law.n} joints; robot {robot.name!r} has {n}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (2 * n,):
        raise ShapeError(f"initial state must have shape ({2 * n},) (q then v), got shape {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ParameterError(f"initial state must be finite, got {x0.tolist()}")
    steps = grid.steps
    surface = setup.surface.at_step(grid.dt)  # ε tied to the step where the surface leaves it open
    if u_memory is None:
        u_memory = np.zeros((steps + 1, n))
    if u_memory.shape != (steps + 1, n):
        raise ShapeError(f"u_memory must have shape ({steps + 1}, {n}), got {u_memory.shape}")
    if setup.digital is not None:
        return _run_digital(setup, surface, law, x0, u_memory, trial_index)

    half = grid.half_times
    qd, vd, ad = sample_reference(reference, half, n)
    u_half = np.empty((2 * steps + 1, n))
    u_half[0::2] = u_memory
    u_half[1::2] = 0.5 * (u_memory[:-1] + u_memory[1:])
    state_dist = disturbance is not None and depends_on_state(disturbance)
    d_half = (
        None
        if state_dist
        else (np.zeros((2 * steps + 1, n)) if disturbance is None else sample_disturbance(disturbance, half, n))
    )
    s0 = surface.initial_value(x0[:n] - qd[0], x0[n:] - vd[0])
    inputs = _StageInputs(half, qd, vd, ad, surface.decay(half), u_half, d_half, s0)

    lib, why_not = _compiled_engine(engine, robot, law, state_dist)
    if lib is not None and law.form() is not None:
        out = _run_compiled(lib, robot, surface, law, inputs, x0, grid, divergence_bound, trial_index)
    else:
        if engine == "compiled":
            raise ParameterError(f"engine='compiled' cannot run this trial: {why_not}")
        out = _run_python(
            robot, surface, law, inputs, x0, grid, disturbance if state_dist else None, divergence_bound, trial_index
        )
    rho = _rho_along(law, out.pop("mass", None), out.pop("mu", None))
    out.setdefault("s0", s0)
    return Trial(t=grid.times, rho=rho, x0=x0.copy(), **out)


def _run_digital(
    setup: TrialSetup,
    surface: PredefinedTimeSurface,
    law: LearningLaw,
    x0: np.ndarray,
    u_memory: np.ndarray,
    trial_index: int,
) -> Trial:
    """The digital mode: the controller every period against the plant (compiled for a Pinocchio plant)."""
    robot, grid, engine, bound, disturbance = (
        setup.robot,
        setup.grid,
        setup.engine,
        setup.divergence_bound,
        setup.disturbance,
    )
    digital = setup.digital
    assert digital is not None
    plant = setup.true_plant
    why = digital_instability(law, robot, x0[: robot.nv], digital.period, digital) if digital.check_stability else ""
    if why:
        raise DivergenceError(
            f"trial {trial_index} cannot run in digital mode (checked before the trial, at its initial state){why} "
            "(DigitalSettings(check_stability=False), or [controller] check_stability = false, simulates it anyway)",
            trial=trial_index,
            time=0.0,
        )
    ctrl = digital.controller(robot, setup.reference, surface, law, grid.duration)
    ctrl.memory = np.array(u_memory, dtype=float)
    noise = draw_trial_noise(digital, grid.steps + 1, robot.nv, trial_index)
    if engine != "python":
        if isinstance(plant, PinocchioPlant):
            lib = kernel.load_kernel()
            why_not = compiled_digital(lib, law, robot, plant.robot, friction=plant.has_friction)
        else:
            why_not = f"the compiled digital loop runs the Pinocchio plant only, not {type(plant).__name__}"
        if not why_not:
            assert isinstance(plant, PinocchioPlant)
            return run_digital_trial_compiled(
                lib,
                plant.robot,
                ctrl,
                x0,
                digital,
                noise,
                disturbance=disturbance,
                divergence_bound=bound,
                trial_index=trial_index,
                friction=(*plant.friction_arrays(), FRICTION_WIDTH) if plant.has_friction else None,
            )
        if engine == "compiled":
            raise ParameterError(f"engine='compiled' cannot run this digital trial: {why_not}")
    return run_digital_trial(
        plant,
        ctrl,
        x0,
        digital,
        noise,
        disturbance=disturbance,
        divergence_bound=bound,
        trial_index=trial_index,
    )


def _compiled_engine(engine: str, robot: Robot, law: LearningLaw, state_dist: bool) -> tuple[Any, str]:
    """(kernel module, "") when the compiled kernel can run this trial, else (None, reason)."""
    if engine == "python":
        return None, "engine='python' was asked for"
    if law.form() is None:
        reason = (
            f"the law {type(law).__qualname__} has no generic feedback form (it overrides feedback()); "
            "the kernel runs laws that implement form()"
        )
        if engine == "auto":
            _warn_python_law(type(law).__qualname__, reason)
        return None, reason
    if state_dist:
        return None, "the kernel takes time-only disturbances d(t), not d(t, q, v)"
    if not kernel.supports_model(robot.model):
        return None, "the model has a joint type the kernel does not know"
    lib = kernel.load_kernel()
    if lib is None:
        return None, kernel.kernel_status()
    return lib, ""


@functools.cache
def _warn_python_law(name: str, reason: str) -> None:
    warnings.warn(
        PdtilcWarning(f"{reason}: it runs on the numpy engine, about 25–40× slower than the compiled kernel"),
        stacklevel=4,
    )
