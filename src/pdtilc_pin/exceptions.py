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


class KernelUnavailableError(PdtilcError, RuntimeError):
    """The compiled kernel is required (``PDTILC_REQUIRE_KERNEL``) but missing or broken."""


class SweepError(PdtilcError, RuntimeError):
    """A sweep folder that holds another sweep or is in use, or a Dask cluster that cannot run the sweep."""


class PdtilcWarning(UserWarning):
    """Root of pdtilc_pin's warnings."""


class ConvergenceConditionWarning(PdtilcWarning):
    """Theorem 3's condition ρ((I − M⁻¹·H2)⁻¹) < 1 failed somewhere along a trial."""


class ReferenceLimitError(PdtilcError, ValueError):
    """A reference trajectory that leaves a joint's position, velocity or effort limit.

    Attributes:
        joint: the joint's name; time: when [s]; kind: ``"position"``, ``"velocity"`` or
        ``"torque"``; value and limit: in the joint's units.

    """

    def __init__(self, message: str, *, joint: str, time: float, kind: str, value: float, limit: float) -> None:
        super().__init__(message)
        self.joint, self.time, self.kind, self.value, self.limit = joint, time, kind, value, limit


class DegenerateLimitsWarning(PdtilcWarning):
    """A URDF whose joint limits say nothing (lower = upper, or a zero velocity limit)."""


class MemoryLimitError(ParameterError, MemoryError):
    """A run whose arrays would need more memory than the limit (the message gives both numbers).

    Attributes:
        needed: estimated bytes; limit: the limit [bytes].

    """

    def __init__(self, message: str, *, needed: int, limit: int) -> None:
        super().__init__(message)
        self.needed = needed
        self.limit = limit


class DisturbanceError(PdtilcError, RuntimeError):
    """A disturbance d(t) that raised or returned non-finite torques.

    Attributes:
        trial: 1-based trial (0 when sampled outside a run); time: t [s] of the bad value;
        partial: the learning result of the trials finished before (or ``None``).

    """

    def __init__(self, message: str, *, trial: int = 0, time: float, partial: Any = None) -> None:
        super().__init__(message)
        self.trial = trial
        self.time = time
        self.partial = partial


class OutputFolderError(PdtilcError, OSError):
    """An output folder that cannot be created or written (or is a file)."""


class FolderLockedError(OutputFolderError):
    """An output folder locked by another run (the message names the holder).

    Attributes:
        holder: pid, host, command and start time of the holder, as recorded in its lock file.

    """

    def __init__(self, message: str, *, holder: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.holder = holder or {}


class ResumeError(PdtilcError, ValueError):
    """A checkpoint that cannot be resumed: missing, or from another configuration."""


class MissingInertiaError(RobotLoadError, ValueError):
    """A moving link without mass or inertia, so M(q) is singular (the message names the link)."""


class MissingDependencyError(PdtilcError, ImportError):
    """An optional extra that a setting needs is not installed (the message names the pip command)."""


class LinearisationError(PdtilcError, ArithmeticError):
    """The linearisation of a finished trial turned non-finite: names the trial and the sample.

    ``partial`` holds the finished trials when the learning loop raised it.
    """

    def __init__(self, message: str, *, sample: int, trial: int | None = None, partial: object = None) -> None:
        super().__init__(message)
        self.sample, self.trial, self.partial = sample, trial, partial
