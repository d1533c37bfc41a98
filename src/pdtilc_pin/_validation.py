"""Small input checks shared by every module (exact messages, no silent reshaping)."""

from __future__ import annotations

import numpy as np

from .exceptions import ParameterError, ShapeError


def as_vector(x: object, n: int, name: str) -> np.ndarray:
    """Return ``x`` as a float vector of length ``n`` or raise :class:`ShapeError`."""
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise ShapeError(f"{name} must have shape ({n},), got shape {arr.shape}")
    return arr


def as_matrix(x: object, shape: tuple[int, int], name: str) -> np.ndarray:
    """Return ``x`` as a float matrix of ``shape`` or raise :class:`ShapeError`."""
    arr = np.asarray(x, dtype=float)
    if arr.shape != shape:
        raise ShapeError(f"{name} must have shape {shape}, got shape {arr.shape}")
    return arr


def as_real(x: object, name: str) -> float:
    """Return ``x`` as a float when it is a real number (not a string or a bool), else raise :class:`ParameterError`."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name} must be a number, got {type(x).__name__} {x!r}")
    return float(x)


def as_float_array(x: object, name: str) -> np.ndarray:
    """``x`` as a float array when every entry is a real number; strings and objects raise :class:`ParameterError`."""
    raw = np.asarray(x)
    if raw.dtype.kind not in "iuf":
        raise ParameterError(f"{name} must hold numbers only, got {x!r} (dtype {raw.dtype})")
    return raw.astype(float)
