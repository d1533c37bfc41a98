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
    DegenerateLimitsWarning,
    DisturbanceError,
    DivergenceError,
    FolderLockedError,
    KernelUnavailableError,
    LinearisationError,
    MemoryLimitError,
    MissingInertiaError,
    NoActuatedJointError,
    OutputFolderError,
    ParameterError,
    PdtilcError,
    PdtilcWarning,
    ReferenceLimitError,
    ResultFormatError,
    ResumeError,
    RobotFileNotFoundError,
    RobotLoadError,
    ShapeError,
    SweepError,
    UnknownJointError,
    UnknownRobotError,
    UnsupportedJointError,
    URDFParseError,
)
from .laws import LAWS, ArimotoILC, ComputedTorque, LearningLaw, PDFeedback, PDTypeILC, QFilter, register_law
from .laws.realisable import RealisablePTILC
from .learning import paper_initial_states, run_ilc
from .metrics import TrialMetrics
from .references import (
    REFERENCES,
    CsvReference,
    MinJerkReference,
    Reference,
    SampledReference,
    SinusoidReference,
    WaypointReference,
    check_reference_limits,
    reference_from_dict,
    register_reference,
)
from .results import ILCResult
from .robot import Robot, available_robots, load_robot
from .sim import DigitalSettings, plant_robot
from .surface import PredefinedTimeSurface
from .trial import Trial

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
    "REFERENCES",
    "ConfigError",
    "ConvergenceConditionWarning",
    "CsvReference",
    "DegenerateLimitsWarning",
    "DivergenceError",
    "KernelUnavailableError",
    "ILCResult",
    "LearningLaw",
    "MinJerkReference",
    "DisturbanceError",
    "FolderLockedError",
    "LinearisationError",
    "MemoryLimitError",
    "MissingInertiaError",
    "NoActuatedJointError",
    "OutputFolderError",
    "PDTypeILC",
    "PaperDisturbance",
    "ParameterError",
    "PdtilcError",
    "PdtilcWarning",
    "PredefinedTimeSurface",
    "Reference",
    "ReferenceLimitError",
    "ResultFormatError",
    "ResumeError",
    "Robot",
    "RobotFileNotFoundError",
    "RobotLoadError",
    "SampledReference",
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
    "WaypointReference",
    "available_robots",
    "check_reference_limits",
    "load_robot",
    "paper_disturbance",
    "paper_initial_states",
    "reference_from_dict",
    "register_reference",
    "run_ilc",
]
