"""Per-trial figures: the paper's mean absolute error after Ts, settling, torque, its smoothness, ρ.

All are computed from a :class:`~pdtilc_pin.trial.Trial` on its sample grid.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .exceptions import ResultFormatError, ShapeError
from .laws.base import LearningLaw
from .surface import PredefinedTimeSurface
from .trial import Trial

if TYPE_CHECKING:
    from .robot import Robot

__all__ = [
    "DEFAULT_SETTLE_TOL",
    "DEFAULT_TRANSIENT_S",
    "PLANT_RHO_STRIDE",
    "TrialMetrics",
    "rho_against_plant",
    "torque_steps",
    "trial_metrics",
]

DEFAULT_SETTLE_TOL = 1e-3
"""|e| [rad] below which a joint counts as settled (measured settling time)."""

DEFAULT_TRANSIENT_S = 2.0
"""Length [s] of the initial transient excluded from ``peak_torque_after_transient``."""


@dataclass(frozen=True)
class TrialMetrics:
    """Figures of one trial, per joint (lists of n floats) unless stated.

    Attributes:
        mae_after_ts: mean |e| over t ∈ [Ts, T] [rad] (the paper's "average absolute error").
        max_error_after_ts: max |e| over [Ts, T] [rad].
        rms_surface: RMS of S over the whole trial [rad/s].
        settling_time: first time after which |e| stays below ``settle_tol`` [s]
            (inf if never).
        settling_bound: the settling time (|e| ≤ ``settle_tol`` for good) of the exact surface
            dynamics S ≡ 0, ė = −φ(e) + S0·exp(−α·t), from this trial's e(0), ė(0) [s]
            (:meth:`PredefinedTimeSurface.surface_settling_time`): what the run would measure on
            the surface. Runs saved before it was computed so hold Theorem 2's t_s(e(0)).
        peak_torque: max |u| over the trial [N·m].
        peak_torque_after_transient: max |u| over [transient_s, T] [N·m] (NaN if T < transient_s).
        max_torque_step_after_transient: max |u(t_{i+1}) − u(t_i)| over samples t_i ≥ transient_s
            [N·m] (NaN if fewer than two samples there): a chattering law shows here first.
        torque_variation_after_transient: Σ |u(t_{i+1}) − u(t_i)| over the same samples [N·m],
            the total variation of u there.
        rho_max: max over the trial of ρ((I − M⁻¹·H2)⁻¹) (a scalar).
        settle_tol, transient_s: the thresholds used [rad], [s].

    """

    mae_after_ts: list[float]
    max_error_after_ts: list[float]
    rms_surface: list[float]
    settling_time: list[float]
    settling_bound: list[float]
    peak_torque: list[float]
    peak_torque_after_transient: list[float]
    rho_max: float
    settle_tol: float
    transient_s: float
    max_torque_step_after_transient: list[float] = field(default_factory=list)
    torque_variation_after_transient: list[float] = field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        """Plain dict (JSON-ready; inf is written as the string "inf")."""
        return {k: _jsonable(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrialMetrics:
        """Inverse of :meth:`to_dict`; the torque-smoothness keys may be missing (older saves: NaN)."""
        names = {f.name for f in fields(cls)}
        d = dict(d)
        for key in OPTIONAL_KEYS:
            if key not in d and "peak_torque" in d:
                d[key] = [float("nan")] * len(d["peak_torque"])
        if set(d) != names:
            raise ResultFormatError(f"trial metrics have keys {sorted(d)}; expected {sorted(names)}")
        return cls(**{k: _unjson(v) for k, v in d.items()})


OPTIONAL_KEYS = ("max_torque_step_after_transient", "torque_variation_after_transient")
"""Metrics added after format 1 was first written: a saved run without them loads with NaN."""


def _jsonable(v: object) -> object:
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not np.isfinite(v):
        return str(v)
    return v


def _unjson(v: Any) -> Any:
    if isinstance(v, list):
        return [_unjson(x) for x in v]
    if isinstance(v, str):
        return float(v)
    return v


def torque_steps(t: np.ndarray, u: np.ndarray, start: float) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, (max, sum) of |u(t_{i+1}) − u(t_i)| over the samples with t_i ≥ start [N·m] (NaN if none)."""
    first = int(np.searchsorted(t, start - 1e-12))
    if len(t) - first < 2:
        nan = np.full(u.shape[1], np.nan)
        return nan, nan.copy()
    steps = np.abs(np.diff(u[first:], axis=0))
    return steps.max(axis=0), steps.sum(axis=0)


def settling_times(t: np.ndarray, e: np.ndarray, tol: float) -> np.ndarray:
    """Per joint, the first sample time after which |e| ≤ tol for good (inf if it ends above)."""
    out = np.full(e.shape[1], np.inf)
    above = np.abs(e) > tol
    for j in range(e.shape[1]):
        idx = np.flatnonzero(above[:, j])
        if len(idx) == 0:
            out[j] = t[0]
        elif idx[-1] < len(t) - 1:
            out[j] = t[idx[-1] + 1]
    return out


def trial_metrics(
    trial: Trial,
    surface: PredefinedTimeSurface,
    *,
    settle_tol: float = DEFAULT_SETTLE_TOL,
    transient_s: float = DEFAULT_TRANSIENT_S,
) -> TrialMetrics:
    """Compute :class:`TrialMetrics` for one trial (Ts from the surface)."""
    after = trial.t >= surface.Ts - 1e-12
    late = trial.t >= transient_s - 1e-12
    abs_e = np.abs(trial.e)
    step_max, variation = torque_steps(trial.t, trial.u, transient_s)
    return TrialMetrics(
        mae_after_ts=abs_e[after].mean(axis=0).tolist(),
        max_error_after_ts=abs_e[after].max(axis=0).tolist(),
        rms_surface=np.sqrt(np.mean(trial.s**2, axis=0)).tolist(),
        settling_time=settling_times(trial.t, trial.e, settle_tol).tolist(),
        settling_bound=surface.surface_settling_time(trial.e[0], trial.edot[0], float(settle_tol)).tolist(),
        peak_torque=np.abs(trial.u).max(axis=0).tolist(),
        peak_torque_after_transient=(
            np.abs(trial.u[late]).max(axis=0) if late.any() else np.full(trial.u.shape[1], np.nan)
        ).tolist(),
        rho_max=float(np.max(trial.rho)),
        settle_tol=float(settle_tol),
        transient_s=float(transient_s),
        max_torque_step_after_transient=step_max.tolist(),
        torque_variation_after_transient=variation.tolist(),
    )


PLANT_RHO_STRIDE = 10
"""Every how many samples :func:`rho_against_plant` evaluates M(q) when the plant differs from the model."""


class _HasMassMatrix(Protocol):
    """What :func:`rho_against_plant` reads of a plant: a :class:`~pdtilc_pin.robot.Robot` or a ``sim`` plant."""

    @property
    def nv(self) -> int: ...

    def mass_matrix(self, q: np.ndarray) -> np.ndarray: ...


def rho_against_plant(
    law: LearningLaw, model: Robot, plant: _HasMassMatrix | None, trial: Trial, *, stride: int = PLANT_RHO_STRIDE
) -> np.ndarray | None:
    """The law's contraction factor along ``trial`` with the plant's M(q) [per evaluated sample]; None if it has none.

    Computed after the trial from its q samples: M̂ = ``model``'s and M = ``plant``'s (CRBA, or
    MuJoCo's mj_fullM) at every ``stride``-th sample (and the last). ``plant`` None or the model
    itself: the trial's own ρ (which the engines computed with the model's M at every sample).
    """
    if plant is None or plant is model or getattr(plant, "robot", None) is model:
        rho = np.asarray(trial.rho, dtype=float)
        return rho if np.any(np.isfinite(rho)) else None
    if plant.nv != model.nv or trial.q.shape[1] != model.nv:
        raise ShapeError(f"plant ({plant.nv} joints), model ({model.nv}) and trial ({trial.q.shape[1]}) differ")
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise ShapeError(f"stride must be an integer >= 1, got {stride!r}")
    index = np.unique(np.r_[np.arange(0, len(trial.q), stride), len(trial.q) - 1])
    q = trial.q[index]
    model_mass = np.array([model.mass_matrix(x) for x in q])
    plant_mass = np.array([plant.mass_matrix(x) for x in q])
    return law.plant_contraction(model_mass, plant_mass)
