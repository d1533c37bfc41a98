"""``pdtilc compare``: the laws of the registry on one experiment, side by side.

Every law runs on the same robot, reference, surface (for the metrics' Ts), initial states
and disturbance, built from one config; only the law changes. Per law and trial:

- mean |e| over [Ts, T] per joint [rad] (the paper's metric);
- ‖e‖₂ = (∫₀ᵀ |e_j(t)|² dt)^½ [rad·s^½] and ‖e‖∞ = max_t |e_j(t)| [rad] over the whole trial;
- peak and RMS |u| over [transient, T] [N·m];

and per law: the first trial whose worst joint's mean |e| after Ts is below 1e-3 and
1e-5 rad, whether that error decreases monotonically from trial 2 on (a rise of at most
1 % from one trial to the next allowed: rounding at the error floor), how the law uses the
model (none, in the update, as a feedforward), its in-trial feedback bandwidth [rad/s], and
its contraction factor ρ (max over every trial) computed with the controller's model M̂ and,
beside it, with the plant's M (:func:`pdtilc_pin.metrics.rho_against_plant`): they differ
only when the plant does (digital mode with ``[plant]`` payload or mass scale).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

from ..exceptions import ConfigError, DivergenceError
from ..laws import LAWS
from ..learning import ProgressPrinter
from ..metrics import rho_against_plant
from ..results import ILCResult
from .config import ExperimentConfig
from .experiment import Experiment, build_experiment, run_built
from .parallel import parallel_map
from .report import _cell, _fmt, bandwidth_text, feedback_bandwidth, law_label, model_use_text

__all__ = [
    "ABLATIONS",
    "COLUMNS",
    "THRESHOLDS",
    "Comparison",
    "LawOutcome",
    "compare_laws",
    "comparison_rows",
    "comparison_console",
    "comparison_table",
    "write_comparison",
]

THRESHOLDS = (1e-3, 1e-5)
"""Errors [rad] whose first trial below is reported (worst joint's mean |e| after Ts)."""

MONOTONE_TOLERANCE = 0.01
""""Monotone" allows a rise of this fraction from one trial to the next (rounding at the floor)."""

ABLATIONS: dict[str, tuple[tuple[dict[str, Any], str], ...]] = {
    "realisable": (
        ({"gamma": 0.0}, "learning off: the nominal feedforward and the feedback on S only"),
        ({"feedforward": 0}, "feedforward off: model-free feedback, the model only in the update"),
    ),
}
"""Variants run right after their law whenever it is compared: (parameters over its own, what it removes)."""


def law_runs(laws: Sequence[str], *, ablations: bool = True) -> list[tuple[str, dict[str, Any]]]:
    """(law, parameter changes) to run: each law, then its :data:`ABLATIONS` when ``ablations``."""
    runs: list[tuple[str, dict[str, Any]]] = []
    for name in laws:
        runs.append((name, {}))
        if ablations:
            runs.extend((name, dict(change)) for change, _ in ABLATIONS.get(name, ()))
    return runs


def ablation_label(name: str, change: Mapping[str, Any]) -> str:
    """``realisable (gamma = 0)``: the law and the parameters its ablation changes."""
    return f"{name} ({', '.join(f'{k} = {v:g}' for k, v in change.items())})"


def config_for(config: ExperimentConfig, name: str, change: Mapping[str, Any]) -> ExperimentConfig:
    """The experiment with law ``name``, its parameters (from the config) changed by ``change``."""
    cfg = config.for_law(name)
    return replace(cfg, law_params={**cfg.law_params, **change}) if change else cfg


@dataclass
class LawOutcome:
    """One law's run in a comparison (JSON-ready lists: trials × joints).

    Attributes:
        law: registry name; params: the law's parameters; mae_after_ts, l2_error,
        linf_error, peak_torque, rms_torque: per trial and joint; trials_to: threshold →
        first trial (1-based) below it, or None; monotone_from_2: the worst joint's error
        never rises from trial 2 on; diverged: the divergence message, or None; wall_s:
        wall time of the run [s]; label: the table's row label; model_use: "none",
        "in the update" or "feedforward"; feedback_bandwidth: in-trial feedback bandwidth
        [rad/s] (None: no in-trial feedback); rho_model, rho_plant: per trial, max of the law's
        contraction factor with the controller's M̂ and with the plant's M (empty: no factor).

    """

    law: str
    params: dict[str, object]
    mae_after_ts: list[list[float]]
    l2_error: list[list[float]]
    linf_error: list[list[float]]
    peak_torque: list[list[float]]
    rms_torque: list[list[float]]
    trials_to: dict[str, int | None]
    monotone_from_2: bool
    diverged: str | None
    wall_s: float
    label: str = ""
    model_use: str = "n/a"
    feedback_bandwidth: float | None = None
    rho_model: list[float] = field(default_factory=list)
    rho_plant: list[float] = field(default_factory=list)
    result: ILCResult | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, object]:
        """Everything but the result itself."""
        out = asdict(self)
        out.pop("result")
        return out


