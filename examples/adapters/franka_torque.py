"""A Controller in pylibfranka's torque control loop (1 kHz; libfranka stops the robot on a missed cycle).

    import pylibfranka
    robot = pylibfranka.Robot("172.16.0.2")
    run_trials(pylibfranka, robot, ctrl, trials=10, move_to_start=my_motion_to_q_d0)

Each trial: ``control = robot.start_torque_control()``; every cycle ``state, period = control.readOnce()``
then ``control.writeOnce(Torques(tau))``; the last command carries ``motion_finished = True``. libfranka
adds gravity itself, so the controller's torque goes out minus the model's gravity ĝ(q) (the
controller's law includes it). If the controller holds (watchdog), the hold torque goes out and the
trial ends.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin

from pdtilc_pin.controller import Controller


def run_trials(
    franka: Any,
    robot: Any,
    ctrl: Controller,
    trials: int,
    *,
    move_to_start: Callable[[], None],
    subtract_gravity: bool = True,
    log: Callable[[str], None] = print,
) -> list[float]:
    """``trials`` learning trials; returns the worst joint's mean |e| after Ts per finished trial [rad]."""
    data = ctrl.robot.model.createData()
    errors: list[float] = []
    for _ in range(trials):
        move_to_start()
        ctrl.start_trial()
        control = robot.start_torque_control()
        for i in range(ctrl.samples):
            state, _period = control.readOnce()
            q, v = np.asarray(state.q, dtype=float), np.asarray(state.dq, dtype=float)
            tau = ctrl.step(i * ctrl.period, q, v)
            if subtract_gravity:
                tau = tau - np.asarray(pin.computeGeneralizedGravity(ctrl.robot.model, data, q))
            out = franka.Torques(tau.tolist())
            out.motion_finished = i == ctrl.samples - 1 or bool(ctrl.holding)
            control.writeOnce(out)
            if ctrl.holding:
                break
        if ctrl.holding:
            log(f"trial aborted: {ctrl.holding}")
            return errors
        done = ctrl.end_trial()
        errors.append(float(np.abs(done.e[done.t >= ctrl.surface.Ts]).mean(axis=0).max()))
        log(f"trial {ctrl.trials}: mean |e| after Ts = {errors[-1]:.2e} rad, {ctrl.overruns} late steps")
    return errors
