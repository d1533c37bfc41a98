"""pdtilc_pin: predefined-time PD-type iterative learning control for URDF arms.

Data flows one way: robot → surface and learning law → trial → learning run →
metrics → reports, plots, Meshcat.
"""

from .arms import TwoLinkArm
from .controller import Controller
from .disturbance import PaperDisturbance, paper_disturbance
from .exceptions import (
    ConfigError,
    ConvergenceConditionWarning,
    DivergenceError,
    NoActuatedJointError,
    ParameterError,
    PdtilcError,
    PdtilcWarning,
    ResultFormatError,
    RobotFileNotFoundError,
    RobotLoadError,
    ShapeError,
    UnknownJointError,
    UnknownRobotError,
    UnsupportedJointError,
    URDFParseError,
)
from .laws import LAWS, ArimotoILC, ComputedTorque, LearningLaw, PDFeedback, PDTypeILC, QFilter, register_law
from .laws.realisable import RealisablePTILC
from .learning import paper_initial_states, run_ilc
from .metrics import TrialMetrics
from .reference import Reference, SinusoidReference
from .results import ILCResult
from .robot import Robot, available_robots, load_robot
from .sampled import DigitalSettings, plant_robot
from .simulate import Trial
from .surface import PredefinedTimeSurface

__version__ = "0.1.0"

__all__ = [
    "Controller",
    "DigitalSettings",
    "plant_robot",
    "LAWS",
    "ArimotoILC",
    "ComputedTorque",
    "PDFeedback",
    "QFilter",
    "RealisablePTILC",
    "register_law",
    "ConfigError",
    "ConvergenceConditionWarning",
    "DivergenceError",
    "ILCResult",
    "LearningLaw",
    "NoActuatedJointError",
    "PDTypeILC",
    "PaperDisturbance",
    "ParameterError",
    "PdtilcError",
    "PdtilcWarning",
    "PredefinedTimeSurface",
    "Reference",
    "ResultFormatError",
    "Robot",
    "RobotFileNotFoundError",
    "RobotLoadError",
    "ShapeError",
    "SinusoidReference",
    "Trial",
    "TrialMetrics",
    "TwoLinkArm",
    "URDFParseError",
    "UnknownJointError",
    "UnknownRobotError",
    "UnsupportedJointError",
    "available_robots",
    "load_robot",
    "paper_disturbance",
    "paper_initial_states",
    "run_ilc",
]
