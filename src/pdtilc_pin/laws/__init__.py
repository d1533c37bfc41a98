"""Learning laws: one module per law, one registry (name → class) read by config, CLI, reports, tests.

Shipped: ``paper`` (:class:`PDTypeILC`), ``paper_consistent`` (:class:`SignConsistentPDILC`),
``arimoto`` (:class:`ArimotoILC`), ``pd`` (:class:`PDFeedback`),
``computed_torque`` (:class:`ComputedTorque`), ``realisable``, ``arimoto_inverse``, ``ct_ilc``. A user's law joins the
registry with :func:`register_law`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from ..exceptions import ConfigError
from .arimoto import ArimotoILC
from .arimoto_inverse import ArimotoInverseILC
from .base import MODEL_USES, FeedbackForm, LawContext, LearningLaw, QFilter, Signals, gain_matrix
from .computed_torque import ComputedTorque
from .ct_ilc import ComputedTorqueILC
from .paper import PDTypeILC
from .paper_consistent import SignConsistentPDILC
from .pd import PDFeedback
from .realisable import RealisablePTILC

__all__ = [
    "LAWS",
    "MODEL_USES",
    "ArimotoILC",
    "ArimotoInverseILC",
    "ComputedTorque",
    "ComputedTorqueILC",
    "FeedbackForm",
    "LawContext",
    "LearningLaw",
    "PDFeedback",
    "PDTypeILC",
    "QFilter",
    "RealisablePTILC",
    "SignConsistentPDILC",
    "Signals",
    "gain_matrix",
    "get_law",
    "law_from_params",
    "register_law",
]

LAWS: dict[str, type[LearningLaw]] = {
    cls.name: cls
    for cls in (
        PDTypeILC,
        ArimotoILC,
        PDFeedback,
        ComputedTorque,
        RealisablePTILC,
        SignConsistentPDILC,
        ArimotoInverseILC,
        ComputedTorqueILC,
    )
}
"""The registry: ``[law] type`` → law class."""

L = TypeVar("L", bound=type[LearningLaw])


def register_law(cls: L) -> L:
    """Add a user's law class (with a unique ``name`` and a ``from_params``) to the registry."""
    if not (isinstance(cls, type) and issubclass(cls, LearningLaw)):
        raise TypeError(f"register_law takes a LearningLaw subclass, got {cls!r}")
    if not cls.name:
        raise ValueError(f"{cls.__qualname__} needs a class attribute `name` to be registered")
    if cls.name in LAWS and LAWS[cls.name] is not cls:
        raise ValueError(f"a law named {cls.name!r} is already registered ({LAWS[cls.name].__qualname__})")
    LAWS[cls.name] = cls
    return cls


def get_law(name: str, *, path: str = "law.type") -> type[LearningLaw]:
    """The registered class called ``name``; an unknown name's error lists the registry."""
    try:
        return LAWS[name]
    except (KeyError, TypeError):
        raise ConfigError(
            f"{path} = {name!r} is not a registered law; registered laws are: {', '.join(LAWS)}"
        ) from None


def law_from_params(name: str, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> LearningLaw:
    """Build the law ``name`` from its config table (parameters checked with key paths)."""
    return get_law(name, path=f"{path}.type").from_params(params, ctx, path=path)
