"""pdtilc_pin: predefined-time PD-type iterative learning control for URDF arms.

Data flows one way: robot → surface and learning law → trial → learning run →
metrics → reports, plots, Meshcat.

Only the exceptions are imported eagerly; every other name is imported on first use (PEP 562),
so ``import pdtilc_pin`` and ``pdtilc --version`` stay fast (numpy, Pinocchio and yourdfpy load
when something needs them).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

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

if TYPE_CHECKING:
    from .arms import TwoLinkArm
    from .controller import Controller
    from .disturbance import PaperDisturbance, paper_disturbance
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

_LAZY: dict[str, str] = {
    "TwoLinkArm": ".arms",
    "Controller": ".controller",
    "PaperDisturbance": ".disturbance",
    "paper_disturbance": ".disturbance",
    "LAWS": ".laws",
    "ArimotoILC": ".laws",
    "ComputedTorque": ".laws",
    "LearningLaw": ".laws",
    "PDFeedback": ".laws",
    "PDTypeILC": ".laws",
    "QFilter": ".laws",
    "register_law": ".laws",
    "RealisablePTILC": ".laws.realisable",
    "paper_initial_states": ".learning",
    "run_ilc": ".learning",
    "TrialMetrics": ".metrics",
    "REFERENCES": ".references",
    "CsvReference": ".references",
    "MinJerkReference": ".references",
    "Reference": ".references",
    "SampledReference": ".references",
    "SinusoidReference": ".references",
    "WaypointReference": ".references",
    "check_reference_limits": ".references",
    "reference_from_dict": ".references",
    "register_reference": ".references",
    "ILCResult": ".results",
    "Robot": ".robot",
    "available_robots": ".robot",
    "load_robot": ".robot",
    "DigitalSettings": ".sim",
    "plant_robot": ".sim",
    "PredefinedTimeSurface": ".surface",
    "Trial": ".trial",
}
"""Public name → the module that defines it (imported on first access)."""


def __getattr__(name: str) -> Any:
    """A public name, or a submodule (``pdtilc_pin.laws``), imported on first access."""
    module = _LAZY.get(name)
    if module is not None:
        value = getattr(importlib.import_module(module, __name__), name)
        globals()[name] = value
        return value
    try:
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as err:
        if err.name != f"{__name__}.{name}":
            raise
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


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
