"""The digital controller: a learning law as a robot's control loop runs it, one period at a time.

Every control period Tc the controller gets measured q, q̇ [rad, rad/s] and returns the torque
to hold until the next period (zero-order hold)::

    e = q − q_d(t_i),  ė = q̇ − q̇_d(t_i),  S0 = ė(0) + φ(e(0))        (at the first sample)
    S = ė + φ(e) − S0·e^(−α·t),  R = −q̈_d + φ'(e)·ė + α·S0·e^(−α·t)
    â = (q̇_i − q̇_(i−1)) / Tc                       (``acceleration = "difference"``)
        or â_i = â_(i−1) + β·((q̇_i − q̇_(i−1))/Tc − â_(i−1)),  β = 1 − e^(−2π·f_c·Tc)  ("filtered")
    u = sat(law.feedback(m_k(t_i), signals) + K·â)                     [N·m]

with sat the clip to ±``torque_limit``. The acceleration comes from measurements only, and a
model-based law's M̂, ĥ from the controller's own (nominal) robot model, never the plant's.
The stored torque is the applied, saturated one. :meth:`Controller.end_trial` runs the law's
update between trials and keeps the memory m_(k+1) on the control grid; :meth:`Controller.save`
and :meth:`Controller.restore` carry it over a restart of the user's program.

A user's loop (``read_state``, ``send_torque`` supplied by the robot's SDK)::

    ctrl = Controller(robot, reference, surface, law, period=1e-3, duration=10.0)
    for trial in range(30):
        ctrl.start_trial()
        for i in range(ctrl.samples):
            q, v = read_state()
            send_torque(ctrl.step(i * ctrl.period, q, v))
        ctrl.end_trial()
        ctrl.save("memory.npz")
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._validation import as_measured_vector, as_real
from .exceptions import DivergenceError, ParameterError, ResultFormatError, ShapeError
from .laws import LearningLaw, Signals
from .laws.base import TrialModel, eigenvalues_minv_times
from .references import sample_reference
from .robot import Robot
from .surface import PredefinedTimeSurface
from .trial import SIGNALS, TimeGrid, Trial

__all__ = ["ACCELERATION_ESTIMATES", "DEFAULT_CUTOFF_HZ", "Controller"]

ACCELERATION_ESTIMATES = ("difference", "filtered")
"""How the controller estimates q̈ from measured q̇: backward difference, or its first-order low-pass."""
DEFAULT_CUTOFF_HZ = 50.0
"""Default cutoff f_c [Hz] of the ``filtered`` acceleration estimate."""
SAVE_FORMAT = 1


class Controller:
    """A learning law run as a sampled-data controller (period Tc, zero-order hold).

    Args:
        robot: the controller's (nominal) model: M̂, ĥ for model-based laws, and ρ.
        reference: q_d(t) (any reference with ``sample``/``position``...).
        surface: the predefined-time surface.
        law: the learning law.
        period: control period Tc [s]; duration: trial length [s] (a whole number of periods).
        acceleration: ``"difference"`` or ``"filtered"`` (see the module docstring).
        cutoff: f_c [Hz] of the filtered estimate.
        torque_limit: |u| ≤ limit per joint [N·m] (a number or n numbers; None or inf: none).

    Attributes:
        memory: m_k on the control grid (samples × n) [N·m]; trials: trials learned so far.

    """

    def __init__(
        self,
        robot: Robot,
        reference: object,
        surface: PredefinedTimeSurface,
        law: LearningLaw,
        *,
        period: float,
        duration: float,
        acceleration: str = "difference",
        cutoff: float = DEFAULT_CUTOFF_HZ,
        torque_limit: object = None,
    ) -> None:
        n = robot.nv
        if law.n != n:
            raise ShapeError(f"the learning law is sized for {law.n} joints; robot {robot.name!r} has {n}")
        if acceleration not in ACCELERATION_ESTIMATES:
            raise ParameterError(f"acceleration must be one of {ACCELERATION_ESTIMATES}, got {acceleration!r}")
        if isinstance(cutoff, bool) or not isinstance(cutoff, (int, float)) or not (0 < cutoff < 0.5 / period):
            raise ParameterError(
                f"acceleration cutoff must be a number in (0, {0.5 / period:g}) Hz (below Nyquist), got {cutoff!r}"
            )
        # ε tied to the control period where the surface leaves it open, as in the simulated digital mode.
        surface = surface.at_step(period)
        self.robot, self.reference, self.surface, self.law = robot, reference, surface, law
        self.grid = TimeGrid(float(duration), float(period))
        self.acceleration, self.cutoff = acceleration, float(cutoff)
        self.torque_limit = _limit(torque_limit, n)
        self._beta = 1.0 - math.exp(-2.0 * math.pi * self.cutoff * self.period)
        t = self.grid.times
        self._qd, self._vd, self._ad = sample_reference(reference, t, n)
        self._decay = surface.decay(t)
        self._data = robot.model.createData()
        self._K = np.asarray(law.acceleration_gain, dtype=float)
        if law.needs_linearisation and law.trial_model is None:  # a real robot's loop: its model, digital
            qd, vd, _ = sample_reference(reference, self.grid.half_times, n)
            law.bind(TrialModel(robot, self.grid, qd, vd, "digital"))
        self.memory = np.zeros((self.samples, n))
        self.trials = 0
        self._log: dict[str, np.ndarray] | None = None
        self._i = 0

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.robot.nv

    @property
    def period(self) -> float:
        """Control period Tc [s]."""
        return self.grid.dt

    @property
    def samples(self) -> int:
        """Control instants per trial, t_i = i·Tc for i = 0..N (N + 1 of them)."""
        return self.grid.steps + 1

    # -- one trial ------------------------------------------------------------------
    def start_trial(self) -> None:
        """Begin a trial with the current memory m_k; the next :meth:`step` is at t = 0."""
        self._log = {name: np.zeros((self.samples, self.n)) for name in SIGNALS}
        self._log["mass"] = np.zeros((self.samples, self.n, self.n))
        self._i = 0
        self._s0 = np.zeros(self.n)
        self._v_prev = np.zeros(self.n)
        self._a = np.zeros(self.n)

    def step(self, t: float, q_measured: object, v_measured: object) -> np.ndarray:
        """The torque [N·m] to hold over [t, t + Tc) from the measured q [rad], q̇ [rad/s] at t = i·Tc.

        Raises:
            ShapeError: ``q_measured`` or ``v_measured`` is not n real numbers (a string, None, booleans,
                the wrong count); the message names the argument and the expected shape and dtype.
            ParameterError: no trial started, the trial is over, or ``t`` is not a number equal to i·Tc.
            DivergenceError: the torque turned non-finite.

        """
        if self._log is None:
            raise ParameterError("call start_trial() before step()")
        i = self._i
        if i >= self.samples:
            raise ParameterError(f"the trial has {self.samples} samples (t = 0..{self.grid.duration:g} s); it is over")
        if not abs(as_real(t, "t [s]") - i * self.period) <= 1e-6 * self.period:
            raise ParameterError(f"step {i} is at t = {i * self.period:.9g} s (i·Tc), got t = {t!r}")
        q = as_measured_vector(q_measured, self.n, "q_measured [rad]")
        v = as_measured_vector(v_measured, self.n, "v_measured [rad/s]")
        sf = self.surface
        e, ed = q - self._qd[i], v - self._vd[i]
        if i == 0:
            self._s0 = sf.initial_value(e, ed)
            a = np.zeros(self.n)
        else:
            raw = (v - self._v_prev) / self.period
            a = raw if self.acceleration == "difference" else self._a + self._beta * (raw - self._a)
        self._a, self._v_prev = a, v
        w = self._s0 * self._decay[i]
        s = ed + sf.phi(e) - w
        r = -self._ad[i] + sf.dphi(e) * ed + sf.alpha * w
        model, data = self.robot.model, self._data
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        h = np.array(pin.nonLinearEffects(model, data, q, v))
        sig = Signals(t, q, v, self._qd[i], self._vd[i], self._ad[i], e, ed, s, r, m, h)
        u = np.asarray(self.law.feedback(self.memory[i], sig), dtype=float) + self._K @ a
        if not np.all(np.isfinite(u)):
            raise DivergenceError(
                f"trial {self.trials + 1}: the controller's torque turned non-finite at t = {t:.6g} s",
                trial=self.trials + 1,
                time=float(t),
            )
        u = np.clip(u, -self.torque_limit, self.torque_limit)
        log = self._log
        for name, value in zip(("q", "v", "qdd", "u", "e", "edot", "s", "sdot"), (q, v, a, u, e, ed, s, r + a)):
            log[name][i] = value
        log["mass"][i] = m
        self._i = i + 1
        return u.copy()

    def abort_trial(self) -> None:
        """Drop the trial in progress (the memory is unchanged)."""
        self._log = None

    def finish_trial(self) -> Trial:
        """The trial as the controller saw it (measured signals, applied torque), without learning."""
        if self._log is None or self._i != self.samples:
            done = 0 if self._log is None else self._i
            raise ParameterError(f"the trial is not finished: {done} of {self.samples} steps were taken")
        log, self._log = self._log, None
        rho = _rho_along(self.law, log.pop("mass"))
        x0 = np.concatenate([log["q"][0], log["v"][0]])
        return Trial(t=self.grid.times, rho=rho, x0=x0, s0=self._s0.copy(), **log)

    def end_trial(self) -> Trial:
        """Finish the trial and learn: m_(k+1) = law.next_memory(m_k, trial). Returns the trial."""
        trial = self.finish_trial()
        self.memory = self.law.next_memory(self.memory, trial)
        self.trials += 1
        return trial

    # -- persistence ----------------------------------------------------------------
    def _signature(self) -> dict[str, object]:
        return {
            "robot": self.robot.name,
            "joints": self.robot.joint_names,
            "law": self.law.to_dict(),
            "period": self.period,
            "duration": self.grid.duration,
        }

    def save(self, path: str | Path) -> Path:
        """Write the memory and the trial count to ``path`` (.npz), with what they belong to."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = json.dumps({"format": SAVE_FORMAT, "trials": self.trials, **self._signature()})
        with path.open("wb") as fh:
            np.savez(fh, memory=self.memory, meta=np.array(meta))
        return path

    def restore(self, path: str | Path) -> None:
        """Load a memory saved by :meth:`save` by a controller with the same robot, law, Tc and duration."""
        path = Path(path)
        if not path.is_file():
            raise ResultFormatError(f"no saved controller at {str(path)!r}")
        with np.load(path) as npz:
            memory, meta = np.array(npz["memory"]), json.loads(str(npz["meta"]))
        if meta.get("format") != SAVE_FORMAT:
            raise ResultFormatError(f"{path} has format {meta.get('format')!r}; this version reads {SAVE_FORMAT}")
        for key, mine in self._signature().items():
            if json.loads(json.dumps(mine)) != meta.get(key):
                raise ParameterError(
                    f"cannot restore {path}: its {key} ({meta.get(key)!r}) differs from this controller's ({mine!r})"
                )
        if memory.shape != self.memory.shape:
            raise ShapeError(f"{path} holds a memory of shape {memory.shape}; expected {self.memory.shape}")
        self.memory, self.trials = memory, int(meta["trials"])


def _limit(value: object, n: int) -> np.ndarray:
    """Per-joint torque limit [N·m] (inf: none)."""
    if value is None:
        return np.full(n, np.inf)
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ShapeError(f"torque_limit must be a number or {n} numbers, got shape {arr.shape}")
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ParameterError(f"torque_limit must be > 0 [N·m] (inf: none), got {arr.tolist()}")
    return arr


def _rho_along(law: LearningLaw, mass: np.ndarray | None, mu: np.ndarray | None = None) -> np.ndarray:
    """The law's contraction factor (ρ((I − M⁻¹·H2)⁻¹) for the paper's) at each sample (NaN if none).

    From μ = eig(M⁻¹·R) computed by the kernel, or from the stacked M(q_i) of the numpy engine.
    """
    rows = len(mass) if mass is not None else len(mu) if mu is not None else 0
    R = law.rho_matrix()
    if R is None:
        return np.full(rows, np.nan)
    if mu is None or mu.shape[-1] != R.shape[0]:
        assert mass is not None  # the numpy engine returns the stacked M(q_i)
        mu = eigenvalues_minv_times(mass, R)
    return np.asarray(law.contraction(mu), dtype=float)
