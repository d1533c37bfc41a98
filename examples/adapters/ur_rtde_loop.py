"""A Controller in ur_rtde's control loop: ``directTorque`` (torque interface) or ``servoJ`` (position).

    from rtde_control import RTDEControlInterface
    from rtde_receive import RTDEReceiveInterface
    run_trials(RTDEControlInterface("192.168.1.10"), RTDEReceiveInterface("192.168.1.10"), ctrl, trials=10)

Every period (ur_rtde's ``dt``, 1/500 s on a UR e-Series): ``t = rtde_c.initPeriod()``, read
``getActualQ()``/``getActualQd()``, send the command, ``rtde_c.waitPeriod(t)``. Between trials the arm
moves back to q_d(0) with ``moveJ``. With a position law, ``servoJ(q_cmd, 0, 0, Tc, lookahead, gain)``
hands q_cmd to UR's own servo, whose gain and lookahead the ILC learns through.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from pdtilc_pin.controller import Controller

SERVOJ_LOOKAHEAD = 0.03
"""servoJ lookahead time [s] (ur_rtde's range 0.03–0.2; the smallest: the least smoothing)."""
SERVOJ_GAIN = 300
"""servoJ proportional gain (ur_rtde's range 100–2000)."""


def run_trials(
    rtde_c: Any,
    rtde_r: Any,
    ctrl: Controller,
    trials: int,
    *,
    log: Callable[[str], None] = print,
) -> list[float]:
    """``trials`` learning trials; returns the worst joint's mean |e| after Ts per finished trial [rad]."""
    q0 = ctrl.reference.position(0.0)  # type: ignore[attr-defined]
    errors: list[float] = []
    for _ in range(trials):
        rtde_c.moveJ(list(map(float, q0)))
        ctrl.start_trial()
        for i in range(ctrl.samples):
            t_start = rtde_c.initPeriod()
            q = np.asarray(rtde_r.getActualQ(), dtype=float)
            v = np.asarray(rtde_r.getActualQd(), dtype=float)
            command = ctrl.step(i * ctrl.period, q, v).tolist()
            if ctrl.interface == "position":
                rtde_c.servoJ(command, 0.0, 0.0, ctrl.period, SERVOJ_LOOKAHEAD, SERVOJ_GAIN)
            else:
                rtde_c.directTorque(command, True)
            rtde_c.waitPeriod(t_start)
            if ctrl.holding:
                break
        if ctrl.interface == "position":
            rtde_c.servoStop()
        if ctrl.holding:
            log(f"trial aborted: {ctrl.holding}")
            return errors
        done = ctrl.end_trial()
        errors.append(float(np.abs(done.e[done.t >= ctrl.surface.Ts]).mean(axis=0).max()))
        log(f"trial {ctrl.trials}: mean |e| after Ts = {errors[-1]:.2e} rad, {ctrl.overruns} late steps")
    return errors
