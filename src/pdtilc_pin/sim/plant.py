"""The plant a trial runs on: the controller's Pinocchio model, or a changed copy of it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError
from ..robot import Robot

__all__ = ["plant_robot"]


def plant_robot(robot: Robot, *, payload: float = 0.0, mass_scale: float = 1.0) -> Robot:
    """A copy of ``robot`` whose links weigh ``mass_scale`` times more, with a point ``payload`` [kg].

    Every link's mass and rotational inertia scale by ``mass_scale`` (centres of mass unchanged);
    the payload is a point mass at the end-effector frame, added to the inertia of its joint.
    """
    if not (math.isfinite(payload) and payload >= 0):
        raise ParameterError(f"plant payload must be >= 0 [kg], got {payload!r}")
    if not (math.isfinite(mass_scale) and mass_scale > 0):
        raise ParameterError(f"plant mass_scale must be > 0, got {mass_scale!r}")
    if payload == 0.0 and mass_scale == 1.0:
        return robot
    model = robot.model.copy()
    for j in range(1, model.njoints):
        old = model.inertias[j]
        model.inertias[j] = pin.Inertia(old.mass * mass_scale, old.lever.copy(), old.inertia * mass_scale)
    if payload > 0.0:
        frame = model.frames[robot.frame_id(robot.end_effector_frame())]
        point = pin.Inertia(payload, frame.placement.translation.copy(), np.zeros((3, 3)))
        model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + point
    return dataclasses.replace(robot, model=model, data=model.createData(), name=f"{robot.name} (plant)")
