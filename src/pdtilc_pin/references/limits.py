"""Check a reference against the robot's joint limits before any trial runs.

On the given times t_i, with (q_d, q̇_d, q̈_d) sampled there:

- position: lower_j ≤ q_d,j ≤ upper_j [rad or m];
- velocity: |q̇_d,j| ≤ v_max,j [rad/s or m/s];
- torque: |τ_d,j| ≤ τ_max,j [N·m or N], τ_d = M(q_d)·q̈_d + C(q_d, q̇_d)·q̇_d + g(q_d), the
  inverse dynamics (Pinocchio's RNEA) of the reference, i.e. the torque that tracks it exactly.

A limit the URDF does not give is skipped: ±inf (continuous joints), lower = upper (the
"no limit" convention of some exporters), and a zero velocity or effort limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import kernel
from ..exceptions import ReferenceLimitError
from .base import sample_reference

__all__ = ["LimitMargins", "check_reference_limits"]

TOLERANCE = 1e-9  # relative slack on every limit


@dataclass(frozen=True)
class LimitMargins:
    """How close a reference comes to each limit: the max over time of |value| / limit, per joint (nan: no limit)."""

    position: np.ndarray
    velocity: np.ndarray
    torque: np.ndarray


def _unit(robot: Any, j: int, derivative: int) -> str:
    prismatic = list(robot.model.joints)[j + 1].shortname().startswith("JointModelP")
    return [("rad", "m"), ("rad/s", "m/s"), ("N·m", "N")][derivative][prismatic]


def check_reference_limits(robot: Any, reference: object, times: np.ndarray) -> LimitMargins:
    """Raise :class:`~pdtilc_pin.exceptions.ReferenceLimitError` at the first violation, else return the margins.

    Position limits are checked first, then velocity, then torque; within one kind the
    earliest time (then the first joint) is reported, with the value and the limit.
    """
    times = np.asarray(times, dtype=float)
    n = robot.nv
    qd, vd, ad = sample_reference(reference, times, n)
    lower, upper = robot.position_limits
    bounded = np.isfinite(lower) & np.isfinite(upper) & (upper > lower)
    slack = TOLERANCE * np.maximum(1.0, np.abs(np.where(bounded, upper - lower, 0.0)))
    low_bad = bounded & (qd < lower - slack)
    high_bad = bounded & (qd > upper + slack)
    _raise_first(robot, times, qd, low_bad | high_bad, np.where(qd < lower, lower, upper), "position", 0)

    vmax = robot.velocity_limits
    v_bad = np.isfinite(vmax) & (np.abs(vd) > vmax * (1 + TOLERANCE))
    _raise_first(robot, times, vd, v_bad, np.broadcast_to(vmax, vd.shape), "velocity", 1)

    # τ_d = RNEA(q_d, q̇_d, q̈_d) at every sample in one kernel call (Pinocchio row by row without the kernel)
    tau = kernel.inverse_dynamics_rows(robot.model, qd, vd, ad)
    tmax = robot.effort_limits
    t_bad = np.isfinite(tmax) & (np.abs(tau) > tmax * (1 + TOLERANCE))
    _raise_first(robot, times, tau, t_bad, np.broadcast_to(tmax, tau.shape), "torque", 2)

    lo, hi = np.where(bounded, lower, -1.0), np.where(bounded, upper, 1.0)
    half, mid = np.where(bounded, 0.5 * (hi - lo), np.nan), 0.5 * (hi + lo)
    with np.errstate(invalid="ignore", divide="ignore"):
        return LimitMargins(
            position=np.max(np.abs(qd - mid), axis=0) / half,
            velocity=np.where(np.isfinite(vmax), np.max(np.abs(vd), axis=0) / vmax, np.nan),
            torque=np.where(np.isfinite(tmax), np.max(np.abs(tau), axis=0) / tmax, np.nan),
        )


def _raise_first(
    robot: Any, times: np.ndarray, values: np.ndarray, bad: np.ndarray, limits: np.ndarray, kind: str, order: int
) -> None:
    if not bad.any():
        return
    i, j = np.argwhere(bad)[0]
    value, limit, unit = float(values[i, j]), float(limits[i, j]), _unit(robot, int(j), order)
    name = robot.joint_names[j]
    what = {"position": "position", "velocity": "velocity", "torque": "inverse-dynamics torque"}[kind]
    side = ("upper" if value > limit else "lower") if kind == "position" else ""
    bound = f"is beyond the {side} limit {limit:.6g} {unit}" if side else f"exceeds the limit ±{limit:.6g} {unit}"
    raise ReferenceLimitError(
        f"reference outside the {kind} limit of joint {name!r} at t = {times[i]:.4g} s: {what} {value:.6g} {unit} "
        f"{bound} (change the reference, or set [reference] check_limits = false to run anyway)",
        joint=name,
        time=float(times[i]),
        kind=kind,
        value=value,
        limit=limit,
    )
