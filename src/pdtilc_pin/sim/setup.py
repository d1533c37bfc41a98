"""What one trial needs besides the law and its memory: :class:`TrialSetup`.

The same setup drives :func:`~pdtilc_pin.sim.engines.run_trial` (one trial),
:func:`~pdtilc_pin.learning.run_ilc` (trials in sequence) and
:func:`~pdtilc_pin.batch.run_ilc_batch` (runs in parallel).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .._validation import as_real
from ..exceptions import ParameterError, ShapeError
from ..robot import Robot
from ..surface import PredefinedTimeSurface
from ..trial import DEFAULT_DIVERGENCE_BOUND, TimeGrid
from .digital import DigitalSettings
from .plant import PinocchioPlant, Plant, as_plant

__all__ = ["MODES", "TrialSetup", "trial_step"]

MODES = ("ideal", "digital")
"""``ideal``: the exact algebraic loop at every RK4 stage; ``digital``: a sampled controller every period."""


def trial_step(dt: float, digital: DigitalSettings | None) -> float:
    """The step of a trial's grid [s]: the control period Tc in digital mode, else ``dt``.

    The one place where "which step applies" is decided (the run, the batch and the config use it).
    """
    return float(digital.period) if digital is not None else float(dt)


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
        if self.plant is not None:
            object.__setattr__(self, "plant", as_plant(self.plant))
            assert self.plant is not None
            if self.digital is None and not (isinstance(self.plant, PinocchioPlant) and self.plant.robot is self.robot):
                raise ParameterError(
                    "a plant other than the model runs in digital mode only (pass digital=DigitalSettings())"
                )
            if self.plant.nv != self.robot.nv:
                raise ShapeError(f"the plant has {self.plant.nv} joints; the controller's model has {self.robot.nv}")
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
