"""The compiled engine's adapters: a trial handed to the C++ kernel, its status turned into errors."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .. import kernel
from ..controller import Controller, _rho_along
from ..exceptions import ShapeError
from ..laws import FeedbackForm, LearningLaw
from ..laws.base import inverse_sqrt
from ..robot import Robot
from ..surface import PredefinedTimeSurface
from ..trial import TimeGrid, Trial
from .digital import DigitalSettings, TrialNoise, _diverged, stage_disturbance
from .errors import _divergence, status_error
from .ideal import _StageInputs


def _run_compiled(
    lib: Any,
    robot: Robot,
    surface: PredefinedTimeSurface,
    form: FeedbackForm,
    rho_matrix: np.ndarray | None,
    inputs: _StageInputs,
    x0: np.ndarray,
    grid: TimeGrid,
    bound: float,
    trial_index: int,
) -> dict[str, np.ndarray]:
    """The trial in the compiled kernel; μ = eig(M⁻¹·R) at each sample comes back as ``mu``."""
    assert inputs.disturbance is not None  # time-only: sampled up front (checked by _compiled_engine)
    status, fail_time, out = kernel.build_kernel(lib, robot.model).run_ideal(
        inputs.qd,
        inputs.vd,
        inputs.ad,
        inputs.decay,
        inputs.u_memory,
        inputs.disturbance,
        **form.matrices(),
        model_term=form.model,
        surface=(surface.c, surface.a, surface.b, surface.lam, surface.alpha, surface.eps),
        x0=x0,
        steps=grid.steps,
        dt=grid.dt,
        bound=bound,
        rho_root=None if rho_matrix is None else inverse_sqrt(rho_matrix),
    )
    if status != 0:
        i = int(round(fail_time / grid.dt))
        raise status_error(
            status, trial_index, fail_time, lambda: _divergence(trial_index, fail_time, out["q"][i], out["v"][i], bound)
        )
    return dict(out)


def compiled_digital(lib: Any, law: LearningLaw, robot: Robot, plant: Robot) -> str:
    """The empty string when the compiled kernel can run this digital trial, else why not."""
    if lib is None:
        return kernel.kernel_status()
    if not hasattr(lib.Kernel, "run_digital"):
        return "the compiled kernel predates the digital mode (rebuild it)"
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
) -> Trial:
    """:func:`run_digital_trial` in the compiled kernel: the same trial, the controller's step in C++."""
    n, steps, tc = plant.nv, controller.grid.steps, controller.period
    form = controller.law.form()
    assert form is not None
    x0 = np.ascontiguousarray(x0, dtype=float)
    if x0.shape != (2 * n,):
        raise ShapeError(f"initial state must have shape ({2 * n},) (q then v), got shape {x0.shape}")
    sf = controller.surface
    k = kernel.build_kernel(lib, controller.robot.model)
    arrays = kernel.model_arrays(plant.model)
    arrays.pop("njoints")
    k.set_plant(**arrays)
    status, fail_time, out = k.run_digital(
        controller._qd,
        controller._vd,
        controller._ad,
        controller._decay,
        np.ascontiguousarray(controller.memory, dtype=float),
        stage_disturbance(settings, noise, disturbance, steps, tc, n),
        noise.q,
        noise.v,
        **form.matrices(),
        model_term=form.model,
        surface=(sf.c, sf.a, sf.b, sf.lam, sf.alpha, sf.eps),
        x0=x0,
        steps=steps,
        dt=tc,
        substeps=settings.substeps,
        sensor_delay=settings.sensor_delay,
        actuator_delay=settings.actuator_delay,
        encoder_step=2.0 * math.pi / settings.encoder_counts if settings.encoder_counts else 0.0,
        filtered=controller.acceleration == "filtered",
        beta=controller._beta,
        limit=controller.torque_limit,
        bound=divergence_bound,
    )
    if record is not None:
        record.update(q=out["q_true"], v=out["v_true"], torque=out["torque"])
    if status != 0:
        i = int(round(fail_time / tc))
        raise status_error(
            status,
            trial_index,
            fail_time,
            lambda: _diverged(controller, trial_index, i, out["q_true"][i], out["v_true"][i], x0[:n], divergence_bound),
        )
    names = ("q", "v", "qdd", "u", "e", "edot", "s", "sdot")
    rho = _rho_along(controller.law, out["mass"])
    return Trial(t=controller.grid.times, rho=rho, x0=x0.copy(), s0=np.array(out["s0"]), **{m: out[m] for m in names})
