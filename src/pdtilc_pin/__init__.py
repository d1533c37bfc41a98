"""pdtilc_pin: predefined-time PD-type iterative learning control for URDF arms.

Data flows one way: robot → surface and learning law → trial → learning run →
metrics → reports, plots, Meshcat.
"""

from .arms import TwoLinkArm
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
    SweepError,
    UnknownJointError,
    UnknownRobotError,
    UnsupportedJointError,
    URDFParseError,
)
from .laws import LearningLaw, PDTypeILC
from .learning import paper_initial_states, run_ilc
from .metrics import TrialMetrics
from .reference import Reference, SinusoidReference
from .results import ILCResult
from .robot import Robot, available_robots, load_robot
from .simulate import Trial
from .surface import PredefinedTimeSurface

__version__ = "0.1.0"

__all__ = [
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
    "SweepError",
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
