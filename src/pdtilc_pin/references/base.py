"""The reference contract, its registry, and metadata that rebuilds a reference.

A reference is any object with ``position(t)``, ``velocity(t)`` and
``acceleration(t)`` returning joint vectors [rad, rad/s, rad/s²] (m, m/s, m/s² for a
prismatic joint) at a time t [s]. It may also offer ``sample(times) -> (qd, vd, ad)``
(each ``len(times) × n``) to be evaluated on a whole grid at once;
:func:`sample_reference` falls back to a loop.

A *registered* reference type (``[reference] type = "..."`` in a config) is a class with

- ``name: ClassVar[str]`` (the config's ``type``) and ``keys: ClassVar[tuple[str, ...]]``
  (its config keys);
- ``parse_params(table, path) -> dict``: checks the keys that need no robot, raising
  :class:`~pdtilc_pin.exceptions.ConfigError` with the key path (``reference.times``);
- ``from_params(params, *, robot, base_dir=None)``: the reference for a robot;
- ``to_dict()`` and ``from_dict(doc)``: plain JSON values and back, for run metadata.

:func:`register_reference` adds one (a user's class too).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..exceptions import ConfigError, ParameterError, ShapeError

__all__ = [
    "REFERENCES",
    "Reference",
    "describe_reference",
    "reference_class",
    "reference_config_keys",
    "reference_config_types",
    "reference_from_dict",
    "register_reference",
    "sample_reference",
]

REFERENCES: dict[str, type[Any]] = {}
"""Registered reference types: config ``type`` name → class."""

_CONTRACT = ("parse_params", "from_params", "to_dict", "from_dict", "position", "velocity", "acceleration")


@runtime_checkable
class Reference(Protocol):
    """What the simulator needs of a reference trajectory."""

    def position(self, t: float) -> np.ndarray:
        """q_d(t) [rad]."""
        ...

    def velocity(self, t: float) -> np.ndarray:
        """q̇_d(t) [rad/s]."""
        ...

    def acceleration(self, t: float) -> np.ndarray:
        """q̈_d(t) [rad/s²]."""
        ...


def register_reference(cls: type[Any]) -> type[Any]:
    """Add a reference type to :data:`REFERENCES` (usable as a class decorator).

    Raises:
        ParameterError: no ``name``/``keys`` class attribute, a missing method of the
            contract, or a name another class already holds.

    """
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        raise ParameterError(f"a reference type needs a class attribute name (an identifier), got {name!r}")
    keys = getattr(cls, "keys", None)
    if not isinstance(keys, tuple) or not all(isinstance(k, str) for k in keys):
        raise ParameterError(f"reference type {name!r} needs a class attribute keys (a tuple of str), got {keys!r}")
    missing = [m for m in _CONTRACT if not callable(getattr(cls, m, None))]
    if missing:
        raise ParameterError(
            f"reference type {name!r} lacks {', '.join(missing)}; the contract is {', '.join(_CONTRACT)}"
        )
    held = REFERENCES.get(name)
    if held is not None and held is not cls:
        raise ParameterError(f"reference type {name!r} is already registered by {held.__module__}.{held.__qualname__}")
    REFERENCES[name] = cls
    return cls


def reference_class(name: str) -> type[Any]:
    """The registered class of a reference type name."""
    try:
        return REFERENCES[name]
    except KeyError:
        raise ConfigError(f"unknown reference type {name!r}; known types are: {', '.join(REFERENCES)}") from None


def reference_config_types() -> tuple[str, ...]:
    """The registered types a config may name: those with config keys (``sampled`` has none)."""
    return tuple(name for name, cls in REFERENCES.items() if cls.keys)


def reference_config_keys() -> tuple[str, ...]:
    """Every key some registered type accepts, in registration order (for ``[reference]``)."""
    keys: dict[str, None] = {}
    for cls in REFERENCES.values():
        keys.update(dict.fromkeys(cls.keys))
    return tuple(keys)


def reference_from_dict(doc: Mapping[str, Any]) -> Any:
    """Rebuild a reference from :func:`describe_reference`'s dict (``{"type": name, ...}``)."""
    if not isinstance(doc, Mapping) or "type" not in doc:
        raise ParameterError(f"a reference description is a mapping with a 'type' key, got {doc!r}")
    cls = REFERENCES.get(str(doc["type"]))
    if cls is None:
        raise ParameterError(
            f"reference type {doc['type']!r} is not registered here; known types are: {', '.join(REFERENCES)}"
        )
    return cls.from_dict({k: v for k, v in doc.items() if k != "type"})


def describe_reference(reference: Any, times: np.ndarray) -> dict[str, Any] | None:
    """Metadata that rebuilds ``reference`` with :func:`reference_from_dict`.

    A registered type gives ``{"type": name, **to_dict()}``; any other object (a user's
    class) is stored as a ``sampled`` reference: its qualified name and q_d, q̇_d, q̈_d on
    ``times`` (the run's grid), which rebuild it exactly there.
    """
    if reference is None:
        return None
    cls = type(reference)
    if REFERENCES.get(str(getattr(cls, "name", ""))) is cls:
        return {"type": cls.name, **reference.to_dict()}
    sampled = REFERENCES["sampled"]  # registered by references/sampled.py, which imports this module

    times = np.asarray(times, dtype=float)
    first = np.atleast_1d(np.asarray(reference.position(0.0), dtype=float))
    qd, vd, ad = sample_reference(reference, times, len(first))
    # The dict SampledReference.to_dict() would give, without building the interpolant here.
    return {
        "type": sampled.name,
        "times": times.tolist(),
        "positions": qd.tolist(),
        "velocities": vd.tolist(),
        "accelerations": ad.tolist(),
        "ends": "free",
        "source": f"{cls.__module__}.{cls.__qualname__}",
        "joint_names": None,
    }


def sample_reference(reference: Any, times: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate any reference on ``times`` and check it gives n joints."""
    times = np.asarray(times, dtype=float)
    if hasattr(reference, "sample"):
        qd, vd, ad = (np.asarray(x, dtype=float) for x in reference.sample(times))
    else:
        for method in ("position", "velocity", "acceleration"):
            if not callable(getattr(reference, method, None)):
                raise ShapeError(
                    f"reference {reference!r} has no {method}(t) method; a reference needs "
                    "position(t), velocity(t) and acceleration(t)"
                )
        qd = np.array([reference.position(t) for t in times], dtype=float)
        vd = np.array([reference.velocity(t) for t in times], dtype=float)
        ad = np.array([reference.acceleration(t) for t in times], dtype=float)
    for name, arr in (("position", qd), ("velocity", vd), ("acceleration", ad)):
        if arr.shape != (len(times), n):
            raise ShapeError(
                f"reference {name} gives shape {arr.shape[1:] if arr.ndim > 1 else arr.shape} per sample; "
                f"the robot has {n} joints, so ({n},) is expected"
            )
        if not np.all(np.isfinite(arr)):
            raise ParameterError(f"reference {name} is not finite at t = {times[~np.isfinite(arr).all(1)][0]} s")
    return qd, vd, ad
