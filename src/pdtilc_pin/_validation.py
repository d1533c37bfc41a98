"""Small input checks shared by every module (exact messages, no silent reshaping)."""

from __future__ import annotations

import numpy as np

from .exceptions import ShapeError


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
