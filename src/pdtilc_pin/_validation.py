"""Small input checks shared by every module (exact messages, no silent reshaping)."""

from __future__ import annotations

import numpy as np

from .exceptions import ParameterError, ShapeError

MAX_GAIN = 1.0e12
"""The largest magnitude of a gain entry (SI units: N·m/rad, N·m·s/rad, N·m·s²/rad, …).

What a float64 trial can carry: a trial's states stay within the divergence bound (1e4 rad,
rad/s; ``pdtilc_pin.trial.DEFAULT_DIVERGENCE_BOUND``), so each feedback term stays below
1e12 · 1e4 = 1e16 N·m per joint, the torque sums a trial and its metrics form (over up to 1e9
samples) below 1e25, far from float64's 1.8e308, and float64 still resolves such a torque to
ε · 1e16 ≈ 2 N·m. With H2 = 1e300 the torques print 300 digits, their sums overflow, and
Theorem 3's condition "holds" for no physical reason. For scale: the paper's gains are
1500 at most, and the gains derived for the shipped arms at most ≈ 2e3 (two_link, ur10).
"""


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


def check_gain_bound(arr: np.ndarray, name: str) -> np.ndarray:
    """Return ``arr`` when every entry lies within ±:data:`MAX_GAIN`, else raise :class:`ParameterError`."""
    worst = float(np.abs(arr).max(initial=0.0))
    if worst > MAX_GAIN:
        raise ParameterError(
            f"{name} has an entry of magnitude {worst:.6g}, beyond the bound {MAX_GAIN:g} (SI units) that a "
            "float64 trial's torques can carry; use gains of a physical size"
        )
    return arr


def as_measured_vector(x: object, n: int, name: str) -> np.ndarray:
    """A measured signal as a float vector of n entries (any shape holding n real numbers), else :class:`ShapeError`.

    Strings, booleans, None and objects are refused by name with the expected shape and dtype (numpy
    would raise a bare ``ValueError`` or read ``True`` as 1.0). Non-finite values pass: the caller
    decides what they mean (the controller reports a divergence).
    """
    expected = f"{n} real numbers (shape ({n},), float)"
    try:
        raw = np.asarray(x)
    except ValueError as err:  # ragged nested lists
        raise ShapeError(f"{name} must be {expected}, got {x!r}: {err}") from None
    if raw.dtype.kind not in "iuf":
        raise ShapeError(f"{name} must be {expected}, got {type(x).__name__} {x!r} (dtype {raw.dtype})")
    arr = raw.astype(float).reshape(-1)
    if arr.shape != (n,):
        raise ShapeError(f"{name} must be {expected}, got shape {raw.shape}")
    return arr
