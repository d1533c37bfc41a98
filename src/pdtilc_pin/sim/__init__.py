"""Running one trial: the ideal and the digital mode, the plant, the engines.

- :mod:`~pdtilc_pin.sim.engines`: the engine registry ``ENGINES`` and :func:`simulate_trial`;
- :mod:`~pdtilc_pin.sim.ideal`: the ideal mode in numpy (the reference implementation);
- :mod:`~pdtilc_pin.sim.digital`: the digital mode (:class:`DigitalSettings`, the sampled-data loop);
- :mod:`~pdtilc_pin.sim.setup`: :class:`TrialSetup`, what a trial needs (robot, reference, surface,
  grid, disturbance, mode, plant, engine) and :class:`PlantSettings` (which plant);
- :mod:`~pdtilc_pin.sim.plant`: the :class:`Plant` protocol and the Pinocchio plant;
- :mod:`~pdtilc_pin.sim.servo`: the position interface's plant, the arm plus its joint servo
  (:class:`ServoPlant`, :class:`ServoSettings`);
- :mod:`~pdtilc_pin.sim.mujoco_plant`: the MuJoCo plant (optional extra ``mujoco``; imported on demand);
- :mod:`~pdtilc_pin.sim.compiled`: the adapters to the compiled kernel;
- :mod:`~pdtilc_pin.sim.errors`: the errors of a failed trial.
"""

from ..trial import DEFAULT_DIVERGENCE_BOUND, TimeGrid, Trial
from .compiled import compiled_digital, run_digital_trial_compiled
from .digital import (
    DEFAULT_SUBSTEPS,
    DigitalSettings,
    TrialNoise,
    digital_instability,
    draw_trial_noise,
    run_digital_trial,
    stage_disturbance,
)
from .engines import ENGINES, run_trial, simulate_trial
from .plant import PLANT_ENGINES, PinocchioPlant, Plant, as_plant, plant_robot
from .servo import ServoPlant, ServoSettings
from .setup import MODES, PlantSettings, TrialSetup, trial_step

__all__ = [
    "DEFAULT_DIVERGENCE_BOUND",
    "DEFAULT_SUBSTEPS",
    "ENGINES",
    "MODES",
    "PLANT_ENGINES",
    "PinocchioPlant",
    "Plant",
    "PlantSettings",
    "ServoPlant",
    "ServoSettings",
    "TrialSetup",
    "as_plant",
    "run_trial",
    "trial_step",
    "DigitalSettings",
    "TimeGrid",
    "Trial",
    "TrialNoise",
    "compiled_digital",
    "digital_instability",
    "draw_trial_noise",
    "plant_robot",
    "run_digital_trial",
    "run_digital_trial_compiled",
    "simulate_trial",
    "stage_disturbance",
]
