"""Computed torque plus the learning update of ``realisable`` (CT+ILC): the fair partner of a model-based law.

A law with the nominal inverse dynamics in its loop is computed torque plus a correction; what the
correction buys is measured against computed torque with the same correction::

    inside trial k:     u = m_k(t) + M̂(q)·(q̈_d − Kd·ė − Kp·e) + ĥ(q, q̇)
    between trials:     m_{k+1} = Q( (1 − γ)·m_k + γ·(u_k − RNEA_M̂(q_k, q̇_k, q̈_k)) )
                                = Q( m_k − γ·M̂(q_k)·(ë_k + Kd·ė_k + Kp·e_k) )      (u_k unsaturated)

(the update of :class:`~.realisable.RealisablePTILC`, :func:`~.realisable.model_residual`): the
memory learns what the model does not explain (disturbance, payload) along the last trial; with the
computed-torque loop this is the model-inverse learning gain M̂·(s² + Kd·s + Kp). Convergence:
ρ(I − γ·M̂·M⁻¹) < 1 (|1 − γ| on an exact model).

Tuning rule (default): Kp, Kd of ``computed_torque`` from the shared budget (:mod:`.budget`:
Kd = ω_b, Kp = (ω_b/2)²), γ = 1, Q-filter 5 Hz (as ``realisable``). ``gamma = 0`` is computed torque.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import ShapeError
from .base import FeedbackForm, LawContext
from .model_rate import ModelRateILC
from .realisable import model_residual

if TYPE_CHECKING:
    from ..trial import Trial

__all__ = ["ComputedTorqueILC"]


class ComputedTorqueILC(ModelRateILC):
    """u = m + M̂·(q̈_d − Kd·ė − Kp·e) + ĥ; m_{k+1} = Q((1 − γ)·m_k + γ·(u_k − RNEA_M̂(q_k, q̇_k, q̈_k))).

    Args:
        robot: the controller's model.
        Kp, Kd: acceleration-level gains [1/s², 1/s] (symmetric positive definite, or vectors).
        gamma: learning rate γ in [0, 2) (0: computed torque, no learning).
        q_filter: zero-phase Q-filter (default 5 Hz; None: none).

    Config (``[law] type = "ct_ilc"``): ``Kp``, ``Kd`` (or ``omega``/``zeta``; none: the budget),
    ``gamma`` (default 1), ``q_filter`` [Hz] (default 5), ``q_order``.

    """

    name = "ct_ilc"
    summary = "computed torque + the realisable law's learning update (CT+ILC, model in the loop)"
    scaled = False

    delay: int = 0
    """The loop's delay d [periods] the update aligns for (:func:`~.realisable.model_residual`)."""

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> ComputedTorqueILC:
        """As :meth:`ModelRateILC.from_params` (the gains of ``computed_torque``), aligned for the loop's delay."""
        law = super().from_params(params, ctx, path=path)
        law.delay = int(ctx.delay)
        return law

    def feedback_form(self) -> FeedbackForm:
        """The model term with Cp = −Kp, Cd = −Kd on top of the memory."""
        return FeedbackForm.build(self.n, model=True, Cp=-self.Kp, Cd=-self.Kd)

    @property
    def model_use(self) -> str:
        """``feedforward``: the nominal inverse dynamics in the loop."""
        return "feedforward"

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """(1 − γ)·m_k + γ·(u_k − RNEA_M̂(q_k, q̇_k, q̈_k)) (:func:`~.realisable.model_residual`)."""
        if memory.shape != trial.u.shape:
            raise ShapeError(f"memory {memory.shape} and trial {trial.u.shape} differ in shape")
        residual = model_residual(self.robot, trial, shift=self.delay)
        return (1.0 - self.gamma) * memory + self.gamma * residual
