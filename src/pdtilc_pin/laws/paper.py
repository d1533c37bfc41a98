"""Learning laws, and Theorem 3's convergence check.

A learning law maps the memory ``u_k`` and the current trial's surface to the
input ``u_{k+1}``. A closed-loop law may depend on q̈ through Ṡ; it is written as
``u = u0 + K·q̈`` with ``K`` the law's :attr:`acceleration_gain`, so the simulator can
solve the algebraic loop ``(M − K)·q̈ = u0 + d − h`` exactly.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from .._validation import as_float_array
from ..exceptions import ParameterError, ShapeError

__all__ = ["LearningLaw", "PDTypeILC", "spectral_radius"]


def _gain_matrix(value: Any, name: str) -> np.ndarray:
    arr = as_float_array(value, f"gain {name}")
    if arr.ndim == 1:
        arr = np.diag(arr)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
        raise ShapeError(f"gain {name} must be a vector (diagonal) or a square n×n matrix, got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"gain {name} must be finite, got {arr.tolist()}")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12 * max(1.0, float(np.abs(arr).max()))):
        raise ParameterError(f"gain {name} must be symmetric, got {arr.tolist()}")
    eig = np.linalg.eigvalsh(arr)
    if eig.min() <= 0.0:
        raise ParameterError(
            f"gain {name} must be positive definite; its smallest eigenvalue is {eig.min():.6g} (gain {arr.tolist()})"
        )
    return arr


class LearningLaw(ABC):
    """Base class: ``u = affine_input(...) + acceleration_gain·q̈``."""

    @property
    @abstractmethod
    def n(self) -> int:
        """Number of joints the law is sized for."""

    @property
    @abstractmethod
    def acceleration_gain(self) -> np.ndarray:
        """K in u = u0 + K·q̈ [N·m·s²/rad] (zero for a law blind to q̈)."""

    @abstractmethod
    def affine_input(self, u_memory: np.ndarray, s: np.ndarray, sdot_rest: np.ndarray) -> np.ndarray:
        """u0 [N·m] from the memory u_k(t), S(t) and Ṡ(t) − q̈(t)."""

    def to_dict(self) -> dict[str, object]:
        """Parameters for saved metadata."""
        return {"type": type(self).__name__}


class PDTypeILC(LearningLaw):
    """Closed-loop PD-type law (paper eq. 20): u_{k+1} = u_k + H1·S_{k+1} + H2·Ṡ_{k+1}, u_0 ≡ 0.

    Args:
        H1: proportional gain [N·m·s/rad], a vector (diagonal) or a symmetric positive
            definite n×n matrix.
        H2: derivative gain [N·m·s²/rad], same form.

    """

    def __init__(self, H1: Any, H2: Any) -> None:
        self.H1 = _gain_matrix(H1, "H1")
        self.H2 = _gain_matrix(H2, "H2")
        if self.H1.shape != self.H2.shape:
            raise ShapeError(f"gains H1 {self.H1.shape} and H2 {self.H2.shape} must have the same shape")
        # H2^(1/2): ρ is computed from the symmetric H2^(1/2)·M⁻¹·H2^(1/2).
        w, v = np.linalg.eigh(self.H2)
        self._h2_sqrt = (v * np.sqrt(w)) @ v.T

    @classmethod
    def paper(cls) -> PDTypeILC:
        """Table 2: H1 = diag(1500, 800), H2 = diag(1500, 400)."""
        return cls(H1=[1500.0, 800.0], H2=[1500.0, 400.0])

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.H1.shape[0])

    @property
    def acceleration_gain(self) -> np.ndarray:
        """K = H2: the law feeds H2·q̈ back through Ṡ."""
        return self.H2

    def affine_input(self, u_memory: np.ndarray, s: np.ndarray, sdot_rest: np.ndarray) -> np.ndarray:
        """u0 = u_k + H1·S + H2·(Ṡ − q̈) [N·m]."""
        return u_memory + self.H1 @ s + self.H2 @ sdot_rest

    def rho(self, minv: np.ndarray) -> np.ndarray:
        """ρ((I − M⁻¹·H2)⁻¹) for one M⁻¹ (n×n) or a stack (N×n×n).

        M⁻¹·H2 is similar to the symmetric positive definite H2^(1/2)·M⁻¹·H2^(1/2),
        so its eigenvalues μ are real and positive and ρ = max 1/|1 − μ|.
        """
        return spectral_radius(minv, self._h2_sqrt)

    def to_dict(self) -> dict[str, object]:
        """Gains for saved metadata."""
        return {"type": "PDTypeILC", "H1": self.H1.tolist(), "H2": self.H2.tolist()}

    def __repr__(self) -> str:
        return f"PDTypeILC(H1={self.H1.tolist()}, H2={self.H2.tolist()})"


def spectral_radius(minv: np.ndarray, h2_sqrt: np.ndarray) -> np.ndarray:
    """max_i 1/|1 − μ_i| with μ the eigenvalues of h2_sqrt·M⁻¹·h2_sqrt (batched over leading axes)."""
    sym = h2_sqrt @ np.asarray(minv, dtype=float) @ h2_sqrt
    mu = np.linalg.eigvalsh(0.5 * (sym + np.swapaxes(sym, -1, -2)))
    with np.errstate(divide="ignore"):
        return np.max(1.0 / np.abs(1.0 - mu), axis=-1)
