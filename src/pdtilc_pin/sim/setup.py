"""What one trial needs besides the law and its memory: :class:`TrialSetup`.

The same setup drives :func:`~pdtilc_pin.sim.engines.run_trial` (one trial),
:func:`~pdtilc_pin.learning.run_ilc` (trials in sequence) and
:func:`~pdtilc_pin.batch.run_ilc_batch` (runs in parallel).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validation import as_real
from ..exceptions import MissingDependencyError, ParameterError, ShapeError
from ..robot import Robot
from ..surface import PredefinedTimeSurface
from ..trial import DEFAULT_DIVERGENCE_BOUND, TimeGrid
from .digital import DigitalSettings
from .plant import MUJOCO_INTEGRATORS, PLANT_ENGINES, PinocchioPlant, Plant, as_plant, plant_robot
from .servo import ServoPlant, ServoSettings

__all__ = ["MODES", "PlantSettings", "TrialSetup", "trial_step"]

MODES = ("ideal", "digital")
"""``ideal``: the exact algebraic loop at every RK4 stage; ``digital``: a sampled controller every period."""


def trial_step(dt: float, digital: DigitalSettings | None) -> float:
    """The step of a trial's grid [s]: the control period Tc in digital mode, else ``dt``.

    The one place where "which step applies" is decided (the run, the batch and the config use it).
    """
    return digital.period if digital is not None else dt  # unconverted: callers check it (as_real)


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
        friction: Coulomb friction per joint [N·m] (MuJoCo: its ``frictionloss``; Pinocchio: F_c·tanh(q̇/w),
            w = :data:`~pdtilc_pin.sim.plant.FRICTION_WIDTH`); damping: viscous damping per joint [N·m·s/rad]
            (both engines); armature: rotor inertia per joint [kg·m²] (MuJoCo only). A number or one per joint.
        model: a MuJoCo MJCF file to use instead of the URDF (joints matched to the URDF's by name).
        integrator: MuJoCo's integrator (:data:`MUJOCO_INTEGRATORS`); its timestep is Tc / substeps.
        servo: the robot's own joint servo (``[plant.servo]``, :class:`~pdtilc_pin.sim.servo.ServoSettings`):
            the plant then takes a commanded position q_cmd (the position interface) instead of a torque.

    """

    engine: str = "pinocchio"
    payload: float = 0.0
    mass_scale: float = 1.0
    friction: float | tuple[float, ...] = 0.0
    damping: float | tuple[float, ...] = 0.0
    armature: float | tuple[float, ...] = 0.0
    model: str | None = None
    integrator: str = "RK4"
    servo: ServoSettings | None = None

    def __post_init__(self) -> None:
        if self.engine not in PLANT_ENGINES:
            raise ParameterError(f"plant engine must be one of {PLANT_ENGINES}, got {self.engine!r}")
        if self.integrator not in MUJOCO_INTEGRATORS:
            raise ParameterError(f"plant integrator must be one of {MUJOCO_INTEGRATORS}, got {self.integrator!r}")
        if self.engine == "pinocchio":
            extra = [k for k in ("armature",) if np.any(np.asarray(getattr(self, k)) != 0)]
            if extra or self.model is not None:
                named = ", ".join(extra + (["model"] if self.model is not None else []))
                raise ParameterError(
                    f"plant {named} needs engine = 'mujoco' (the Pinocchio plant has no armature or MJCF model)"
                )

    @property
    def changes_model(self) -> bool:
        """True when the plant differs from the controller's model (or is another engine)."""
        return (
            self.engine != "pinocchio"
            or self.payload != 0.0
            or self.mass_scale != 1.0
            or self.servo is not None
            or bool(np.any(np.asarray(self.friction) != 0) or np.any(np.asarray(self.damping) != 0))
        )

    def build(self, robot: Robot, *, base_dir: str | Path | None = None) -> Plant:
        """The plant for ``robot`` (the controller's model), built once per run (with its servo, if any)."""
        arm = self._build_arm(robot, base_dir=base_dir)
        if self.servo is None:
            return arm
        gravity = (
            arm.robot
            if isinstance(arm, PinocchioPlant)
            else plant_robot(robot, payload=self.payload, mass_scale=self.mass_scale)
        )
        return ServoPlant(arm, self.servo, gravity_model=gravity)

    def _build_arm(self, robot: Robot, *, base_dir: str | Path | None = None) -> Plant:
        if self.engine == "pinocchio":
            n = robot.nv
            return PinocchioPlant(
                plant_robot(robot, payload=self.payload, mass_scale=self.mass_scale),
                damping=_per_joint(self.damping, n, "damping", "N·m·s/rad"),
                friction=_per_joint(self.friction, n, "friction", "N·m"),
            )
        try:
            from .mujoco_plant import MuJoCoPlant
        except ImportError as err:
            raise MissingDependencyError(
                f"plant engine 'mujoco' needs the mujoco package, which does not import ({err}): "
                'pip install "pdtilc_pin[mujoco]" (the extra), or pip install mujoco'
            ) from err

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
        out = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}
        out["servo"] = None if self.servo is None else self.servo.to_dict()
        return out


