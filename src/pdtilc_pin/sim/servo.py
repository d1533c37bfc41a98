"""The position interface's plant: the arm plus its inner joint servo, as a vendor controller runs it.

The controller commands a joint position q_cmd [rad], held over its period Tc. Inside, the servo
runs at its own rate f_s (period h_s = 1/f_s, Tc a whole multiple of h_s) and at every servo tick
t_j computes, from the joint's own (noise-free) encoder::

    τ_j = Kp·(q_cmd − q(t_j)) + Kd·(v_ff − q̇(t_j)) + ĝ_p(q(t_j))     [N·m], held over [t_j, t_j + h_s)
    v_ff = (q_cmd,i − q_cmd,(i−1)) / Tc   (velocity feedforward, 0 at the first period; or 0 when off)

clipped to ±``torque_limit``, with ĝ_p the plant's own gravity torque (``gravity = True``: vendors
compensate gravity with their model of their arm). The arm under τ_j is the wrapped
:class:`~pdtilc_pin.sim.plant.Plant` (Pinocchio or MuJoCo), integrated over each servo period.
The disturbance rows the caller gives for the control period (2·substeps + 1 stage times) are
interpolated linearly onto the inner plant's stage times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError, ShapeError
from ..robot import Robot
from .plant import PeriodStep, PinocchioPlant, Plant

__all__ = ["ServoPlant", "ServoSettings"]


def _gains(value: float | tuple[float, ...], n: int, what: str, unit: str, *, positive: bool) -> np.ndarray:
    if isinstance(value, (str, bool)):
        raise ParameterError(f"servo {what} must be a number or {n} numbers [{unit}], got {value!r}")
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ShapeError(f"servo {what} must be a number or {n} numbers (one per joint), got {value!r}")
    ok = np.all(np.isfinite(arr)) and (np.all(arr > 0) if positive else np.all(arr >= 0))
    if not ok:
        raise ParameterError(
            f"servo {what} must be {'> 0' if positive else '>= 0'} [{unit}] per joint, got {arr.tolist()}"
        )
    return arr


@dataclass(frozen=True)
class ServoSettings:
    """The inner joint servo of a position-controlled robot (the config's ``[plant] servo`` table).

    Attributes:
        kp: stiffness Kp per joint [N·m/rad]; kd: damping Kd per joint [N·m·s/rad].
        rate: servo rate f_s [Hz] (the control period must be a whole number of servo periods).
        velocity_feedforward: add Kd·v_ff, v_ff the commanded position's difference over Tc.
        gravity: add the plant's own gravity torque ĝ_p(q).
        torque_limit: |τ| bound per joint [N·m] (None: none).

    """

    kp: float | tuple[float, ...]
    kd: float | tuple[float, ...]
    rate: float = 500.0
    velocity_feedforward: bool = True
    gravity: bool = True
    torque_limit: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if (
            isinstance(self.rate, bool)
            or not isinstance(self.rate, (int, float))
            or not (math.isfinite(self.rate) and self.rate > 0)
        ):
            raise ParameterError(f"servo rate must be a number > 0 [Hz], got {self.rate!r}")
        for name in ("velocity_feedforward", "gravity"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"servo {name} must be true or false, got {getattr(self, name)!r}")

    @classmethod
    def critically_damped(
        cls, robot: Robot, q: object, bandwidth_hz: float, *, rate: float = 500.0, **kw: object
    ) -> ServoSettings:
        """Per-joint gains Kp = M_jj·ω², Kd = 2·M_jj·ω (ζ = 1, ω = 2π·bandwidth) from M(q)'s diagonal."""
        if not (isinstance(bandwidth_hz, (int, float)) and 0 < bandwidth_hz < rate / 10):
            raise ParameterError(f"servo bandwidth must be in (0, rate/10 = {rate / 10:g}) Hz, got {bandwidth_hz!r}")
        m = np.diag(robot.mass_matrix(np.asarray(q, dtype=float)))
        w = 2.0 * math.pi * bandwidth_hz
        return cls(kp=tuple(m * w * w), kd=tuple(2.0 * m * w), rate=rate, **kw)  # type: ignore[arg-type]

    def ticks(self, period: float) -> int:
        """Servo periods per control period: Tc·f_s, refused unless a whole number."""
        m = period * self.rate
        k = round(m)
        if k < 1 or abs(m - k) > 1e-9 * max(m, 1.0):
            raise ParameterError(
                f"the control period {period:g} s must be a whole number of servo periods 1/{self.rate:g} s "
                f"(Tc·rate = {m:g})"
            )
        return k

    def to_dict(self) -> dict[str, object]:
        """JSON-ready, for saved metadata."""
        out: dict[str, object] = {}
        for k, v in self.__dict__.items():
            out[k] = list(v) if isinstance(v, tuple) else v
        return out


@dataclass(eq=False)
class ServoPlant:
    """A :class:`~pdtilc_pin.sim.plant.Plant` that takes q_cmd [rad]: the arm and its servo (module docstring)."""

    arm: Plant
    servo: ServoSettings
    gravity_model: Robot | None = None
    """The model of ĝ_p (the arm's own for a Pinocchio arm; give it for another plant)."""
    interface = "position"

    def __post_init__(self) -> None:
        n = self.arm.nv
        self._kp = _gains(self.servo.kp, n, "kp", "N·m/rad", positive=True)
        self._kd = _gains(self.servo.kd, n, "kd", "N·m·s/rad", positive=False)
        self._limit = (
            np.full(n, np.inf)
            if self.servo.torque_limit is None
            else _gains(self.servo.torque_limit, n, "torque_limit", "N·m", positive=True)
        )
        if self.gravity_model is None and isinstance(self.arm, PinocchioPlant):
            self.gravity_model = self.arm.robot
        if self.servo.gravity and self.gravity_model is None:
            raise ParameterError(
                "servo gravity = true needs the arm's model for ĝ_p (gravity_model=...), or gravity = false"
            )

    @property
    def name(self) -> str:
        """The arm's name, with its servo."""
        return f"{self.arm.name} + servo {self.servo.rate:g} Hz"

    @property
    def nv(self) -> int:
        """Number of joints."""
        return self.arm.nv

    @property
    def total_mass(self) -> float:
        """Mass of the moving links [kg]."""
        return self.arm.total_mass

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """The arm's M(q) [kg·m²] (the servo adds no inertia)."""
        return self.arm.mass_matrix(q)

    def start_trial(self, period: float, substeps: int) -> PeriodStep:
        """``advance(q, q̇, q_cmd, d)`` over one control period, the servo ticking ``Tc·rate`` times."""
        ticks = self.servo.ticks(period)
        h = period / ticks
        inner = self.arm.start_trial(h, substeps)
        kp, kd, limit = self._kp, self._kd, self._limit
        ff, grav = self.servo.velocity_feedforward, self.servo.gravity
        model = self.gravity_model.model if self.gravity_model is not None else None
        data = model.createData() if model is not None else None
        outer = np.arange(2 * substeps + 1) * (0.5 * period / substeps)
        inner_t = np.arange(2 * substeps + 1) * (0.5 * h / substeps)
        state: dict[str, np.ndarray | None] = {"prev": None}

        def advance(q: np.ndarray, v: np.ndarray, q_cmd: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            prev = state["prev"]
            v_ff = (q_cmd - prev) / period if (ff and prev is not None) else np.zeros_like(q_cmd)
            state["prev"] = np.array(q_cmd, dtype=float)
            for j in range(ticks):
                tau = kp * (q_cmd - q) + kd * (v_ff - v)
                if grav:
                    tau = tau + np.asarray(pin.computeGeneralizedGravity(model, data, q))
                tau = np.clip(tau, -limit, limit)
                if ticks == 1:
                    dj = d
                else:
                    dj = np.column_stack([np.interp(j * h + inner_t, outer, d[:, c]) for c in range(d.shape[1])])
                q, v = inner(q, v, tau, dj)
            return q, v

        return advance