@dataclass
class Comparison:
    """The outcomes of every compared law, in the order asked, with the shared setup."""

    outcomes: list[LawOutcome]
    setup: dict[str, object]
    notes: list[str]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready."""
        return {"setup": self.setup, "notes": self.notes, "laws": [o.to_dict() for o in self.outcomes]}

    def plot_error(self) -> Figure:
        """Worst joint's mean |e| after Ts against trial, log scale, one line per law (:func:`comparison_figure`)."""
        return comparison_figure(self)


def parse_laws(text: str) -> list[str]:
    """``"paper,arimoto"`` → names, each checked against the registry."""
    names = [x.strip() for x in text.split(",") if x.strip()]
    if not names:
        raise ConfigError(f"--laws names no law; registered laws are: {', '.join(LAWS)}")
    for name in names:
        if name not in LAWS:
            raise ConfigError(f"--laws: {name!r} is not a registered law; registered laws are: {', '.join(LAWS)}")
    if len(set(names)) != len(names):
        raise ConfigError(f"--laws names a law twice: {text!r}")
    return names


def _rho_columns(exp: Experiment, result: ILCResult) -> tuple[list[float], list[float]]:
    """Per trial, max ρ with the model's M̂ and with the plant's M (both empty when the law has none)."""
    model, plant = [], []
    for trial in result.trials:
        own = np.asarray(trial.rho, dtype=float)
        against = rho_against_plant(exp.law, exp.robot, exp.plant, trial)
        if against is None or not np.any(np.isfinite(own)):
            return [], []
        model.append(float(np.max(own)))
        plant.append(float(np.max(against)))
    return model, plant


def _outcome(name: str, result: ILCResult, diverged: str | None, wall: float, exp: Experiment) -> LawOutcome:
    mae, l2, linf, peak, rms = [], [], [], [], []
    for trial, metrics in zip(result.trials, result.metrics):
        dt = float(trial.t[1] - trial.t[0])
        late = trial.t >= metrics.transient_s - 1e-12
        mae.append(list(metrics.mae_after_ts))
        l2.append(np.sqrt(np.sum(trial.e**2, axis=0) * dt).tolist())
        linf.append(np.abs(trial.e).max(axis=0).tolist())
        if late.any():
            peak.append(np.abs(trial.u[late]).max(axis=0).tolist())
            rms.append(np.sqrt(np.mean(trial.u[late] ** 2, axis=0)).tolist())
        else:  # a trial no longer than the transient window: nothing after it (as in TrialMetrics)
            peak.append([math.nan] * trial.u.shape[1])
            rms.append([math.nan] * trial.u.shape[1])
    worst = np.array([max(row) for row in mae]) if mae else np.zeros(0)
    trials_to = {f"{thr:g}": (int(np.argmax(worst < thr)) + 1 if np.any(worst < thr) else None) for thr in THRESHOLDS}
    monotone = bool(len(worst) < 3 or np.all(worst[2:] <= worst[1:-1] * (1.0 + MONOTONE_TOLERANCE)))
    params = result.meta.get("law") or {}
    rho_model, rho_plant = _rho_columns(exp, result)
    return LawOutcome(
        name,
        dict(params),
        mae,
        l2,
        linf,
        peak,
        rms,
        trials_to,
        monotone and diverged is None,
        diverged,
        wall,
        law_label(name, exp.law),
        model_use_text(exp.law),
        feedback_bandwidth(exp.law),
        rho_model,
        rho_plant,
        result,
    )


