"""A Controller driving a MuJoCo simulation the way a robot loop would: read qpos/qvel, write a torque.

    import mujoco
    model = mujoco.MjModel.from_xml_path("arm.xml")          # or sim.mujoco_plant.mujoco_model_from_urdf(robot)
    run_trials(mujoco, model, ctrl, trials=10, qpos=..., dof=...)

Every control period: read ``data.qpos[qpos]``, ``data.qvel[dof]``, set ``data.qfrc_applied[dof]`` to the
controller's torque, and ``mj_step`` Tc/timestep times (zero-order hold). Each trial starts at rest at q_d(0).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from pdtilc_pin.controller import Controller


def run_trials(
    mujoco: Any,
    model: Any,
    ctrl: Controller,
    trials: int,
    *,
    qpos: np.ndarray,
    dof: np.ndarray,
    log: Callable[[str], None] = print,
) -> list[float]:
    """``trials`` learning trials; returns the worst joint's mean |e| after Ts per finished trial [rad]."""
    substeps = round(ctrl.period / model.opt.timestep)
    if substeps < 1 or abs(substeps * model.opt.timestep - ctrl.period) > 1e-9 * ctrl.period:
        raise ValueError(f"the MuJoCo timestep {model.opt.timestep} s must divide the control period {ctrl.period} s")
    q0 = ctrl.reference.position(0.0)  # type: ignore[attr-defined]
    errors: list[float] = []
    for _ in range(trials):
        data = mujoco.MjData(model)
        data.qpos[qpos] = q0
        ctrl.start_trial()
        for i in range(ctrl.samples):
            tau = ctrl.step(i * ctrl.period, np.array(data.qpos[qpos]), np.array(data.qvel[dof]))
            data.qfrc_applied[dof] = tau
            for _ in range(substeps):
                mujoco.mj_step(model, data)
            if ctrl.holding:
                log(f"trial aborted: {ctrl.holding}")
                return errors
        done = ctrl.end_trial()
        errors.append(float(np.abs(done.e[done.t >= ctrl.surface.Ts]).mean(axis=0).max()))
        log(f"trial {ctrl.trials}: mean |e| after Ts = {errors[-1]:.2e} rad, {ctrl.overruns} late steps")
    return errors
