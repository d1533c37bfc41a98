"""Arimoto-type ILC with the textbook learning gain: the inverse of the nominal closed loop.

With the PD feedback of ``arimoto`` in the loop, trial k obeys (linearised, one configuration)
(M·s² + Kd·s + Kp)·e_k = m_k − m*, m* the torque that tracks q_d. The learning gain that inverts
this closed loop with the controller's model M̂ is the textbook choice::

    u_k(t)     = m_k(t) − Kp·e_k(t) − Kd·ė_k(t)                        (feedback inside trial k)
    m_{k+1}(t) = Q( m_k(t) − γ·[M̂(q_k)·ë_k(t) + Kd·ė_k(t) + Kp·e_k(t)] )  (update between trials)

with ë_k the central difference of the stored ė_k (non-causal: exact between trials). Against an
exact model m_{k+1} − m* = (1 − γ)·(m_k − m*) + O(nonlinearity), so γ = 1 learns in one trial where
the linearisation holds; with a plant M ≠ M̂ the factor is ρ(I − γ·M̂·M⁻¹) at every frequency.
The model enters the update only (``model_use = "update"``): the feedback is model-free.

Tuning rule (default): Kp, Kd from the shared budget (:mod:`.budget`, as ``arimoto`` and ``pd``),
γ = 1, Q-filter 5 Hz (as ``realisable``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import kernel
from ..exceptions import ShapeError
from .base import FeedbackForm
from .model_rate import ModelRateILC

if TYPE_CHECKING:
    from ..trial import Trial

__all__ = ["ArimotoInverseILC"]


class ArimotoInverseILC(ModelRateILC):
    """m_{k+1} = Q(m_k − γ·(M̂·ë_k + Kd·ė_k + Kp·e_k)) with PD feedback u = m − Kp·e − Kd·ė.

    Args:
        robot: the controller's model (M̂ in the update).
        Kp, Kd: PD feedback [N·m/rad], [N·m·s/rad] (symmetric positive definite, or vectors).
        gamma: learning rate γ in [0, 2) (0: learning off).
        q_filter: zero-phase Q-filter (default 5 Hz; None: none).

    Config (``[law] type = "arimoto_inverse"``): ``Kp``, ``Kd`` (or ``omega``/``zeta``; none: the budget),
    ``gamma`` (default 1), ``q_filter`` [Hz] (default 5), ``q_order``.

    """

    name = "arimoto_inverse"
    summary = "Arimoto ILC with the model-inverse learning gain M̂s² + Kd·s + Kp (PD feedback, model in the update)"

    def feedback_form(self) -> FeedbackForm:
        """Gp = −Kp, Gd = −Kd on top of the memory."""
        return FeedbackForm.build(self.n, Gp=-self.Kp, Gd=-self.Kd)

    @property
    def model_use(self) -> str:
        """``update``: M̂ in the learning gain only (``none`` when γ = 0)."""
        return "update" if self.gamma > 0.0 else "none"

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """m_k − γ·(M̂(q_k)·ë_k + Kd·ė_k + Kp·e_k), ë_k the central difference of the stored ė_k."""
        if memory.shape != trial.u.shape:
            raise ShapeError(f"memory {memory.shape} and trial {trial.u.shape} differ in shape")
        dt = float(trial.t[1] - trial.t[0])
        eddot = np.gradient(trial.edot, dt, axis=0)
        closed = trial.e @ self.Kp.T + trial.edot @ self.Kd.T
        closed += kernel.mass_times_rows(self.robot.model, trial.q, eddot)  # M̂(q_i)·ë_i, one kernel call
        return memory - self.gamma * closed