@dataclass(frozen=True)
class TrialSetup:
    """A trial's world: the robot (the controller's model), q_d, the surface, the grid, d(t), the mode and the engine.

    Attributes:
        robot: the controller's model; in ideal mode also the plant.
        reference: q_d(t); surface: the predefined-time surface; grid: the sample grid (the control grid
            in digital mode).
        disturbance: d(t) or d(t, q, q̇) [N·m] (time-only in digital mode), or None.
        digital: the digital mode's settings; None runs the ideal mode.
        plant: the digital mode's plant (None: the robot's own Pinocchio model).
        engine: one of :data:`~pdtilc_pin.sim.engines.ENGINES`.
        divergence_bound: |q| [rad], |q̇| [rad/s] beyond which a trial diverges.

    """

    robot: Robot
    reference: object
    surface: PredefinedTimeSurface
    grid: TimeGrid
    disturbance: Callable[..., object] | None = None
    digital: DigitalSettings | None = None
    plant: Plant | None = None
    engine: str = "auto"
    divergence_bound: float = DEFAULT_DIVERGENCE_BOUND

    def __post_init__(self) -> None:
        plant = None if self.plant is None else as_plant(self.plant)
        if isinstance(plant, PinocchioPlant) and plant.robot is self.robot and not plant.has_friction:
            plant = None  # the robot itself: the default
        object.__setattr__(self, "plant", plant)
        if plant is not None:
            if self.digital is None:
                raise ParameterError(
                    "a plant other than the model runs in digital mode only (pass digital=DigitalSettings())"
                )
            if plant.nv != self.robot.nv:
                raise ShapeError(f"the plant has {plant.nv} joints; the controller's model has {self.robot.nv}")
        if self.digital is not None and abs(self.grid.dt - self.digital.period) > 1e-12 * self.digital.period:
            raise ParameterError(
                f"digital mode runs on the control grid: dt = {self.grid.dt!r} s must equal the period"
            )

    @classmethod
    def build(
        cls,
        robot: Robot,
        reference: object,
        surface: PredefinedTimeSurface,
        *,
        duration: float,
        dt: float = 1e-3,
        disturbance: Callable[..., object] | None = None,
        digital: DigitalSettings | None = None,
        plant: Plant | Robot | None = None,
        engine: str = "auto",
        divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
    ) -> TrialSetup:
        """A setup on the grid of ``duration`` [s] with step :func:`trial_step` (``dt``, or Tc in digital mode)."""
        grid = TimeGrid(as_real(duration, "duration"), as_real(trial_step(dt, digital), "dt"))
        return cls(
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

    @property
    def mode(self) -> str:
        """``"ideal"`` or ``"digital"``."""
        return "ideal" if self.digital is None else "digital"

    @property
    def true_plant(self) -> Plant:
        """The plant the trial runs on (the robot's own model when none was given)."""
        return self.plant if self.plant is not None else PinocchioPlant(self.robot)
