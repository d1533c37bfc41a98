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

import dataclasses
import hashlib
import io
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from . import kernel, storage
from ._validation import as_measured_vector, as_real
from .exceptions import DivergenceError, KernelUnavailableError, ParameterError, ResultFormatError, ShapeError
from .laws import LAWS, LearningLaw, Signals
from .laws.base import TrialModel, eigenvalues_minv_times
from .laws.position import POSITION_LAWS, ReferenceUpdateILC
from .references import sample_reference
from .robot import Robot
from .surface import PredefinedTimeSurface
from .trial import SIGNALS, TimeGrid, Trial

__all__ = [
    "ACCELERATION_ESTIMATES",
    "DEFAULT_CUTOFF_HZ",
    "DEFAULT_HOLD_DAMPING",
    "ENGINES",
    "INTERFACES",
    "Controller",
    "compiled_step_laws",
]

ACCELERATION_ESTIMATES = ("difference", "filtered")
"""How the controller estimates q̈ from measured q̇: backward difference, or its first-order low-pass."""
DEFAULT_CUTOFF_HZ = 50.0
"""Default cutoff f_c [Hz] of the ``filtered`` acceleration estimate."""
SAVE_FORMAT = 2
INTERFACES = ("torque", "position")
"""What a controller commands: a joint torque [N·m], or a joint position q_cmd [rad] to the robot's own servo."""
DEFAULT_HOLD_DAMPING = 5.0
"""Default joint damping D [N·m·s/rad] of the hold torque u = ĝ(q) − D·q̇ after an aborted trial."""
ENGINES = ("auto", "compiled", "python")
"""Who computes :meth:`Controller.step`: the C++ kernel, Python, or the kernel where it can (``auto``)."""


