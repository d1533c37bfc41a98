"""Learning laws for the position interface: they command q_cmd [rad] to the robot's own joint servo.

:class:`ReferenceUpdateILC` learns a correction m_k(t) [rad] of the commanded reference; the servo
closes the loop (the controller adds no feedback of its own inside a trial)::

    q_cmd,k(t_i) = q_d(t_i) + m_k(t_i)
    S̃_k(t)       = ė_k(t) + φ̃(e_k(t)) − S0,k·e^(−α·t)                      [rad/s]
    m_(k+1)(t_i) = Q( m_k(t_i) − Γ·S̃_k(t_(i+δ)) )                           [rad]

with e = q − q_d measured, S0,k = ė_k(0) + φ̃(e_k(0)), Γ [s] the learning gain per joint, δ the phase
lead [samples] (the servo's lag; the last δ rows use the last sample), Q the zero-phase low-pass
Q-filter. S̃ is the predefined-time surface of the outer error with φ's slope capped at the
surface's φ'_ε(0) (the ε of the control period): φ̃(e) = sign(e)·min(φ(|e|), φ'_ε(0)·|e|). Driving
S̃ to 0 makes each joint's error follow ė = −φ̃(e): the predefined-time decay away from 0 (reached
before Ts for |e| where φ̃ = φ) and an exponential at rate φ'_ε(0) below, which keeps the update
linear near e = 0 (with φ's infinite slope at 0 the update chatters at |e| ≈ (Γ·c·a)^(1/λ)).

It is a P/D-type ILC on the position reference: Γ·φ'_ε(0) is the P gain per trial (on e) and Γ the D
gain (on ė). For a servo that tracks low frequencies (G(jω) → 1) it contracts where
|1 − Γ·(jω + φ'_ε(0))·G(jω)| < 1, and Q removes the band where it does not. Default Γ: 0.8/φ'_ε(0)
(a fifth of the error is left after a trial); measured on UR5 with a 500 Hz servo: benchmarks/position_evidence.json.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from ..exceptions import ParameterError, ShapeError
from ..surface import PredefinedTimeSurface
from ..trial import Trial
from .base import LearningLaw, QFilter, Signals

__all__ = ["POSITION_LAWS", "ReferenceUpdateILC"]

DEFAULT_P_GAIN = 0.8
"""Γ·φ'_ε(0): the part of the error the default gain removes per trial (0.5 and 1.0 measured too: slower; noisier)."""


class ReferenceUpdateILC(LearningLaw):
    """Reference-update P/D-type ILC on the predefined-time surface (module docstring), q_cmd [rad].

    Args:
        n: joints; surface: the predefined-time surface (the controller's).
        period: the control period Tc [s] (it fixes ε, hence φ'_ε(0)).
        gain: Γ [s], a number or n numbers (None: 0.8/φ'_ε(0)).
        lead: δ [samples] >= 0.
        q_filter: the Q-filter (default 5 Hz, order 2; None only via ``q_filter=False``).

    """

    name: ClassVar[str] = "reference_ilc"
    summary: ClassVar[str] = (
        "position interface: q_cmd = q_d + m_k, m ← Q(m − Γ·S̃(t + δ)) on the predefined-time surface"
    )
    interface: ClassVar[str] = "position"

    def __init__(
        self,
        n: int,
        surface: PredefinedTimeSurface,
        period: float,
        *,
        gain: object = None,
        lead: int = 1,
        q_filter: QFilter | bool | None = None,
    ) -> None:
        if q_filter is None or q_filter is True:
            q_filter = QFilter(5.0, 2)
        super().__init__(n, None if q_filter is False else q_filter)
        if not isinstance(surface, PredefinedTimeSurface):
            raise ParameterError(f"surface must be a PredefinedTimeSurface, got {type(surface).__name__}")
        if isinstance(lead, bool) or not isinstance(lead, int) or lead < 0:
            raise ParameterError(f"lead must be an integer >= 0 [samples], got {lead!r}")
        self.surface = surface.at_step(period)
        self.period = float(period)
        self.slope = float(self.surface.dphi(np.zeros(1))[0])  # φ'_ε(0) [1/s]
        if gain is None:
            gain = DEFAULT_P_GAIN / self.slope
        g = np.asarray(gain, dtype=float)
        if g.ndim == 0:
            g = np.full(n, float(g))
        if g.shape != (n,) or not (np.all(np.isfinite(g)) and np.all(g > 0)):
            raise ParameterError(f"gain Γ must be a number or {n} numbers > 0 [s], got {gain!r}")
        self.gain, self.lead = g, int(lead)

    def phi_capped(self, e: np.ndarray) -> np.ndarray:
        """φ̃(e) = sign(e)·min(φ(|e|), φ'_ε(0)·|e|) [rad/s]."""
        ae = np.abs(e)
        return np.sign(e) * np.minimum(self.surface.phi(ae), self.slope * ae)

    def surface_signal(self, trial: Trial) -> np.ndarray:
        """S̃_k at the trial's samples (samples × n) [rad/s]."""
        e, ed = trial.e, trial.edot
        s0 = ed[0] + self.phi_capped(e[0])
        decay = self.surface.decay(trial.t)[:, None]
        return ed + self.phi_capped(e) - s0 * decay

    def feedback(self, memory: np.ndarray, sig: Signals) -> np.ndarray:
        """q_cmd = q_d(t) + m_k(t) [rad]."""
        return sig.qd + memory

    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """m_k − Γ·S̃_k(t + δ) (then Q, by :meth:`next_memory`)."""
        if memory.shape != trial.e.shape:
            raise ShapeError(f"memory {memory.shape} and trial {trial.e.shape} differ in shape")
        s = self.surface_signal(trial)
        idx = np.minimum(np.arange(len(s)) + self.lead, len(s) - 1)
        return memory - self.gain * s[idx]

    def params(self) -> dict[str, object]:
        """Parameters for saved metadata."""
        return {"gain": self.gain.tolist(), "lead": self.lead, "period": self.period}

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: Any, *, path: str = "law") -> ReferenceUpdateILC:
        """Not built from a config table yet (the position laws have their own registry)."""
        raise ParameterError(f"{path}: the position laws are built in Python: ReferenceUpdateILC(n, surface, period)")


POSITION_LAWS: dict[str, type[LearningLaw]] = {"reference_ilc": ReferenceUpdateILC}
"""The position-interface laws (their q_cmd goes to a :class:`~pdtilc_pin.sim.servo.ServoPlant` or a robot's servo)."""
