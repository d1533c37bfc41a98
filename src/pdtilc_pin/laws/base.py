"""The learning-law contract: feedback inside a trial, update between trials.

Every ILC scheme has two parts with different lives:

- the **feedback** computed inside a trial from measured signals, every integrator stage
  (ideal mode) or every control period (digital mode): :meth:`LearningLaw.feedback`;
- the **update** between trials, computed once from the finished trial's arrays:
  :meth:`LearningLaw.update` (``u_{k+1}`` from ``u_k`` and trial k), optionally smoothed by
  a zero-phase Q-filter.

A law that can be written in the generic :class:`FeedbackForm` (all shipped laws) runs in
the compiled kernel; a law that overrides :meth:`LearningLaw.feedback` instead runs in the
numpy engine. Signals, with ``e = q − q_d`` [rad], ``w = S0·exp(−α·t)``::

    S = ė + φ(e) − w                    (the predefined-time surface)
    R = −q̈_d + φ'(e)·ė + α·w           (so that Ṡ = q̈ + R)

and the generic form is::

    u = m(t) + Gs·S + Gr·R + Gp·e + Gd·ė + [M̂(q)·(q̈_d + Cp·e + Cd·ė) + ĥ(q, q̇)] + K·q̈

with m(t) the memory, K the acceleration gain (the algebraic loop ``(M − K)·q̈ = u0 + d − h``
is solved exactly in ideal mode) and the bracket present only for model-based laws.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .._validation import as_float_array, check_gain_bound
from ..exceptions import ConfigError, ParameterError, PdtilcError, ShapeError

if TYPE_CHECKING:
    from ..robot import Robot
    from ..trial import TimeGrid, Trial

__all__ = [
    "MODEL_USES",
    "FeedbackForm",
    "LawContext",
    "LearningLaw",
    "ParamSpec",
    "Params",
    "QFilter",
    "Signals",
    "TrialModel",
    "eigenvalues_minv_times",
    "gain_matrix",
    "inverse_sqrt",
]


MODEL_USES = ("none", "gains", "update", "feedforward")
"""How a law uses the controller's model M̂, ĥ (:attr:`LearningLaw.model_use`): not at all (at most a
per-joint scale of its gains), as a constant coupled matrix M̄ in its gains, only in the learning update
between trials, or inside the trial as a feedforward (inverse dynamics in the loop)."""


def gain_matrix(value: Any, name: str, *, definite: bool = True, n: int | None = None) -> np.ndarray:
    """A vector (diagonal) or a symmetric n×n matrix as a float n×n array.

    ``definite=True`` requires positive definiteness, else positive semi-definiteness. Every
    entry must be finite and within ±:data:`~pdtilc_pin._validation.MAX_GAIN` (1e12, SI units):
    the torques of a float64 trial must stay meaningful.
    """
    try:
        arr = as_float_array(value, f"gain {name}")
    except PdtilcError:
        raise
    except ValueError as err:  # ragged lists
        raise ShapeError(f"gain {name} must be a vector or a square matrix of numbers, got {value!r}") from err
    if arr.ndim == 0 and n is not None:
        arr = np.full(n, float(arr))
    if arr.ndim == 1:
        arr = np.diag(arr)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
        raise ShapeError(f"gain {name} must be a vector (diagonal) or a square n×n matrix, got shape {np.shape(value)}")
    if n is not None and arr.shape[0] != n:
        raise ShapeError(f"gain {name} is sized for {arr.shape[0]} joints; the robot has {n}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"gain {name} must be finite, got {arr.tolist()}")
    check_gain_bound(arr, f"gain {name}")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12 * max(1.0, float(np.abs(arr).max()))):
        raise ParameterError(f"gain {name} must be symmetric, got {arr.tolist()}")
    eig = np.linalg.eigvalsh(arr)
    if (eig.min() <= 0.0) if definite else (eig.min() < -1e-12 * max(1.0, float(np.abs(eig).max()))):
        kind = "positive definite" if definite else "positive semi-definite"
        raise ParameterError(
            f"gain {name} must be {kind}; its smallest eigenvalue is {eig.min():.6g} (gain {arr.tolist()})"
        )
    return arr


def inverse_sqrt(R: np.ndarray) -> np.ndarray:
    """R^(−1/2) of a symmetric positive definite R."""
    w, v = np.linalg.eigh(R)
    return (v / np.sqrt(w)) @ v.T


def eigenvalues_minv_times(mass: np.ndarray, R: np.ndarray) -> np.ndarray:
    """μ = eig(M⁻¹·R) for one M or a stack (…×n×n), without inverting M.

    M⁻¹·R is similar to R^(1/2)·M⁻¹·R^(1/2), so μ is real and positive and equals
    1/eig(R^(−1/2)·M·R^(−1/2)).
    """
    root = inverse_sqrt(R)
    sym = root @ np.asarray(mass, dtype=float) @ root
    return 1.0 / np.linalg.eigvalsh(0.5 * (sym + np.swapaxes(sym, -1, -2)))


@dataclass(frozen=True, eq=False)
class Signals:
    """What a law's feedback sees at one instant (per joint, length n unless stated).

    Attributes:
        t: time [s]; q, v: measured joint positions and velocities [rad, rad/s];
        qd, vd, ad: the reference and its derivatives; e = q − q_d, edot = q̇ − q̇_d;
        s: the surface S [rad/s]; r: Ṡ − q̈ [rad/s²]; mass, nle: the controller's
        (nominal) M(q) [n×n] and h(q, q̇) [N·m], for model-based laws.

    """

    t: float
    q: np.ndarray
    v: np.ndarray
    qd: np.ndarray
    vd: np.ndarray
    ad: np.ndarray
    e: np.ndarray
    edot: np.ndarray
    s: np.ndarray
    r: np.ndarray
    mass: np.ndarray
    nle: np.ndarray


@dataclass(frozen=True, eq=False)
class FeedbackForm:
    """The generic in-trial feedback that the compiled kernel runs for every shipped law.

    ``u = m + Gs·S + Gr·R + Gp·e + Gd·ė + [M̂·(q̈_d + Cp·e + Cd·ė) + ĥ] + K·q̈`` (n×n gains; a
    zero matrix for an unused term; the bracket only when ``model`` is True).
    """

    Gs: np.ndarray
    Gr: np.ndarray
    Gp: np.ndarray
    Gd: np.ndarray
    K: np.ndarray
    model: bool = False
    Cp: np.ndarray | None = None
    Cd: np.ndarray | None = None

    @classmethod
    def build(cls, n: int, *, model: bool = False, **terms: np.ndarray) -> FeedbackForm:
        """The form with the given n×n terms (Gs, Gr, Gp, Gd, K, Cp, Cd), zeros elsewhere."""
        names = ("Gs", "Gr", "Gp", "Gd", "K", "Cp", "Cd")
        unknown = sorted(set(terms) - set(names))
        if unknown:
            raise ParameterError(f"unknown feedback term {unknown[0]!r}; the terms are {', '.join(names)}")
        g = {k: np.asarray(terms[k], dtype=float) if k in terms else np.zeros((n, n)) for k in names}
        for k, value in g.items():
            if value.shape != (n, n):
                raise ShapeError(f"feedback term {k} must have shape ({n}, {n}), got {value.shape}")
        return cls(g["Gs"], g["Gr"], g["Gp"], g["Gd"], g["K"], model, g["Cp"], g["Cd"])

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.K.shape[0])

    @property
    def uses_surface(self) -> bool:
        """True when S or R enter the feedback."""
        return bool(np.any(self.Gs) or np.any(self.Gr))

    def evaluate(self, memory: np.ndarray, sig: Signals) -> np.ndarray:
        """u0 = u − K·q̈ [N·m] at one instant (the single Python source of the form)."""
        u0 = memory + self.Gs @ sig.s + self.Gr @ sig.r + self.Gp @ sig.e + self.Gd @ sig.edot
        if self.model:
            assert self.Cp is not None and self.Cd is not None
            u0 = u0 + sig.mass @ (sig.ad + self.Cp @ sig.e + self.Cd @ sig.edot) + sig.nle
        return u0

    def matrices(self) -> dict[str, np.ndarray]:
        """The gains as C-contiguous n×n arrays (zeros where unused), for the kernel."""
        n = self.n
        out = {k: np.ascontiguousarray(getattr(self, k), dtype=float) for k in ("Gs", "Gr", "Gp", "Gd", "K")}
        for k in ("Cp", "Cd"):
            value = getattr(self, k)
            out[k] = np.zeros((n, n)) if value is None else np.ascontiguousarray(value, dtype=float)
        return out


@dataclass(frozen=True)
class QFilter:
    """Zero-phase low-pass Q-filter on the learning update: u_{k+1} ← Q(u_{k+1}).

    A Butterworth filter of ``order`` with cutoff ``cutoff_hz`` [Hz], run forwards and
    backwards (scipy ``sosfiltfilt``), so it adds no phase lag; it keeps the memory from
    integrating what is not repetitive (noise, non-repeating disturbances).
    """

    cutoff_hz: float
    order: int = 2

    def __post_init__(self) -> None:
        if isinstance(self.cutoff_hz, bool) or not isinstance(self.cutoff_hz, (int, float)):
            raise ParameterError(f"Q-filter cutoff must be a number [Hz], got {self.cutoff_hz!r}")
        if not (math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise ParameterError(f"Q-filter cutoff must be > 0 [Hz], got {self.cutoff_hz!r}")
        if isinstance(self.order, bool) or not isinstance(self.order, int) or not 1 <= self.order <= 8:
            raise ParameterError(f"Q-filter order must be an integer in 1..8, got {self.order!r}")

    def apply(self, u: np.ndarray, dt: float) -> np.ndarray:
        """Filter every column of ``u`` (samples × n) sampled every ``dt`` [s]."""
        from scipy.signal import butter, sosfiltfilt

        nyquist = 0.5 / dt
        if self.cutoff_hz >= nyquist:
            raise ParameterError(
                f"Q-filter cutoff {self.cutoff_hz:g} Hz must be below the Nyquist frequency {nyquist:g} Hz "
                f"(dt = {dt:g} s)"
            )
        span = dt * max(len(u) - 1, 1)
        if self.cutoff_hz * span < 0.5:
            raise ParameterError(
                f"Q-filter cutoff {self.cutoff_hz:g} Hz is below half a cycle over the trial ({span:g} s): "
                f"give at least {0.5 / span:g} Hz"
            )
        sos = butter(self.order, self.cutoff_hz / nyquist, output="sos")
        try:
            return np.asarray(sosfiltfilt(sos, u, axis=0), dtype=float)
        except (ValueError, np.linalg.LinAlgError) as err:
            raise ParameterError(
                f"Q-filter (cutoff {self.cutoff_hz:g} Hz, order {self.order}) cannot filter: {err}"
            ) from err


@dataclass
class LawContext:
    """What a law's defaults may be derived from: the robot and where the run goes.

    Attributes:
        robot: the (nominal) robot; configurations: joint configurations the run visits
            (rows of q), over which model-based defaults are sized; dt: sample step [s]
            (the control period Tc in digital mode).
        delay: the loop's total delay d [periods] (sensor + actuator), for the sampled-loop rule.
        acceleration, cutoff: the controller's q̈ estimate (``"difference"`` or ``"filtered"``) and
            the filter's cutoff [Hz]; slope: the largest a = φ'_ε(e)·Tc the surface's capped φ' reaches
            (None: the surface's step-tied cap, :data:`~pdtilc_pin.surface.DEFAULT_STEP_GAIN`).
        tracked: the configurations along the reference alone (rows of q), where a gain's shape is sized
            (None: ``configurations``); stability margins are always sized over every configuration.

    """

    robot: Robot
    configurations: np.ndarray
    dt: float = 1e-3
    notes: list[str] = field(default_factory=list)
    delay: int = 0
    acceleration: str = "difference"
    cutoff: float = 50.0
    slope: float | None = None
    tracked: np.ndarray | None = None

    def masses(self) -> np.ndarray:
        """M(q) at every configuration (k × n × n)."""
        return np.array([self.robot.mass_matrix(q) for q in self.configurations])

    def tracked_masses(self) -> np.ndarray:
        """M(q) along the reference (``tracked``; every configuration when None) (k × n × n)."""
        if self.tracked is None:
            return self.masses()
        return np.array([self.robot.mass_matrix(q) for q in self.tracked])


TRIAL_MODES = ("ideal", "digital")
"""How a trial was simulated, for :class:`TrialModel` (the same names as ``sim.MODES``)."""


@dataclass(frozen=True, eq=False)
class TrialModel:
    """What a law that linearises the finished trial needs besides the trial: given by :meth:`LearningLaw.bind`.

    Attributes:
        robot: the controller's (nominal) model; grid: the trial's sample grid.
        qd, vd: the reference q_d, q̇_d on the grid's half-step times (2N + 1 rows × n) [rad, rad/s].
        mode: ``"ideal"`` (RK4 at dt, the memory interpolated inside a step) or ``"digital"`` (the torque
            held over the control period, the plant integrated with ``substeps`` RK4 steps per period).
        substeps: RK4 steps per period of the digital mode's model (the simulation's own number; a real
            robot's controller uses the default 2).
        sensor_delay, actuator_delay: the digital mode's delays [samples, periods].
        surface: the run's predefined-time surface (for a law whose in-trial feedback acts on S), or None.

    """

    robot: Robot
    grid: TimeGrid
    qd: np.ndarray
    vd: np.ndarray
    mode: str = "ideal"
    substeps: int = 2
    sensor_delay: int = 0
    actuator_delay: int = 0
    surface: Any = None

    def __post_init__(self) -> None:
        if self.mode not in TRIAL_MODES:
            raise ParameterError(f"trial mode must be one of {TRIAL_MODES}, got {self.mode!r}")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) or self.substeps < 1:
            raise ParameterError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        rows = (2 * self.grid.steps + 1, self.robot.nv)
        if np.shape(self.qd) != rows or np.shape(self.vd) != rows:
            raise ShapeError(
                f"the reference of a TrialModel must be {rows} on the half-step grid, got "
                f"{np.shape(self.qd)} and {np.shape(self.vd)}"
            )


class LearningLaw(ABC):
    """Base class of every learning law (and of the non-learning baselines).

    Implement :meth:`form` (preferred: runs in the compiled kernel) or override
    :meth:`feedback` (numpy engine only), and :meth:`update` (or set ``learns = False``).
    Subclasses in the registry also set ``name`` and implement :meth:`from_params`.
    """

    name: ClassVar[str] = ""
    """Registry key (``[law] type``)."""
    summary: ClassVar[str] = ""
    """One line for the CLI, the reports and the docs."""
    learns: ClassVar[bool] = True
    """False for feedback-only laws (their memory stays zero)."""
    rho_label: ClassVar[str] = ""
    """Name of the contraction factor :meth:`rho` (empty when the law has none)."""
    config_keys: ClassVar[dict[str, ParamSpec]] = {}
    """The law's config keys (besides ``type``) → what each accepts; read by the config parser."""
    rho_uses_mass: ClassVar[bool] = True
    """False when :meth:`contraction` is the same for every μ: the compiled kernel then never forms
    M(q) and eig(M⁻¹·R) for ρ (it returns μ as NaN)."""

    needs_linearisation: ClassVar[bool] = False
    """True for a law whose update linearises the finished trial: the learning loop and the
    :class:`~pdtilc_pin.controller.Controller` call :meth:`bind` with the :class:`TrialModel` first."""

    def __init__(self, n: int, q_filter: QFilter | None = None) -> None:
        self._n = int(n)
        self.q_filter = q_filter
        self._bandwidth: float | None = None
        self.trial_model: TrialModel | None = None

    def bind(self, model: TrialModel) -> None:
        """Learn how the coming trials are simulated (the model, q_d, the grid, the mode) before the first update."""
        self.trial_model = model

    @property
    def n(self) -> int:
        """Number of joints the law is sized for."""
        return self._n

    # -- what the law is, for a fair comparison --------------------------------------
    @property
    def model_use(self) -> str:
        """How the law uses the controller's model, one of :data:`MODEL_USES`.

        Default: ``"feedforward"`` when the feedback form has the model bracket, else ``"none"``;
        a law whose update uses M̂ says ``"update"``.
        """
        form = self.form()
        return "feedforward" if form is not None and form.model else "none"

    @property
    def feedback_bandwidth(self) -> float | None:
        """The in-trial feedback's designed closed-loop bandwidth [rad/s], None without in-trial feedback.

        Every shipped law states it as the fastest rate of its velocity-level loop (the gain on ė,
        or on S = ė + φ(e) − w) over the configurations it was sized on: see :mod:`.budget`.
        """
        return self._bandwidth

    def digital_condition(
        self, mass: np.ndarray, period: float, *, delay: int = 0, acceleration: str = "difference", cutoff: float = 50.0
    ) -> str | None:
        """The law's own sampled-loop condition at M(q) [kg·m²] for period Tc [s] and delay d [periods].

        None: the law has none (the generic neutral-loop check applies); "" : it holds; else the
        reason it fails, starting with "; " (appended to the pre-trial error).
        """
        return None

    # -- inside a trial --------------------------------------------------------------
    def form(self) -> FeedbackForm | None:
        """The law's feedback in the generic form, or None for a Python-only law."""
        return None

    @property
    def acceleration_gain(self) -> np.ndarray:
        """K in u = u0 + K·q̈ [N·m·s²/rad] (zero for a law blind to q̈)."""
        form = self.form()
        return np.zeros((self.n, self.n)) if form is None else form.K

    def feedback(self, memory: np.ndarray, sig: Signals) -> np.ndarray:
        """u0 = u − K·q̈ [N·m] from the memory m(t) and the measured signals."""
        form = self.form()
        if form is None:
            raise NotImplementedError(f"{type(self).__name__} must implement form() or feedback()")
        return form.evaluate(memory, sig)

    # -- between trials --------------------------------------------------------------
    @abstractmethod
    def update(self, memory: np.ndarray, trial: Trial) -> np.ndarray:
        """The raw next memory u_{k+1} (samples × n) from u_k and trial k's arrays."""

    def next_memory(self, memory: np.ndarray, trial: Trial, *, limit: Any = None) -> np.ndarray:
        """u_{k+1}: :meth:`update`, then the Q-filter if one is set, then ±``limit`` (zeros for a non-learning law).

        ``limit``: the actuator's |τ| bound per joint [N·m] (None or inf: none). The memory is projected onto
        it (trial-domain anti-windup): where the command saturates, the error no longer responds to the
        memory and an update m_{k+1} = m_k − Γ·e_k integrates without bound. Measured (paper arm, digital,
        random x0 of ±5 rad, the budget's 300 rad/s PD saturating at 1e4 N·m for 20–400 samples after
        t = 0): ``arimoto`` left 7e-8 rad at trial 9 for 2.96 rad at trial 10 without it, and holds 7e-8
        rad with it (docs/digital.md, "Learning through the sampled loop").
        """
        if not self.learns:
            return np.zeros_like(memory)
        nxt = np.asarray(self.update(memory, trial), dtype=float)
        if nxt.shape != memory.shape:
            raise ShapeError(f"{type(self).__name__}.update returned shape {nxt.shape}; expected {memory.shape}")
        if self.q_filter is not None:
            dt = float(trial.t[1] - trial.t[0])
            nxt = self.q_filter.apply(nxt, dt)
        if limit is not None:
            bound = np.broadcast_to(np.asarray(limit, dtype=float), (nxt.shape[1],))
            if np.any(np.isfinite(bound)):
                nxt = np.clip(nxt, -bound, bound)
        return nxt

    # -- convergence -----------------------------------------------------------------
    def rho_matrix(self) -> np.ndarray | None:
        """R (symmetric positive definite) whose μ = eig(M⁻¹·R) the contraction factor is a function of.

        None when the law has no pointwise contraction factor.
        """
        return None

    def rho_root(self) -> np.ndarray | None:
        """L = R^(−1/2) when ρ is a function of μ = eig(M⁻¹·R) (μ = 1/eig(L·M·L), as the kernel forms it), else None."""
        R = self.rho_matrix()
        return inverse_sqrt(R) if R is not None and self.rho_uses_mass else None

    def contraction(self, mu: np.ndarray) -> np.ndarray:
        """The contraction factor from the eigenvalues μ of M⁻¹·R (last axis: the n eigenvalues)."""
        raise NotImplementedError(f"{type(self).__name__} sets rho_matrix() and must implement contraction()")

    def plant_contraction(self, model_mass: np.ndarray, plant_mass: np.ndarray) -> np.ndarray | None:
        """The contraction factor per sample with the plant's M beside the model's M̂ (stacks N×n×n).

        By default the factor is a function of μ = eig(M⁻¹·R) of the true M only, so it is
        :meth:`contraction` at the plant's μ; None when the law has no pointwise factor. A law
        whose update learns through M̂ overrides it (:func:`model_rate_contraction`).
        """
        R = self.rho_matrix()
        if R is None:
            return None
        return np.asarray(self.contraction(eigenvalues_minv_times(plant_mass, R)), dtype=float)

    def rho(self, minv: np.ndarray) -> np.ndarray | None:
        """The law's contraction factor for one M⁻¹ or a stack (N×n×n); None when it has none."""
        R = self.rho_matrix()
        if R is None:
            return None
        return self.contraction(eigenvalues_minv_times(np.linalg.inv(minv), R))

    def convergence_hint(self) -> str:
        """What to change when :meth:`rho` reaches 1."""
        return ""

    # -- description -----------------------------------------------------------------
    together: ClassVar[tuple[tuple[str, str], ...]] = ()
    """Pairs of config keys that are given both or neither (e.g. H1 and H2)."""
    exclusive: ClassVar[tuple[tuple[str, str], ...]] = ()
    """(key, other) pairs that cannot both be given (e.g. derived-gain knobs beside explicit gains)."""

    @classmethod
    def check_params(cls, params: Mapping[str, Any], path: str = "law") -> None:
        """The rules between keys, checked before any robot is loaded (values are checked later)."""
        for a, b in cls.together:
            if (a in params) != (b in params):
                raise ConfigError(f"{path}.{a} and {path}.{b} go together: give both, or neither to derive them")
        for a, b in cls.exclusive:
            if a in params and b in params:
                raise ConfigError(f"{path}.{a} and {path}.{b} cannot both be given: {b} sizes derived gains")

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: LawContext, *, path: str = "law") -> LearningLaw:
        """Build the law from a config table (keys other than ``type``), with defaults from ``ctx``."""
        raise NotImplementedError(f"{cls.__name__} cannot be built from a config")

    def params(self) -> dict[str, object]:
        """The law's parameters (JSON-ready), for saved metadata and reports."""
        return {}

    def to_dict(self) -> dict[str, object]:
        """Registry name and parameters, for saved metadata."""
        out: dict[str, object] = {"name": self.name or type(self).__qualname__, **self.params()}
        if self.q_filter is not None:
            out["q_filter"] = {"cutoff_hz": self.q_filter.cutoff_hz, "order": self.q_filter.order}
        return out

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in self.params().items())})"