class Controller:
    """A learning law run as a sampled-data controller (period Tc, zero-order hold).

    Args:
        robot: the controller's (nominal) model: M̂, ĥ for model-based laws, ĝ for the hold, and ρ.
        reference: q_d(t) (any reference with ``sample``/``position``...).
        surface: the predefined-time surface.
        law: the learning law.
        period: control period Tc [s]; duration: trial length [s] (a whole number of periods).
        acceleration: ``"difference"`` or ``"filtered"`` (see the module docstring).
        cutoff: f_c [Hz] of the filtered estimate.
        interface: what :meth:`step` returns, ``"torque"`` [N·m] or ``"position"`` (q_cmd [rad] for the
            robot's own joint servo); None: the law's (``law.interface``, ``"torque"`` when it has none).
            A law of one interface on a controller of the other is refused.
        torque_limit: |u| ≤ limit per joint [N·m] (a number or n numbers; None or inf: none).
        torque_rate_limit: |u_i − u_(i−1)| ≤ limit·Tc per joint [N·m/s] (None or inf: none).
        deadline: a step whose own computation (entry to return, by ``clock``) takes longer than this
            [s] is an overrun; None: Tc.
        max_overruns: past this many overruns in one trial the trial is aborted and the robot held
            (None: overruns are only counted, in :attr:`overruns` and :attr:`step_times`).
        hold_damping: D [N·m·s/rad] (a number or n numbers) of the hold torque.
        clock: the monotonic clock [s] of the watchdog (a test may pass a fake one).
        engine: ``"compiled"`` (the step in the C++ kernel: the same computation, no allocation but the
            returned array, the GIL released; the law must be one :func:`compiled_step_laws` lists),
            ``"python"``, or ``"auto"`` (compiled when the kernel is loaded and runs the law, else
            Python). With the default clock the compiled step times itself (CLOCK_MONOTONIC, the
            clock of time.perf_counter); with another ``clock`` the watchdog reads that one in Python.

    Attributes:
        memory: m_k on the control grid (samples × n) [N·m, or rad for a position law];
        trials: trials learned so far; overruns: steps of the current trial past their deadline;
        step_times: the current trial's step durations [s] (NaN for steps not taken);
        holding: why the controller is holding (empty while it is not).

    After :meth:`abort_trial` (or the watchdog's abort) :meth:`step` returns the *hold* command
    until the next :meth:`start_trial`: on the torque interface u = sat(ĝ(q) − D·q̇) — the nominal
    gravity torque, joint damping, no learned feedforward and no feedback on the reference —
    through the same torque and rate limits (it ramps from the last torque at the rate limit);
    on the position interface q_cmd = q measured at the first held step (the servo holds it).
    The memory and the trial count stay as they were before the trial.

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
        interface: str | None = None,
        torque_limit: object = None,
        torque_rate_limit: object = None,
        deadline: float | None = None,
        max_overruns: int | None = None,
        hold_damping: object = DEFAULT_HOLD_DAMPING,
        clock: Callable[[], float] = time.perf_counter,
        engine: str = "auto",
    ) -> None:
        n = robot.nv
        if engine not in ENGINES:
            raise ParameterError(f"engine must be one of {ENGINES}, got {engine!r}")
        if law.n != n:
            raise ShapeError(f"the learning law is sized for {law.n} joints; robot {robot.name!r} has {n}")
        if acceleration not in ACCELERATION_ESTIMATES:
            raise ParameterError(f"acceleration must be one of {ACCELERATION_ESTIMATES}, got {acceleration!r}")
        if isinstance(cutoff, bool) or not isinstance(cutoff, (int, float)) or not (0 < cutoff < 0.5 / period):
            raise ParameterError(
                f"acceleration cutoff must be a number in (0, {0.5 / period:g}) Hz (below Nyquist), got {cutoff!r}"
            )
        self.interface = _interface(law, interface)
        # ε tied to the control period where the surface leaves it open, as in the simulated digital mode.
        surface = surface.at_step(period)
        self.robot, self.reference, self.surface, self.law = robot, reference, surface, law
        self.grid = TimeGrid(float(duration), float(period))
        self.acceleration, self.cutoff = acceleration, float(cutoff)
        self.torque_limit = _limit(torque_limit, n, "torque_limit", "N·m")
        self.torque_rate_limit = _limit(torque_rate_limit, n, "torque_rate_limit", "N·m/s")
        if self.interface == "position" and (
            np.any(np.isfinite(self.torque_limit)) or np.any(np.isfinite(self.torque_rate_limit))
        ):
            raise ParameterError(
                "torque_limit and torque_rate_limit apply to the torque interface; on the position interface "
                "the robot's own servo limits its torque (give none here)"
            )
        self.hold_damping = _limit(hold_damping, n, "hold_damping", "N·m·s/rad", zero_ok=True)
        self.deadline = self.period if deadline is None else _positive(deadline, "deadline [s]")
        if max_overruns is not None and (
            isinstance(max_overruns, bool) or not isinstance(max_overruns, int) or max_overruns < 0
        ):
            raise ParameterError(f"max_overruns must be an integer >= 0 or None (count only), got {max_overruns!r}")
        self.max_overruns, self.clock = max_overruns, clock
        self._beta = 1.0 - math.exp(-2.0 * math.pi * self.cutoff * self.period)
        t = self.grid.times
        self._qd, self._vd, self._ad = sample_reference(reference, t, n)
        self._decay = surface.decay(t)
        self._data = robot.model.createData()
        self._K = np.asarray(law.acceleration_gain, dtype=float)
        if self.interface == "position":
            self._K = np.zeros((n, n))  # q_cmd is a position: no q̈ feedback term added to it
        if law.needs_linearisation and law.trial_model is None:  # a real robot's loop: its model, digital
            qd, vd, _ = sample_reference(reference, self.grid.half_times, n)
            law.bind(TrialModel(robot, self.grid, qd, vd, "digital", surface=surface))
        self.memory = np.zeros((self.samples, n))
        self.trials = 0
        self._log: dict[str, np.ndarray] | None = None
        self._i = 0
        self.overruns = 0
        self.step_times = np.full(self.samples, np.nan)
        self.holding = ""
        self._u_prev: np.ndarray | None = None
        self._q_hold: np.ndarray | None = None
        self._s0 = np.zeros(n)
        self._lib: Any = None
        self._stepper = self._compiled_step(engine)
        self.engine = "python" if self._stepper is None else "compiled"
        self._native_clock = clock is time.perf_counter
        if getattr(law, "q_filter", None) is not None:
            import scipy.signal  # noqa: F401  # imported here, not in the first end_trial (0.4 s measured)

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
    def start_trial(self, previous_command: object = None) -> None:
        """Begin a trial with the current memory m_k; the next :meth:`step` is at t = 0.

        ``previous_command``: the torque the robot holds now [N·m] (the rate limit applies from it at
        t = 0); None: the first step is not rate limited.
        """
        # Everything that can be refused is checked before any state changes (a refused start keeps the trial).
        u_prev = None if previous_command is None else as_measured_vector(previous_command, self.n, "previous_command")
        memory = np.ascontiguousarray(self.memory, dtype=float)
        if memory.shape != (self.samples, self.n):
            raise ShapeError(f"memory must have shape {(self.samples, self.n)} (samples × joints), got {memory.shape}")
        self._log = {name: np.zeros((self.samples, self.n)) for name in SIGNALS}
        if self._stepper is None:  # the Python step logs M̂(q_i) (μ from them without the kernel)
            self._log["mass"] = np.zeros((self.samples, self.n, self.n))
        self._i = 0
        self._s0 = np.zeros(self.n)
        self._v_prev = np.zeros(self.n)
        self._a = np.zeros(self.n)
        self.overruns = 0
        self.step_times = np.full(self.samples, np.nan)
        self.holding = ""
        self._q_hold = None
        self._u_prev = u_prev
        if self._stepper is not None:
            self.memory = memory
            kernel.start_step(
                self._lib,
                self._stepper,
                self.law,
                self.surface,
                position=self.interface == "position",
                inputs=(self._qd, self._vd, self._ad, self._decay, self.memory),
                log=self._log,
                signals=SIGNALS,
                step_times=self.step_times,
                s0=self._s0,
                previous=self._u_prev,
            )

    def step(self, t: float, q_measured: object, v_measured: object) -> np.ndarray:
        """The command to hold over [t, t + Tc) from the measured q [rad], q̇ [rad/s] at t = i·Tc.

        A torque [N·m] on the torque interface, q_cmd [rad] on the position interface. While the
        controller is holding (:attr:`holding`), the hold command at any ``t``.

        Raises:
            ShapeError: ``q_measured`` or ``v_measured`` is not n real numbers (a string, None, booleans,
                the wrong count); the message names the argument and the expected shape and dtype.
            ParameterError: no trial started, the trial is over, or ``t`` is not a number equal to i·Tc.
            DivergenceError: the command turned non-finite.

        """
        stepper = self._stepper
        if stepper is not None and self._native_clock and not self.holding:
            u = stepper.step(t, q_measured, v_measured)  # the compiled step, timed in C++
            return u if u is not None else self._compiled_event(t, q_measured, v_measured)
        start = self.clock()
        if self.holding:
            return self._hold(q_measured, v_measured)
        if stepper is not None:
            u, i = self._compiled_call(t, q_measured, v_measured), stepper.index - 1
        else:
            u, i = self._python_step(t, q_measured, v_measured), self._i - 1
        elapsed = self.clock() - start
        self.step_times[i] = elapsed
        if elapsed > self.deadline:
            return self._overran(elapsed, t, q_measured, v_measured, u)
        return u

    def _python_step(self, t: float, q_measured: object, v_measured: object) -> np.ndarray:
        """The step in Python (the module docstring); the command, a new array."""
        if self._log is None:
            raise ParameterError("call start_trial() before step()")
        i = self._i
        if i >= self.samples:
            raise ParameterError(self._over_message())
        if not abs(as_real(t, "t [s]") - i * self.period) <= 1e-6 * self.period:
            raise ParameterError(self._time_message(i, t))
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
            raise self._nonfinite(t)
        u = self._limited(u)
        log = self._log
        for name, value in zip(SIGNALS, (q, v, a, u, e, ed, s, r + a)):
            log[name][i] = value
        log["mass"][i] = m
        self._i = i + 1
        self._u_prev = u
        return u.copy()

    def _overran(self, elapsed: float, t: float, q_measured: object, v_measured: object, u: np.ndarray) -> np.ndarray:
        """The watchdog after a step past its deadline: count it; past ``max_overruns`` abort and hold."""
        self.overruns += 1
        if self.max_overruns is not None and self.overruns > self.max_overruns:
            self.abort_trial(
                f"{self.overruns} steps overran the deadline {self.deadline:g} s (max_overruns = "
                f"{self.max_overruns}); the last at t = {float(t):.6g} s took {elapsed:.3g} s"
            )
            return self._hold(q_measured, v_measured)
        return u

    # -- the compiled step --------------------------------------------------------------
    def _compiled_step(self, engine: str) -> Any:
        """The kernel's step object for this controller, or None for the Python step (``engine``)."""
        if engine == "python":
            return None
        lib = kernel.load_kernel() if kernel.kernel_status() == "compiled" else None
        why = ""
        if not kernel.has_step(lib):
            why = (
                kernel.kernel_status()
                if lib is None
                else "the compiled kernel predates the controller's step (rebuild it)"
            )
        elif not kernel.supports_model(self.robot.model):
            why = f"robot {self.robot.name!r} has a joint type the compiled kernel does not know"
        elif not _compiled_law(self.law, self.interface):
            law_name = self.law.name or type(self.law).__name__
            if engine == "compiled":
                raise ParameterError(
                    f"engine='compiled' cannot run law {law_name!r} (its in-trial feedback is not the generic "
                    f"feedback form); the compiled step runs: {', '.join(compiled_step_laws())}; use engine='python' "
                    "or 'auto'"
                )
            return None
        if why:
            if engine == "compiled":
                raise KernelUnavailableError(f"engine='compiled' needs the compiled kernel's step: {why}")
            return None
        self._lib = lib
        return kernel.build_step(
            lib,
            self.robot.model,
            samples=self.samples,
            dt=self.period,
            beta=self._beta,
            deadline=self.deadline,
            filtered=self.acceleration == "filtered",
            position=self.interface == "position",
            timed=self.clock is time.perf_counter,
            torque_limit=self.torque_limit,
            rate_limit=self.torque_rate_limit,
            hold_damping=self.hold_damping,
        )

    def _compiled_call(self, t: object, q_measured: object, v_measured: object, *, retry: bool = False) -> np.ndarray:
        """One compiled step; the arguments converted and the errors raised as the Python step does.

        ``retry``: the step was just called with these arguments and returned None (its status is read first).
        """
        stepper = self._stepper
        u = None if retry else stepper.step(t, q_measured, v_measured)
        while u is None:
            status = kernel.STEP_STATUS.get(stepper.status)
            if status == "overrun":  # taken and logged (only when the kernel times the step)
                return stepper.last()
            if status == "not started":
                raise ParameterError("call start_trial() before step()")
            if status == "over":
                raise ParameterError(self._over_message())
            if status == "time type":
                t = as_real(t, "t [s]")
            elif status == "time":
                raise ParameterError(self._time_message(stepper.index, t))
            elif status == "input":
                q_measured = as_measured_vector(q_measured, self.n, "q_measured [rad]")
                v_measured = as_measured_vector(v_measured, self.n, "v_measured [rad/s]")
            elif status == "non-finite":
                raise self._nonfinite(float(t))  # type: ignore[arg-type]
            else:  # pragma: no cover - a status this version does not know
                raise ParameterError(f"the compiled step returned status {stepper.status}")
            u = stepper.step(t, q_measured, v_measured)
        return u

    def _compiled_event(self, t: object, q_measured: object, v_measured: object) -> np.ndarray:
        """A compiled step (timed in C++) that returned no command: convert, raise, or run the watchdog."""
        stepper = self._stepper
        if kernel.STEP_STATUS.get(stepper.status) != "overrun":  # not taken: convert the input or raise
            u = self._compiled_call(t, q_measured, v_measured, retry=True)
            if kernel.STEP_STATUS.get(stepper.status) != "overrun":
                return u
        return self._overran(stepper.elapsed, float(t), q_measured, v_measured, stepper.last())  # type: ignore[arg-type]

    def _over_message(self) -> str:
        return f"the trial has {self.samples} samples (t = 0..{self.grid.duration:g} s); it is over"

    def _time_message(self, i: int, t: object) -> str:
        return f"step {i} is at t = {i * self.period:.9g} s (i·Tc), got t = {t!r}"

    def _nonfinite(self, t: float) -> DivergenceError:
        what = "torque" if self.interface == "torque" else "commanded position"
        return DivergenceError(
            f"trial {self.trials + 1}: the controller's {what} turned non-finite at t = {t:.6g} s",
            trial=self.trials + 1,
            time=float(t),
        )

    def _limited(self, u: np.ndarray) -> np.ndarray:
        """sat(u) within ±torque_limit and within torque_rate_limit·Tc of the previous command."""
        if self.interface != "torque":
            return u
        if self._u_prev is not None:
            du = self.torque_rate_limit * self.period
            u = np.clip(u, self._u_prev - du, self._u_prev + du)
        return np.clip(u, -self.torque_limit, self.torque_limit)

    def _hold(self, q_measured: object, v_measured: object) -> np.ndarray:
        """The hold command (see the class docstring)."""
        if self._stepper is not None:
            u = self._stepper.hold(q_measured, v_measured)
            if u is None:  # not n contiguous float64: converted (or refused) as in Python
                q = as_measured_vector(q_measured, self.n, "q_measured [rad]")
                v = as_measured_vector(v_measured, self.n, "v_measured [rad/s]")
                u = self._stepper.hold(q, v)
            return u
        q = as_measured_vector(q_measured, self.n, "q_measured [rad]")
        v = as_measured_vector(v_measured, self.n, "v_measured [rad/s]")
        if self.interface == "position":
            if self._q_hold is None:
                self._q_hold = q.copy()
            return self._q_hold.copy()
        g = np.array(pin.computeGeneralizedGravity(self.robot.model, self._data, q))
        u = self._limited(g - self.hold_damping * v)
        self._u_prev = u
        return u.copy()

    def abort_trial(self, reason: str = "aborted by the caller") -> None:
        """Drop the trial in progress and hold the robot (see the class docstring); the memory is unchanged."""
        self._log = None
        self.holding = reason or "aborted by the caller"
        if self._stepper is not None:
            self._stepper.stop()

    def finish_trial(self) -> Trial:
        """The trial as the controller saw it (measured signals, applied command), without learning."""
        if self.holding:
            raise ParameterError(f"the trial was aborted ({self.holding}); start a new one")
        taken = self._i if self._stepper is None else self._stepper.index
        if self._log is None or taken != self.samples:
            done = 0 if self._log is None else taken
            raise ParameterError(f"the trial is not finished: {done} of {self.samples} steps were taken")
        log, self._log = self._log, None
        if self._stepper is not None:
            self._stepper.stop()
        # μ = eig(M̂(q_i)⁻¹·R) at the measured q_i in one kernel call (the trial engines' own), else from the
        # M̂(q_i) the Python step logged.
        mass, R = log.pop("mass", None), self.law.rho_matrix()
        mu: np.ndarray | None
        if R is not None and not self.law.rho_uses_mass:  # ρ independent of μ (as the trial engines pass it)
            mu = np.full((self.samples, R.shape[0]), np.nan)
        else:
            mu = kernel.mu_rows(self.law, self.robot.model, log["q"])
        rho = np.full(self.samples, np.nan) if R is None else _rho_along(self.law, mass, mu)
        x0 = np.concatenate([log["q"][0], log["v"][0]])
        return Trial(t=self.grid.times, rho=rho, x0=x0, s0=self._s0.copy(), **log)

    def end_trial(self) -> Trial:
        """Finish the trial and learn: m_(k+1) = law.next_memory(m_k, trial). Returns the trial."""
        trial = self.finish_trial()
        self.memory = self.law.next_memory(self.memory, trial, limit=self.torque_limit)
        self.trials += 1
        return trial

    # -- persistence ----------------------------------------------------------------
    def _signature(self) -> dict[str, object]:
        """What a saved memory belongs to: the arm, the reference, the surface, the law, the grid."""
        ref = getattr(self.reference, "to_dict", None)
        model = self.robot.model
        arm = hashlib.sha256()
        for j in range(1, model.njoints):
            inertia = model.inertias[j]
            arm.update(np.array([inertia.mass, *inertia.lever, *np.ravel(inertia.inertia)], dtype=float).tobytes())
        trajectory = hashlib.sha256(np.ascontiguousarray(self._qd).tobytes() + np.ascontiguousarray(self._vd).tobytes())
        return {
            "robot": self.robot.name,
            "joints": self.robot.joint_names,
            "arm": arm.hexdigest()[:16],
            "interface": self.interface,
            "law": self.law.to_dict(),
            "period": self.period,
            "duration": self.grid.duration,
            "reference": {"type": type(self.reference).__name__, **(ref() if callable(ref) else {})},
            "trajectory": trajectory.hexdigest()[:16],
            "surface": dataclasses.asdict(self.surface),
        }

    def save(self, path: str | Path) -> Path:
        """Write the memory and the trial count to ``path`` (.npz), with what they belong to.

        Atomic (:func:`~pdtilc_pin.storage.atomic_write`: a file beside it, fsync, rename): a crash
        during the save leaves the previous file whole.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = json.dumps({"format": SAVE_FORMAT, "trials": self.trials, **self._signature()})
        buffer = io.BytesIO()
        np.savez(buffer, memory=self.memory, meta=np.array(meta))
        data = buffer.getvalue()

        def write(fh: io.BufferedWriter) -> None:
            fh.write(data[: len(data) // 2])
            storage.fault_point("controller-save")
            fh.write(data[len(data) // 2 :])

        return storage.atomic_write(path, write)  # type: ignore[arg-type]

    def restore(self, path: str | Path) -> None:
        """Load a memory saved by :meth:`save` by a controller for the same arm, reference, surface, law, grid.

        Raises:
            ResultFormatError: no file, not a saved controller, another format, or a memory holding NaN/inf.
            ParameterError: the memory was learned for something else; the message names what differs.

        """
        path = Path(path)
        if not path.is_file():
            raise ResultFormatError(f"no saved controller at {str(path)!r}")
        try:
            with np.load(path) as npz:
                memory, meta = np.array(npz["memory"]), json.loads(str(npz["meta"]))
        except (OSError, ValueError, KeyError, EOFError) as err:
            raise ResultFormatError(f"{path} is not a saved controller memory: {err}") from err
        if meta.get("format") != SAVE_FORMAT:
            raise ResultFormatError(f"{path} has format {meta.get('format')!r}; this version reads {SAVE_FORMAT}")
        for key, mine in self._signature().items():
            mine = json.loads(json.dumps(mine))
            if mine != meta.get(key):
                raise ParameterError(
                    f"cannot restore {path}: it was learned for another {key} (saved {meta.get(key)!r}, "
                    f"this controller {mine!r})"
                )
        if memory.shape != self.memory.shape:
            raise ShapeError(f"{path} holds a memory of shape {memory.shape}; expected {self.memory.shape}")
        bad = ~np.isfinite(memory)
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            raise ResultFormatError(
                f"cannot restore {path}: its memory holds {int(bad.sum())} non-finite values "
                f"(first at sample {i}, joint {j}: {float(memory[i, j])!r})"
            )
        self.memory, self.trials = memory, int(meta["trials"])


def _interface(law: LearningLaw, declared: str | None) -> str:
    """The controller's interface: the declared one, which must be the law's."""
    own = getattr(law, "interface", "torque")
    if declared is None:
        declared = own
    if declared not in INTERFACES:
        raise ParameterError(f"interface must be one of {INTERFACES}, got {declared!r}")
    if own != declared:
        raise ParameterError(
            f"law {law.name or type(law).__name__!r} commands a {own} (interface {own!r}); this controller's "
            f"interface is {declared!r}: use a {declared}-interface law or declare interface={own!r}"
        )
    return declared


def _positive(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ParameterError(f"{what} must be a number > 0, got {value!r}")
    return float(value)


def _limit(
    value: object, n: int, what: str = "torque_limit", unit: str = "N·m", *, zero_ok: bool = False
) -> np.ndarray:
    """Per-joint bound (inf: none), a number or n numbers."""
    if value is None:
        return np.full(n, np.inf)
    if isinstance(value, (str, bytes, bool)):
        raise ParameterError(f"{what} must be a number or {n} numbers [{unit}], got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ParameterError(f"{what} must be a number or {n} numbers [{unit}], got {value!r}") from err
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ShapeError(f"{what} must be a number or {n} numbers, got shape {arr.shape}")
    if np.any(np.isnan(arr)) or np.any(arr < 0) or (not zero_ok and np.any(arr == 0)):
        sign = ">= 0" if zero_ok else "> 0"
        raise ParameterError(f"{what} must be {sign} [{unit}] (inf: none), got {arr.tolist()}")
    if zero_ok and np.any(np.isinf(arr)):
        raise ParameterError(f"{what} must be finite [{unit}], got {arr.tolist()}")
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


def _compiled_law(law: LearningLaw, interface: str) -> bool:
    """True when the compiled step computes this law's in-trial command.

    A torque law whose feedback is its generic :class:`~pdtilc_pin.laws.FeedbackForm` (the one the
    compiled trial engine runs), or the position law q_cmd = q_d + m (:class:`ReferenceUpdateILC`).
    """
    cls = type(law)
    if interface == "position":
        return isinstance(law, ReferenceUpdateILC) and cls.feedback is ReferenceUpdateILC.feedback
    return cls.feedback is LearningLaw.feedback and law.form() is not None


def compiled_step_laws() -> tuple[str, ...]:
    """The registered laws (:data:`~pdtilc_pin.laws.LAWS`, the position laws) the compiled step runs."""
    torque = [
        name for name, cls in LAWS.items() if cls.feedback is LearningLaw.feedback and cls.form is not LearningLaw.form
    ]
    position = [name for name, cls in POSITION_LAWS.items() if cls.feedback is ReferenceUpdateILC.feedback]
    return (*torque, *position)
