"""ILCResult: the trials of a learning run, their metrics, and a lossless save format.

Folder layout written by :meth:`ILCResult.save`:

- ``trials.npz``: arrays ``trial{k}_{name}`` for k = 1..K and each name in
  :attr:`Trial.ARRAYS` (float64, bit-exact);
- ``metrics.json``: ``{"format": 1, "meta": {...}, "trials": [{"trial": k, ...}, ...]}``
  with the per-trial metric dicts under the names of :class:`TrialMetrics`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import ResultFormatError
from .metrics import TrialMetrics
from .references import describe_reference, reference_from_dict
from .simulate import Trial
from .surface import PredefinedTimeSurface

__all__ = ["ILCResult", "saved_reference"]

FORMAT_VERSION = 1


def _describe(obj: object) -> object:
    if obj is None:
        return None
    to_dict = getattr(obj, "to_dict", None)
    if callable(to_dict):
        return {"type": type(obj).__name__, **to_dict()}
    return repr(obj)


def saved_reference(meta: dict[str, Any]) -> Any:
    """The reference a run used, rebuilt from its metadata (``meta["reference"]``).

    A registered type (sinusoid, waypoints, csv, min_jerk) rebuilds from its parameters
    or samples; a user's Python reference from its samples on the run's grid (type
    ``sampled``), so q_d(t_i) = q(t_i) − e(t_i) holds again on the saved trials' times.

    Raises:
        ResultFormatError: the metadata has no reference description this version reads
            (e.g. a run saved before references were described).

    """
    doc = meta.get("reference")
    if not isinstance(doc, dict) or "type" not in doc:
        raise ResultFormatError(f"the saved run does not describe its reference in a rebuildable form: {doc!r}")
    if doc["type"] == "SinusoidReference":  # runs saved before the registry named types
        doc = {**doc, "type": "sinusoid"}
    try:
        return reference_from_dict(doc)
    except (KeyError, TypeError, ValueError) as err:
        raise ResultFormatError(f"the saved reference of type {doc['type']!r} cannot be rebuilt: {err}") from err


@dataclass(eq=False)
class ILCResult:
    """Trials and metrics of one learning run.

    Attributes:
        trials: the simulated trials, in order.
        metrics: one :class:`TrialMetrics` per trial.
        meta: robot name, joint names, surface and law parameters, dt, duration,
            disturbance, seed (JSON-ready).

    """

    trials: list[Trial] = field(default_factory=list)
    metrics: list[TrialMetrics] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def empty(
        cls,
        *,
        robot: Any,
        reference: object,
        surface: PredefinedTimeSurface,
        law: object,
        dt: float,
        duration: float,
        disturbance: object,
        seed: int | None,
    ) -> ILCResult:
        """A result with no trial yet and the run's metadata."""
        meta = {
            "robot": robot.name,
            "joint_names": robot.joint_names,
            "locked_joints": robot.locked_joints,
            "urdf_path": str(robot.urdf_path) if robot.urdf_path else None,
            "reference": describe_reference(reference, np.arange(int(round(duration / dt)) + 1) * dt),
            "surface": {
                "Ts": surface.Ts,
                "lam": surface.lam,
                "a": surface.a,
                "b": surface.b,
                "alpha": surface.alpha,
                "t_delta": surface.t_delta,
                "eps": surface.eps,
            },
            "law": _describe(law),
            "dt": dt,
            "duration": duration,
            "disturbance": _describe(disturbance),
            "seed": seed,
        }
        return cls(meta=meta)

    def append(self, trial: Trial, metrics: TrialMetrics) -> None:
        """Add a finished trial."""
        self.trials.append(trial)
        self.metrics.append(metrics)

    def __len__(self) -> int:
        return len(self.trials)

    @property
    def surface(self) -> PredefinedTimeSurface:
        """The surface the run used."""
        return PredefinedTimeSurface(**self.meta["surface"])

    def _stack(self, name: str) -> np.ndarray:
        return np.array([getattr(m, name) for m in self.metrics], dtype=float)

    @property
    def mae_after_ts(self) -> np.ndarray:
        """Trials × n: mean |e| over [Ts, T] [rad]."""
        return self._stack("mae_after_ts")

    @property
    def max_error_after_ts(self) -> np.ndarray:
        """Trials × n: max |e| over [Ts, T] [rad]."""
        return self._stack("max_error_after_ts")

    @property
    def rms_surface(self) -> np.ndarray:
        """Trials × n: RMS of S [rad/s]."""
        return self._stack("rms_surface")

    @property
    def settling_time(self) -> np.ndarray:
        """Trials × n: measured settling time [s]."""
        return self._stack("settling_time")

    @property
    def settling_bound(self) -> np.ndarray:
        """Trials × n: the predefined-time bound for each trial's e(0) [s]."""
        return self._stack("settling_bound")

    @property
    def peak_torque(self) -> np.ndarray:
        """Trials × n: max |u| [N·m]."""
        return self._stack("peak_torque")

    @property
    def peak_torque_after_transient(self) -> np.ndarray:
        """Trials × n: max |u| after the transient window [N·m]."""
        return self._stack("peak_torque_after_transient")

    @property
    def rho_max(self) -> np.ndarray:
        """trials: max ρ((I − M⁻¹·H2)⁻¹) along each trial."""
        return self._stack("rho_max")

    # -- persistence -----------------------------------------------------------------
    def save(self, folder: str | Path) -> Path:
        """Write ``trials.npz`` and ``metrics.json`` into ``folder`` (created if needed)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        arrays = {
            f"trial{k}_{name}": getattr(trial, name)
            for k, trial in enumerate(self.trials, start=1)
            for name in Trial.ARRAYS
        }
        # Uncompressed: float64 trajectories barely compress (29 MB → 23 MB) and zlib costs seconds.
        np.savez(folder / "trials.npz", **arrays)
        doc = {
            "format": FORMAT_VERSION,
            "meta": self.meta,
            "trials": [{"trial": k, **m.to_dict()} for k, m in enumerate(self.metrics, start=1)],
        }
        (folder / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> ILCResult:
        """Read a folder written by :meth:`save`."""
        folder = Path(folder)
        metrics_path, npz_path = folder / "metrics.json", folder / "trials.npz"
        for path in (metrics_path, npz_path):
            if not path.is_file():
                raise ResultFormatError(f"{folder} is not a saved ILC result: {path.name} is missing")
        try:
            doc = json.loads(metrics_path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as err:
            raise ResultFormatError(f"{metrics_path} is not valid JSON: {err}") from err
        if doc.get("format") != FORMAT_VERSION or "trials" not in doc:
            raise ResultFormatError(
                f"{metrics_path} has format {doc.get('format')!r}; this version reads format {FORMAT_VERSION}"
            )
        result = cls(meta=doc.get("meta", {}))
        with np.load(npz_path) as npz:
            for entry in doc["trials"]:
                k = entry["trial"]
                try:
                    trial = Trial(**{name: npz[f"trial{k}_{name}"] for name in Trial.ARRAYS})
                except KeyError as err:
                    raise ResultFormatError(f"{npz_path} lacks the arrays of trial {k}: {err}") from err
                metrics = TrialMetrics.from_dict({key: v for key, v in entry.items() if key != "trial"})
                result.append(trial, metrics)
        return result