@dataclass(frozen=True)
class ParamSpec:
    """What a law's config key accepts.

    A ``gain`` (vector or symmetric matrix, entries within ±``MAX_GAIN``), a ``number`` (≥ or > ``lo``)
    or an ``integer`` (in [lo, hi]).
    """

    kind: str
    lo: float = 0.0
    lo_open: bool = True
    hi: float = math.inf
    doc: str = ""


GAIN = ParamSpec("gain")
POSITIVE = ParamSpec("number")
NONNEGATIVE = ParamSpec("number", lo_open=False)
Q_FILTER_SPECS = {
    "q_filter": ParamSpec("number", doc="Q-filter cutoff [Hz]"),
    "q_order": ParamSpec("integer", lo=1, lo_open=False, hi=8, doc="Q-filter order"),
}
"""Config keys every learning law accepts: the zero-phase Q-filter's cutoff [Hz] and order."""


class Params:
    """Reads a law's config table, remembering which keys were used; errors carry key paths."""

    def __init__(self, table: Mapping[str, Any], path: str, allowed: Mapping[str, ParamSpec] | tuple[str, ...]) -> None:
        unknown = sorted(set(table) - set(allowed) - {"type"})
        if unknown:
            raise ConfigError(f"unknown key {path}.{unknown[0]}; valid keys are: {', '.join(allowed) or '(none)'}")
        self.table, self.path = dict(table), path

    def has(self, key: str) -> bool:
        """True when the table gives ``key``."""
        return key in self.table

    def number(self, key: str, default: float, *, lo: float = 0.0, lo_open: bool = True) -> float:
        """A finite number above ``lo`` (or at least ``lo``), or ``default`` when absent."""
        if key not in self.table:
            return default
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{self.path}.{key} must be a finite number, got {type(value).__name__} {value!r}")
        if value < lo or (lo_open and value == lo):
            raise ConfigError(f"{self.path}.{key} must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
        return float(value)

    def gain(self, key: str, n: int, *, definite: bool = True) -> np.ndarray | None:
        """An n×n gain (a vector is its diagonal), or None when absent."""
        if key not in self.table:
            return None
        try:
            return gain_matrix(self.table[key], f"{self.path}.{key}", definite=definite, n=n)
        except PdtilcError as err:
            raise ConfigError(str(err)) from err

    def q_filter(self) -> QFilter | None:
        """The Q-filter of ``q_filter`` [Hz] and ``q_order``, or None."""
        if "q_filter" not in self.table:
            return None
        cutoff = self.number("q_filter", 0.0)
        order = self.table.get("q_order", 2)
        try:
            return QFilter(cutoff, order)
        except PdtilcError as err:
            raise ConfigError(f"{self.path}.q_filter/q_order: {err}") from err


def generalised_eigenvalues(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """ν with A·x = ν·B·x for SPD A, B (stacks …×n×n): the eigenvalues of B⁻¹·A, real, ascending.

    B = L·Lᵀ (Cholesky); B⁻¹·A is similar to L⁻¹·A·L⁻ᵀ, which is symmetric.
    """
    L = np.linalg.cholesky(B)
    X = np.linalg.solve(L, A)
    Y = np.linalg.solve(L, np.swapaxes(X, -1, -2))
    return np.linalg.eigvalsh(0.5 * (Y + np.swapaxes(Y, -1, -2)))


def model_rate_contraction(
    gamma: float, model_mass: np.ndarray, plant_mass: np.ndarray, Ka: np.ndarray | None = None
) -> np.ndarray:
    """ρ(I − γ·(M̂ + Ka)·(M + Ka)⁻¹) = max |1 − γ·ν| per sample, ν = eig((M + Ka)⁻¹·(M̂ + Ka)).

    The factor of an update that learns the model residual through M̂ at rate γ (``realisable``,
    ``ct_ilc``, ``arimoto_inverse``); ν are generalised eigenvalues of two SPD matrices (real,
    positive). For M = s·M̂ and Ka = 0 it is |1 − γ/s|; with M = M̂ it is |1 − γ|.
    """
    if Ka is not None:
        model_mass, plant_mass = model_mass + Ka, plant_mass + Ka
    nu = generalised_eigenvalues(model_mass, plant_mass)
    return np.max(np.abs(1.0 - gamma * nu), axis=-1)