def compare_laws(
    config: ExperimentConfig,
    laws: Sequence[str],
    *,
    progress: bool = True,
    on_result: Callable[[LawOutcome], None] | None = None,
    ablations: bool = True,
) -> Comparison:
    """Run every law in ``laws`` on the experiment of ``config`` (same robot, reference, states).

    ``ablations``: also run each law's :data:`ABLATIONS`, right after it.
    """
    outcomes: list[LawOutcome] = []
    notes: list[str] = []
    setup: dict[str, object] = {}

    def one(run: tuple[str, dict[str, Any]]) -> tuple[Experiment, LawOutcome]:
        name, change = run
        exp = build_experiment(config_for(config, name, change))
        start = time.perf_counter()
        diverged = None
        try:
            label = ablation_label(name, change) if change else name
            result = run_built(exp, progress=ProgressPrinter(f"{label} ") if progress else None)
        except DivergenceError as err:
            result = err.partial if err.partial is not None else ILCResult()
            diverged = str(err)
        outcome = _outcome(name, result, diverged, time.perf_counter() - start, exp)
        if change:
            outcome.label = ablation_label(name, change)
        return exp, outcome

    runs = list(law_runs(laws, ablations=ablations))
    # The runs share nothing: they overlap on the cores (app/parallel.py), their results are in order.
    for (name, change), (exp, outcome) in zip(runs, parallel_map(one, runs)):
        if not setup:
            setup = {
                "robot": exp.robot.name,
                "joint_names": exp.robot.joint_names,
                "trials": config.trials,
                "duration": config.duration,
                "dt": config.dt,
                "Ts": exp.surface.Ts,
                "seed": config.seed,
                "reference": exp.reference.to_dict() if hasattr(exp.reference, "to_dict") else repr(exp.reference),
                "disturbance": config.disturbance,
            }
            notes.extend(exp.notes[:1])
        if not change:
            notes.extend(f"{name}: {note}" for note in exp.notes[1:] if "gain" in note)
        outcomes.append(outcome)
        if on_result is not None:
            on_result(outcome)
    return Comparison(outcomes, setup, notes)


COLUMNS = (
    "law",
    "uses the model",
    "feedback bandwidth [rad/s]",
    "mean|e| after Ts, last trial [rad]",
    "‖e‖∞ last trial [rad]",
    "peak |u| after transient [N·m]",
    "RMS u after transient [N·m]",
    *(f"trials to {thr:g} rad" for thr in THRESHOLDS),
    f"monotone from trial 2 (±{MONOTONE_TOLERANCE:.0%})",
    "max ρ (model)",
    "max ρ (plant)",
)
"""The comparison table's columns (console and Markdown)."""


def _rho_text(values: list[float]) -> str:
    return f"{max(values):.4f}" if values else "—"


def comparison_rows(comparison: Comparison) -> list[list[str]]:
    """One row of cells per law (the columns of :data:`COLUMNS`): the last trial's figures (worst joint)."""
    rows = []
    for o in comparison.outcomes:
        law = [o.label or o.law, o.model_use, bandwidth_text(o.feedback_bandwidth)]
        rho = [_rho_text(o.rho_model), _rho_text(o.rho_plant)]
        if not o.mae_after_ts:
            rows.append([*law, "diverged in trial 1", "", "", "", "", "", "no", *rho])
            continue
        rows.append(
            [
                law[0] + (" (diverged)" if o.diverged else ""),
                *law[1:],
                _fmt(max(o.mae_after_ts[-1])),
                _fmt(max(o.linf_error[-1])),
                f"{max(o.peak_torque[-1]):.1f}",
                f"{max(o.rms_torque[-1]):.1f}",
                *(str(o.trials_to[f"{thr:g}"] or "never") for thr in THRESHOLDS),
                "yes" if o.monotone_from_2 else "no",
                *rho,
            ]
        )
    return rows


