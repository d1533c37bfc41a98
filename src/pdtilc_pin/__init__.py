"""pdtilc_pin: predefined-time PD-type iterative learning control for URDF arms.

Data flows one way: robot → surface and learning law → trial → learning run →
metrics → reports, plots, Meshcat.
"""

from .arms import TwoLinkArm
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
from .robot import Robot, available_robots, load_robot

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "ConvergenceConditionWarning",
    "DivergenceError",
    "NoActuatedJointError",
    "ParameterError",
    "PdtilcError",
    "PdtilcWarning",
    "ResultFormatError",
    "Robot",
    "RobotFileNotFoundError",
    "RobotLoadError",
    "ShapeError",
    "TwoLinkArm",
    "URDFParseError",
    "UnknownJointError",
    "UnknownRobotError",
    "UnsupportedJointError",
    "available_robots",
    "load_robot",
]
