"""The project's exceptions and warnings: one root, specific subclasses.

Every error raised on purpose by pdtilc_pin derives from :class:`PdtilcError`, and
also from the builtin it resembles (``ValueError``, ``FileNotFoundError``, ...), so
``except ValueError`` keeps working for callers who do not know this package.
"""

from __future__ import annotations

from typing import Any


class PdtilcError(Exception):
    """Root of every error pdtilc_pin raises on purpose."""


class RobotLoadError(PdtilcError):
    """A robot description could not be turned into a usable model."""


class RobotFileNotFoundError(RobotLoadError, FileNotFoundError):
    """A URDF path that does not exist."""


class URDFParseError(RobotLoadError, ValueError):
    """Malformed URDF XML, or a URDF Pinocchio/yourdfpy refuses."""


class UnknownRobotError(RobotLoadError, ValueError):
    """A robot name that is neither shipped nor in example-robot-data."""


class UnsupportedJointError(RobotLoadError, ValueError):
    """A floating base or a multi-DoF joint in the actuated set."""


class NoActuatedJointError(RobotLoadError, ValueError):
    """A model with no joint left to control."""


class UnknownJointError(RobotLoadError, ValueError):
    """A joint name (e.g. in ``locked_joints``) that the model does not have."""


class ShapeError(PdtilcError, ValueError):
    """An array argument of the wrong shape."""


class ParameterError(PdtilcError, ValueError):
    """A parameter out of its valid range (sign, interval, positive definiteness)."""


class ConfigError(PdtilcError, ValueError):
    """A configuration file with an unknown key, a wrong type or a bad value."""


class ResultFormatError(PdtilcError, ValueError):
    """A saved result folder that is missing files or does not match the format."""


class DivergenceError(PdtilcError, RuntimeError):
    """A trial whose state became non-finite or left the documented bound.

    Attributes:
        trial: 1-based index of the trial that diverged.
        time: simulation time [s] at which divergence was detected.
        partial: the learning result of the trials finished before (or ``None``).

    """

    def __init__(self, message: str, *, trial: int, time: float, partial: Any = None) -> None:
        super().__init__(message)
        self.trial = trial
        self.time = time
        self.partial = partial


class SweepError(PdtilcError, RuntimeError):
    """A sweep folder that holds another sweep or is in use, or a Dask cluster that cannot run the sweep."""


class PdtilcWarning(UserWarning):
    """Root of pdtilc_pin's warnings."""


class ConvergenceConditionWarning(PdtilcWarning):
    """Theorem 3's condition ρ((I − M⁻¹·H2)⁻¹) < 1 failed somewhere along a trial."""
