"""The plant a digital trial runs on, behind one protocol: :class:`Plant`.

Over one control period Tc the plant receives the held torque τ (zero-order hold) plus the
disturbance d(t) and moves::

    M_p(q)·q̈ + h_p(q, q̇) + f_p(q̇) = τ + d(t)

The controller never sees M_p, h_p or f_p (its law uses its own model). Two plants:

- :class:`PinocchioPlant`: the robot's own Pinocchio model, or the copy :func:`plant_robot` makes
  (payload, mass scale), integrated by fixed-step RK4 with ``substeps`` steps per period and the
  articulated-body algorithm (f_p = 0);
- :class:`~pdtilc_pin.sim.mujoco_plant.MuJoCoPlant`: the same URDF (or a user's MJCF) in MuJoCo,
  stepped by MuJoCo's integrator with timestep Tc / substeps, with per-joint Coulomb friction,
  viscous damping and armature (the optional extra ``pip install "pdtilc_pin[mujoco]"``).

:class:`PlantSettings` (the config's ``[plant]`` table) says which, and :meth:`PlantSettings.build` builds it.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from ..exceptions import MissingDependencyError, ParameterError
from ..robot import Robot

__all__ = [
    "MUJOCO_INTEGRATORS",
    "PLANT_ENGINES",
    "PeriodStep",
    "PinocchioPlant",
    "Plant",
    "PlantSettings",
    "as_plant",
    "plant_robot",
]

PLANT_ENGINES = ("pinocchio", "mujoco")
"""The plants a digital trial can run on (``[plant] engine``)."""
MUJOCO_INTEGRATORS = ("RK4", "implicitfast", "implicit", "Euler")
"""MuJoCo's integrators, by the names of its XML ``<option integrator>``."""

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

    def start_trial(self, period: float, substeps: int) -> PeriodStep:
        """A fresh integrator for one trial (its own work data, so trials may run in parallel threads)."""
        ...


@dataclass(eq=False)
class PinocchioPlant:
    """A Pinocchio model as the plant: RK4 with ``substeps`` steps per period, q̈ from ABA (no friction)."""

    robot: Robot
    engine = "pinocchio"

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

    def start_trial(self, period: float, substeps: int) -> PeriodStep:
        """RK4 over the period: a_j = ABA(q, q̇, τ + d(t_j)) at the stages t, t + h/2, t + h/2, t + h."""
        model, data = self.robot.model, self.robot.model.createData()
        sub, h = substeps, period / substeps

        def advance(q: np.ndarray, v: np.ndarray, tau: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            for s in range(sub):
                k = 2 * s
                a1 = pin.aba(model, data, q, v, tau + d[k])
                v2 = v + 0.5 * h * a1
                a2 = pin.aba(model, data, q + 0.5 * h * v, v2, tau + d[k + 1])
                v3 = v + 0.5 * h * a2
                a3 = pin.aba(model, data, q + 0.5 * h * v2, v3, tau + d[k + 1])
                v4 = v + h * a3
                a4 = pin.aba(model, data, q + h * v3, v4, tau + d[k + 2])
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


def _per_joint(value: float | tuple[float, ...], n: int, what: str, unit: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ParameterError(f"plant {what} must be a number or {n} numbers (one per joint), got {value!r}")
    if not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
        raise ParameterError(f"plant {what} must be >= 0 [{unit}] per joint, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class PlantSettings:
    """Which plant a digital trial runs on, and how it differs from the controller's model ([plant]).

    Attributes:
        engine: ``"pinocchio"`` (the robot's model) or ``"mujoco"`` (needs the ``mujoco`` extra).
        payload: point mass at the end-effector frame [kg]; mass_scale: factor on every link's mass and
            rotational inertia.
        friction: Coulomb friction per joint [N·m] (MuJoCo's ``frictionloss``); damping: viscous
            damping per joint [N·m·s/rad]; armature: rotor inertia per joint [kg·m²] (MuJoCo only).
        model: a MuJoCo MJCF file to use instead of the URDF (joints matched to the URDF's by name).
        integrator: MuJoCo's integrator (:data:`MUJOCO_INTEGRATORS`); its timestep is Tc / substeps.

    """

    engine: str = "pinocchio"
    payload: float = 0.0
    mass_scale: float = 1.0
    friction: float | tuple[float, ...] = 0.0
    damping: float | tuple[float, ...] = 0.0
    armature: float | tuple[float, ...] = 0.0
    model: str | None = None
    integrator: str = "RK4"

    def __post_init__(self) -> None:
        if self.engine not in PLANT_ENGINES:
            raise ParameterError(f"plant engine must be one of {PLANT_ENGINES}, got {self.engine!r}")
        if self.integrator not in MUJOCO_INTEGRATORS:
            raise ParameterError(f"plant integrator must be one of {MUJOCO_INTEGRATORS}, got {self.integrator!r}")
        if self.engine == "pinocchio":
            extra = [k for k in ("friction", "damping", "armature") if np.any(np.asarray(getattr(self, k)) != 0)]
            if extra or self.model is not None:
                named = ", ".join(extra + (["model"] if self.model is not None else []))
                raise ParameterError(
                    f"plant {named} needs engine = 'mujoco' (the Pinocchio plant has no friction, damping, "
                    "armature or MJCF model)"
                )

    @property
    def changes_model(self) -> bool:
        """True when the plant differs from the controller's model (or is another engine)."""
        return self.engine != "pinocchio" or self.payload != 0.0 or self.mass_scale != 1.0

    def build(self, robot: Robot, *, base_dir: str | Path | None = None) -> Plant:
        """The plant for ``robot`` (the controller's model), built once per run."""
        if self.engine == "pinocchio":
            return PinocchioPlant(plant_robot(robot, payload=self.payload, mass_scale=self.mass_scale))
        if importlib.util.find_spec("mujoco") is None:
            raise MissingDependencyError(
                "plant engine 'mujoco' needs the mujoco package, which is not installed: "
                'pip install "pdtilc_pin[mujoco]" (or pip install mujoco)'
            )
        from .mujoco_plant import MuJoCoPlant

        n = robot.nv
        model = None
        if self.model is not None:
            model = Path(self.model)
            if base_dir is not None and not model.is_absolute():
                model = Path(base_dir) / model
        return MuJoCoPlant.from_robot(
            robot,
            mjcf=model,
            friction=_per_joint(self.friction, n, "friction", "N·m"),
            damping=_per_joint(self.damping, n, "damping", "N·m·s/rad"),
            armature=_per_joint(self.armature, n, "armature", "kg·m²"),
            payload=self.payload,
            mass_scale=self.mass_scale,
            integrator=self.integrator,
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready, for saved metadata."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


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
