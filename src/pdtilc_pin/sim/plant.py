"""The plant a digital trial runs on, behind one protocol: :class:`Plant`.

Over one control period Tc the plant receives the held torque τ (zero-order hold) plus the
disturbance d(t) and moves::

    M_p(q)·q̈ + h_p(q, q̇) + f_p(q̇) = τ + d(t)

The controller never sees M_p, h_p or f_p (its law uses its own model). Two plants:

- :class:`PinocchioPlant`: the robot's own Pinocchio model, or the copy :func:`plant_robot` makes
  (payload, mass scale), integrated by fixed-step RK4 with ``substeps`` steps per period and the
  articulated-body algorithm, with optional joint friction (viscous damping and Coulomb friction
  smoothed over :data:`FRICTION_WIDTH`)::

      f_p(q̇) = D·q̇ + F_c·tanh(q̇ / w)        D [N·m·s/rad], F_c [N·m] per joint, w = FRICTION_WIDTH [rad/s]

  (the compiled kernel's plant applies the same f_p at every RK4 stage, with the same w);
- :class:`~pdtilc_pin.sim.mujoco_plant.MuJoCoPlant`: the same URDF (or a user's MJCF) in MuJoCo,
  stepped by MuJoCo's integrator with timestep Tc / substeps, with per-joint Coulomb friction,
  viscous damping and armature (the optional extra ``pip install "pdtilc_pin[mujoco]"``).

:class:`~pdtilc_pin.sim.setup.PlantSettings` (the config's ``[plant]`` table) says which and builds it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError
from ..robot import Robot

__all__ = [
    "FRICTION_WIDTH",
    "MUJOCO_INTEGRATORS",
    "PLANT_ENGINES",
    "PeriodStep",
    "PinocchioPlant",
    "Plant",
    "as_plant",
    "plant_robot",
]

PLANT_ENGINES = ("pinocchio", "mujoco")
"""The plants a digital trial can run on (``[plant] engine``)."""
MUJOCO_INTEGRATORS = ("RK4", "implicitfast", "implicit", "Euler")
"""MuJoCo's integrators, by the names of its XML ``<option integrator>``."""

FRICTION_WIDTH = 0.05
"""w [rad/s] of the Pinocchio plant's smoothed Coulomb friction F_c·tanh(q̇/w): 96 % of F_c at |q̇| = 2w.

The one value both engines use (the numpy plant and the compiled kernel's, through kernel.py). Its
slope F_c/w at q̇ = 0 acts as a damping: w = 0.05 rad/s keeps h·F_c/(w·M_ii) inside RK4's stability
region for F_c ≤ 1 N·m, M_ii ≥ 0.01 kg·m² and h = Tc/substeps = 0.5 ms (h·λ = 1 < 2.78)."""

PeriodStep = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""``advance(q, q̇, τ, d) -> (q, q̇)`` one control period later; ``d``: d(t) at the 2·substeps + 1 RK4
stage times j·h/2 of the period, h = Tc / substeps (rows), τ held over the whole period."""


@runtime_checkable
class Plant(Protocol):
    """The true system of a digital trial: what moves when the controller's torque is applied."""

    @property
    def name(self) -> str:
        """A label for reports."""
        ...

    @property
    def nv(self) -> int:
        """Number of joints (in the controller's model's order)."""
        ...

    @property
    def total_mass(self) -> float:
        """Mass of the moving links [kg]."""
        ...

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """The plant's M(q) [kg·m²] in the controller's joint order (for ρ against the plant)."""
        ...

    def start_trial(self, period: float, substeps: int) -> PeriodStep:
        """A fresh integrator for one trial (its own work data, so trials may run in parallel threads)."""
        ...


