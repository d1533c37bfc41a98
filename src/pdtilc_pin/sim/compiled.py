"""The compiled engine's adapters: a trial handed to the C++ kernel, its status turned into errors."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .. import kernel
from ..controller import Controller, _rho_along
from ..laws import LearningLaw
from ..robot import Robot
from ..surface import PredefinedTimeSurface
from ..trial import SIGNALS, TimeGrid, Trial
from .digital import DigitalSettings, TrialNoise, digital_instability, stage_disturbance
from .ideal import _StageInputs


def _run_compiled(
    lib: Any,
    robot: Robot,
    surface: PredefinedTimeSurface,
    law: LearningLaw,
    inputs: _StageInputs,
    x0: np.ndarray,
    grid: TimeGrid,
    bound: float,
    trial_index: int,
) -> dict[str, np.ndarray]:
    """The trial in the compiled kernel (:func:`pdtilc_pin.kernel.run_ideal`); μ at each sample comes back as ``mu``."""
    assert inputs.disturbance is not None  # time-only: sampled up front (checked by _compiled_engine)
    return kernel.run_ideal(
        lib,
        robot.model,
        law,
        surface,
        qd=inputs.qd,
        vd=inputs.vd,
        ad=inputs.ad,
        decay=inputs.decay,
        memory=inputs.u_memory,
        disturbance=inputs.disturbance,
        x0=x0,
        dt=grid.dt,
        bound=bound,
        trial_index=trial_index,
    ).arrays


def compiled_digital(lib: Any, law: LearningLaw, robot: Robot, plant: Robot, *, friction: bool = False) -> str:
    """The empty string when the compiled kernel can run this digital trial, else why not."""
    if lib is None:
        return kernel.kernel_status()
    if not hasattr(lib.Kernel, "run_digital"):
        return "the compiled kernel predates the digital mode (rebuild it)"
    if friction and not hasattr(lib.Kernel, "set_plant_friction"):
        return "the compiled kernel predates the plant's joint friction (rebuild it)"
    if law.form() is None:
        return f"the law {type(law).__qualname__} has no generic feedback form"
    if not (kernel.supports_model(robot.model) and kernel.supports_model(plant.model)):
        return "the model has a joint type the kernel does not know"
    return ""


def run_digital_trial_compiled(
    lib: Any,
    plant: Robot,
    controller: Controller,
    x0: np.ndarray,
    settings: DigitalSettings,
    noise: TrialNoise,
    *,
    disturbance: Callable[..., object] | None = None,
    divergence_bound: float = 1.0e4,
    trial_index: int = 1,
    record: dict[str, np.ndarray] | None = None,
    friction: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> Trial:
    """:func:`run_digital_trial` in the compiled kernel (:func:`pdtilc_pin.kernel.run_digital`): the same trial."""
    steps, n = controller.grid.steps, plant.nv
    out = kernel.run_digital(
        lib,
        controller,
        plant.model,
        settings,
        noise_q=noise.q,
        noise_v=noise.v,
        x0=x0,
        bound=divergence_bound,
        disturbance=stage_disturbance(settings, noise, disturbance, steps, controller.period, n),
        hint=lambda: digital_instability(controller.law, controller.robot, np.asarray(x0)[:n], controller.period),
        trial_index=trial_index,
        record=record,
        friction=friction,
    ).arrays
    rho = _rho_along(controller.law, None, out["mu"])
    arrays = {name: out[name] for name in (*SIGNALS, "s0")}
    return Trial(t=controller.grid.times, rho=rho, x0=np.array(x0, dtype=float), **arrays)