def comparison_table(comparison: Comparison) -> str:
    """Markdown: one row per law, the last trial's figures (worst joint) and trials to thresholds."""
    lines = ["| " + " | ".join(_cell(h) for h in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in comparison_rows(comparison)]
    return "\n".join(lines)


CONSOLE_COLUMNS = {
    "law": "law",
    "mean|e| after Ts, last trial [rad]": "final mean|e| [rad]",
    **{f"trials to {thr:g} rad": f"to {thr:g}" for thr in THRESHOLDS},
    "peak |u| after transient [N·m]": "peak|u| late [N·m]",
    "max ρ (plant)": "max ρ plant",
}
"""The terminal's columns (≤ 100 characters wide) and their short headings; compare.md has every column."""


def comparison_console(comparison: Comparison) -> str:
    """The comparison in the terminal: a few columns of the Markdown table, so it fits 100 columns."""
    from .report import plain_table

    picks = [COLUMNS.index(c) for c in CONSOLE_COLUMNS]
    rows = [[row[i] for i in picks] for row in comparison_rows(comparison)]
    return plain_table(list(CONSOLE_COLUMNS.values()), rows) + "\n(worst joint; every column in compare.md)"


def plot_comparison(comparison: Comparison, path: Path) -> Path:
    """:func:`comparison_figure` written to ``path`` (PNG)."""
    from .plots import save_figure

    return save_figure(comparison_figure(comparison), path)


def comparison_figure(comparison: Comparison) -> Figure:
    """Log-scale worst joint's mean |e| after Ts [rad] against trial, one line per law (labelled by law)."""
    from matplotlib.figure import Figure

    from .plots import _margins

    fig = Figure(figsize=(7, 4.2))
    ax = fig.subplots()
    for c, o in enumerate(comparison.outcomes):
        if not o.mae_after_ts:
            continue
        worst = [max(row) for row in o.mae_after_ts]
        ax.semilogy(
            range(1, len(worst) + 1), worst, marker="os^vD<>ph"[c % 9], color=f"C{c % 10}", label=o.label or o.law
        )
    for thr in THRESHOLDS:
        ax.axhline(thr, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("trial k")
    ax.set_ylabel("worst joint's mean |e| over [Ts, T] [rad]")
    ax.set_title(f"Laws compared on {comparison.setup.get('robot')} (same reference and initial states)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    _margins(fig)
    return fig


def comparison_section(comparison: Comparison) -> str:
    """The REPORT section: what was compared, the table, the laws' one-line summaries."""
    s = comparison.setup
    lines = [
        f"Same robot ({s.get('robot')}), reference, initial states (seed {s.get('seed')}) and disturbance "
        f"({s.get('disturbance')}) for every law; {s.get('trials')} trials of {s.get('duration')} s, Ts = "
        f"{s.get('Ts')} s. Worst joint shown; 'after transient' excludes the first seconds of each trial.",
        "",
        comparison_table(comparison),
        "",
    ]
    for name in dict.fromkeys(o.law for o in comparison.outcomes if o.law in LAWS):
        lines.append(f"- `{name}`: {LAWS[name].summary}")
        shown = {o.label for o in comparison.outcomes if o.law == name}
        for change, what in ABLATIONS.get(name, ()):
            if ablation_label(name, change) in shown:
                lines.append(f"  - `{ablation_label(name, change)}`: {what}")
    lines += [f"- {note}" for note in comparison.notes]
    return "\n".join(lines)


def write_comparison(comparison: Comparison, out: Path) -> list[Path]:
    """compare.json, compare.md (table), compare_error.png, REPORT.md into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    json_path = out / "compare.json"
    json_path.write_text(json.dumps(comparison.to_dict(), indent=2, default=str) + "\n", encoding="utf-8")
    table_path = out / "compare.md"
    table_path.write_text(comparison_table(comparison) + "\n", encoding="utf-8")
    figure = plot_comparison(comparison, out / "compare_error.png")
    report = out / "REPORT.md"
    report.write_text(
        "\n".join(
            [
                f"# Laws compared on {comparison.setup.get('robot')}",
                "",
                comparison_section(comparison),
                "",
                f"![{figure.stem}]({figure.name})",
                "",
            ]
        ),
        encoding="utf-8",
    )
    return [json_path, table_path, figure, report]