@dataclass(eq=False)
class PinocchioPlant:
    """A Pinocchio model as the plant: RK4 with ``substeps`` steps per period, q̈ from ABA.

    Attributes:
        robot: the plant's model (the controller's, or :func:`plant_robot`'s copy).
        damping: viscous damping D per joint [N·m·s/rad] (None: none).
        friction: Coulomb friction F_c per joint [N·m], smoothed as F_c·tanh(q̇/w), w = :data:`FRICTION_WIDTH`
            (None: none). Neither is ever seen by the controller's model.

    """

    robot: Robot
    damping: np.ndarray | None = None
    friction: np.ndarray | None = None
    engine = "pinocchio"

    def __post_init__(self) -> None:
        n = self.robot.nv
        for key in ("damping", "friction"):
            value = getattr(self, key)
            if value is None:
                continue
            arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
            if not (np.all(np.isfinite(arr)) and np.all(arr >= 0.0)):
                raise ParameterError(f"plant {key} must be >= 0 per joint, got {arr.tolist()}")
            setattr(self, key, None if not np.any(arr) else arr)

    @property
    def has_friction(self) -> bool:
        """True when the plant has damping or Coulomb friction."""
        return self.damping is not None or self.friction is not None

    def friction_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(D, F_c) per joint, zeros where absent (what the compiled kernel's plant takes)."""
        n = self.robot.nv
        zero = np.zeros(n)
        return (zero if self.damping is None else self.damping, zero if self.friction is None else self.friction)

    def joint_friction(self, v: np.ndarray) -> np.ndarray:
        """f_p(q̇) = D·q̇ + F_c·tanh(q̇/w) [N·m], w = :data:`FRICTION_WIDTH`."""
        damping, friction = self.friction_arrays()
        return damping * v + friction * np.tanh(v / FRICTION_WIDTH)

    @property
    def name(self) -> str:
        """The robot's name."""
        return self.robot.name

    @property
    def nv(self) -> int:
        """Number of joints."""
        return self.robot.nv

    @property
    def total_mass(self) -> float:
        """Mass of the moving links [kg]."""
        return self.robot.total_mass

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) of the plant's model (CRBA) [kg·m²]."""
        return self.robot.mass_matrix(q)

    def start_trial(self, period: float, substeps: int) -> PeriodStep:
        """RK4 over the period: a_j = ABA(q, q̇, τ + d(t_j) − f_p(q̇_j)) at the stages t, t + h/2, t + h/2, t + h."""
        model, data = self.robot.model, self.robot.model.createData()
        sub, h = substeps, period / substeps
        if self.has_friction:
            return self._advance_with_friction(model, data, sub, h)

        def advance(q: np.ndarray, v: np.ndarray, tau: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            for s in range(sub):
                k = 2 * s
                a1 = pin.aba(model, data, q, v, tau + d[k], pin.Convention.WORLD)
                v2 = v + 0.5 * h * a1
                a2 = pin.aba(model, data, q + 0.5 * h * v, v2, tau + d[k + 1], pin.Convention.WORLD)
                v3 = v + 0.5 * h * a2
                a3 = pin.aba(model, data, q + 0.5 * h * v2, v3, tau + d[k + 1], pin.Convention.WORLD)
                v4 = v + h * a3
                a4 = pin.aba(model, data, q + h * v3, v4, tau + d[k + 2], pin.Convention.WORLD)
                q = q + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
                v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            return q, v

        return advance

    def _advance_with_friction(self, model: pin.Model, data: pin.Data, sub: int, h: float) -> PeriodStep:
        f = self.joint_friction

        def advance(q: np.ndarray, v: np.ndarray, tau: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            for s in range(sub):
                k = 2 * s
                a1 = pin.aba(model, data, q, v, tau + d[k] - f(v), pin.Convention.WORLD)
                v2 = v + 0.5 * h * a1
                a2 = pin.aba(model, data, q + 0.5 * h * v, v2, tau + d[k + 1] - f(v2), pin.Convention.WORLD)
                v3 = v + 0.5 * h * a2
                a3 = pin.aba(model, data, q + 0.5 * h * v2, v3, tau + d[k + 1] - f(v3), pin.Convention.WORLD)
                v4 = v + h * a3
                a4 = pin.aba(model, data, q + h * v3, v4, tau + d[k + 2] - f(v4), pin.Convention.WORLD)
                q = q + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
                v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            return q, v

        return advance


def as_plant(plant: Plant | Robot) -> Plant:
    """A :class:`Plant`: a :class:`~pdtilc_pin.robot.Robot` becomes a :class:`PinocchioPlant`."""
    if isinstance(plant, Robot):
        return PinocchioPlant(plant)
    if not isinstance(plant, Plant):
        raise ParameterError(f"a plant must be a Robot or a Plant (start_trial, nv, name), got {type(plant).__name__}")
    return plant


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
