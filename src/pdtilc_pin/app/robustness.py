"""``pdtilc robustness``: does a law survive a digital implementation? A scenario × law table.

Scenarios, each a change of the experiment's config (the "+" ones on top of "digital + noise"):

- ``ideal``: the exact algebraic loop (the paper's setting);
- ``digital``: Tc = ``[controller] period``, ZOH, q̈ from a backward difference (defaults);
- ``digital + noise``: noise_q = noise_v = 1e-4;
- ``+ 1 sample delay``, ``+ 2 samples delay``: sensor delay;
- ``+ saturation 80 %``: torque limit at 80 % of the peak inverse-dynamics torque along q_d;
- ``+ 20 % payload``: a point mass of 20 % of the robot's mass at the end effector;
- ``+ non-repetitive d``: a random sinusoid per joint, new every trial, of 5 % of the mean peak
  inverse-dynamics torque;
- ``MuJoCo plant``, ``MuJoCo + friction 1 N·m + damping 0.5``: the digital mode on MuJoCo's model of the
  same URDF, without and with Coulomb friction 1 N·m and damping 0.5 N·m·s/rad per joint
  (``[plant] engine = "mujoco"``, needs the ``mujoco`` extra).

Per cell: how the law uses the model (none, in the update, feedforward) and its in-trial feedback
bandwidth [rad/s]; converged (every joint's mean |e| after Ts below ``tol`` at the last trial, no
divergence), the final error (max over joints of the last trial's mean |e| after Ts), the first
trial from which every joint stays below ``tol``, the last trial's peak |u| after the transient, and
the law's contraction factor ρ (max over every trial) with the controller's model M̂ and with the
plant's M (they differ in the payload scenario: :func:`pdtilc_pin.metrics.rho_against_plant`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import DivergenceError, ParameterError
from ..laws import LAWS
from ..metrics import rho_against_plant
from ..sim import PlantSettings
from .compare import ablation_label, config_for, law_runs
from .config import ExperimentConfig
from .experiment import build_experiment, run_built
from .parallel import parallel_imap
from .report import bandwidth_text, feedback_bandwidth, law_label, model_use_text

__all__ = [
    "CONVERGED_TOL",
    "SCENARIOS",
    "RobustnessRow",
    "robustness_console",
    "robustness_table",
    "run_robustness",
    "write_robustness",
]

CONVERGED_TOL = 1e-3
"""mean |e| after Ts [rad] below which a joint counts as converged."""
NOISE = 1e-4
"""Sensor noise of the noisy scenarios: std on q [rad] and q̇ [rad/s]."""


@dataclass(frozen=True)
class Scenario:
    """A named change of the config; ``needs`` gets the peak inverse-dynamics torque and the robot's mass."""

    name: str
    change: Callable[[np.ndarray, float], dict[str, Any]]


def _noisy(**extra: Any) -> Callable[[np.ndarray, float], dict[str, Any]]:
    return lambda peak, mass: {"mode": "digital", "noise_q": NOISE, "noise_v": NOISE, **extra}


SCENARIOS: tuple[Scenario, ...] = (
    Scenario("ideal", lambda peak, mass: {"mode": "ideal"}),
    Scenario("digital", lambda peak, mass: {"mode": "digital"}),
    Scenario("digital + noise", _noisy()),
    Scenario("+ 1 sample delay", _noisy(sensor_delay=1)),
    Scenario("+ 2 samples delay", _noisy(sensor_delay=2)),
    Scenario(
        "+ saturation 80 %",
        lambda peak, mass: {**_noisy()(peak, mass), "torque_limit": tuple(float(x) for x in 0.8 * peak)},
    ),
    Scenario("+ 20 % payload", lambda peak, mass: {**_noisy()(peak, mass), "payload": 0.2 * mass}),
    Scenario(
        "+ non-repetitive d", lambda peak, mass: {**_noisy()(peak, mass), "nonrepetitive": 0.05 * float(peak.mean())}
    ),
    Scenario("MuJoCo plant", lambda peak, mass: {"mode": "digital", "plant": PlantSettings(engine="mujoco")}),
    Scenario(
        "MuJoCo + friction 1 N·m + damping 0.5",
        lambda peak, mass: {"mode": "digital", "plant": PlantSettings(engine="mujoco", friction=1.0, damping=0.5)},
    ),
)


@dataclass(frozen=True)
class RobustnessRow:
    """One cell of the table (JSON-ready).

    ``label``: the row's law label; ``model_use``: none / in the update / feedforward;
    ``feedback_bandwidth``: [rad/s], None without in-trial feedback; ``rho_model``, ``rho_plant``:
    max over every trial of the law's contraction factor with M̂ and with the plant's M (NaN: none);
    ``refused``: the law does not run in this scenario (``note`` says why).
    """

    scenario: str
    law: str
    converged: bool
    diverged_at_trial: int | None
    final_error: float
    trials_to_tol: int | None
    peak_torque: float
    note: str = ""
    label: str = ""
    model_use: str = "n/a"
    feedback_bandwidth: float | None = None
    rho_model: float = math.nan
    rho_plant: float = math.nan
    refused: bool = False


def peak_inverse_dynamics(config: ExperimentConfig) -> tuple[np.ndarray, float]:
    """max_t |M(q_d)·q̈_d + h(q_d, q̇_d)| per joint [N·m] along the reference, and the robot's mass [kg]."""
    exp = build_experiment(config)
    t = np.linspace(0.0, config.duration, 2001)
    from ..references import sample_reference

    qd, vd, ad = sample_reference(exp.reference, t, exp.robot.nv)
    tau = np.array([exp.robot.inverse_dynamics(q, v, a) for q, v, a in zip(qd, vd, ad)])
    return np.abs(tau).max(axis=0), exp.robot.total_mass


def run_robustness(
    config: ExperimentConfig,
    *,
    laws: tuple[str, ...] | None = None,
    scenarios: tuple[Scenario, ...] = SCENARIOS,
    progress: Callable[[str], None] | None = None,
    ablations: bool = True,
) -> list[RobustnessRow]:
    """Run every scenario × law (default: every registered law, each with its ablations) and return the cells."""
    names = tuple(laws) if laws else tuple(LAWS)
    peak, mass = peak_inverse_dynamics(config)

    cells = [
        (
            scenario.name,
            name,
            config_for(config, name, change).with_overrides(**scenario.change(peak, mass)),
            ablation_label(name, change) if change else None,
        )
        for scenario in scenarios
        for name, change in law_runs(names, ablations=ablations)
    ]
    # The cells share nothing: they all overlap on the cores (app/parallel.py); the rows, and the
    # progress lines under each scenario's heading, come in order as soon as those before are done.
    rows: list[RobustnessRow] = []
    for row in parallel_imap(lambda cell: _cell(*cell), cells):
        if progress is not None:
            if not rows or rows[-1].scenario != row.scenario:
                progress(f"== {row.scenario}")
            progress(_line(row))
        rows.append(row)
    return rows


def _cell(scenario: str, law: str, cfg: ExperimentConfig, label: str | None = None) -> RobustnessRow:
    exp = build_experiment(cfg)
    described: dict[str, Any] = {
        "label": label or law_label(law, exp.law),
        "model_use": model_use_text(exp.law),
        "feedback_bandwidth": feedback_bandwidth(exp.law),
    }
    try:
        result = run_built(exp, progress=None)
    except DivergenceError as err:
        return RobustnessRow(
            scenario, law, False, err.trial, math.inf, None, math.nan, str(err).split(":")[0], **described
        )
    except ParameterError as err:  # the law refuses this scenario before its first update (it says why)
        return RobustnessRow(scenario, law, False, None, math.nan, None, math.nan, str(err), refused=True, **described)
    rho_model, rho_plant = math.nan, math.nan
    for trial in result.trials:
        against = rho_against_plant(exp.law, exp.robot, exp.plant, trial)
        if against is not None and np.any(np.isfinite(trial.rho)):
            rho_model = float(np.nanmax([rho_model, np.nanmax(trial.rho)]))
            rho_plant = float(np.nanmax([rho_plant, np.nanmax(against)]))
    mae = result.mae_after_ts
    below = np.all(mae < CONVERGED_TOL, axis=1)
    first = next((k + 1 for k in range(len(below)) if below[k:].all()), None)
    peak = result.peak_torque_after_transient[-1]
    return RobustnessRow(
        scenario,
        law,
        bool(below[-1]),
        None,
        float(mae[-1].max()),
        first,
        float(np.nanmax(peak)) if np.any(np.isfinite(peak)) else math.nan,
        rho_model=rho_model,
        rho_plant=rho_plant,
        **described,
    )


def _rho_text(value: float) -> str:
    return f"{value:.4f}" if math.isfinite(value) else "—"


def _line(row: RobustnessRow) -> str:
    """One progress line per law, under its scenario's heading, within 100 characters (the rest is in the table)."""
    law = f"  {row.label or row.law:<28}"
    if row.diverged_at_trial is not None:
        return f"{law} diverged in trial {row.diverged_at_trial}"
    if row.refused:
        return f"{law} refused (the reason is in the JSON)"
    return (
        f"{law} {'converged' if row.converged else 'not converged':<13} final {row.final_error:.2e} rad, "
        f"to 1e-3 rad: {row.trials_to_tol or '—'}, peak {row.peak_torque:.4g} N·m"
    )


TABLE_HEAD = (
    "| scenario | law | uses the model | feedback bandwidth [rad/s] | converged | final mean \\|e\\| after Ts [rad] "
    "| trials to 1e-3 rad | peak \\|u\\| [N·m] | max ρ (model) | max ρ (plant) |"
)


def robustness_table(rows: list[RobustnessRow]) -> str:
    """A Markdown table, one line per scenario × law."""
    lines = [TABLE_HEAD, "|" + "---|" * TABLE_HEAD.count(" | ") + "---|"]
    for r in rows:
        law = f"| {r.scenario} | {r.label or r.law} | {r.model_use} | {bandwidth_text(r.feedback_bandwidth)} |"
        if r.diverged_at_trial is not None:
            lines.append(f"{law} diverged (trial {r.diverged_at_trial}) | — | — | — | — | — |")
            continue
        if r.refused:
            lines.append(f"{law} refused (see JSON) | — | — | — | — | — |")
            continue
        lines.append(
            f"{law} {'yes' if r.converged else 'no'} | {r.final_error:.2e} | "
            f"{r.trials_to_tol if r.trials_to_tol is not None else '—'} | {r.peak_torque:.4g} | "
            f"{_rho_text(r.rho_model)} | {_rho_text(r.rho_plant)} |"
        )
    return "\n".join(lines)


def robustness_console(rows: list[RobustnessRow]) -> str:
    """The table in the terminal: one block per scenario, a few columns, at most 100 characters wide."""
    from .report import plain_table

    blocks = []
    for scenario in dict.fromkeys(r.scenario for r in rows):
        cells = []
        for r in (r for r in rows if r.scenario == scenario):
            if r.diverged_at_trial is not None or r.refused:
                outcome = f"diverged (trial {r.diverged_at_trial})" if r.diverged_at_trial is not None else "refused"
                cells.append([r.label or r.law, outcome, "—", "—", "—", "—"])
                continue
            cells.append(
                [
                    r.label or r.law,
                    "yes" if r.converged else "no",
                    f"{r.final_error:.2e}",
                    str(r.trials_to_tol) if r.trials_to_tol is not None else "—",
                    f"{r.peak_torque:.4g}",
                    _rho_text(r.rho_plant),
                ]
            )
        head = ["law", "converged", "final [rad]", f"to {CONVERGED_TOL:g}", "peak|u| [N·m]", "max ρ plant"]
        blocks.append(f"{scenario}\n" + plain_table(head, cells))
    return "\n\n".join(blocks) + "\n(every column in robustness.md)"


def write_robustness(rows: list[RobustnessRow], out: Path, *, meta: dict[str, Any] | None = None) -> list[Path]:
    """``robustness.json``, ``robustness.md`` and ``robustness.png`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    doc = {"meta": meta or {}, "tol": CONVERGED_TOL, "rows": [_jsonable(r) for r in rows]}
    paths = [out / "robustness.json", out / "robustness.md", out / "robustness.png"]
    paths[0].write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    paths[1].write_text(robustness_table(rows) + "\n", encoding="utf-8")
    _figure(rows, paths[2])
    return paths


def _jsonable(row: RobustnessRow) -> dict[str, Any]:
    d = dict(row.__dict__)
    for k in ("final_error", "peak_torque", "rho_model", "rho_plant"):
        if not math.isfinite(d[k]):
            d[k] = str(d[k])
    return d


def _figure(rows: list[RobustnessRow], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(r.scenario for r in rows))
    labels = list(dict.fromkeys(r.label or r.law for r in rows))
    laws = labels
    grid = np.full((len(scenarios), len(laws)), np.nan)
    for r in rows:
        if r.refused:
            continue
        value = 1.0 if r.diverged_at_trial is not None else min(r.final_error, 1.0)
        grid[scenarios.index(r.scenario), laws.index(r.label or r.law)] = math.log10(max(value, 1e-9))
    fig, ax = plt.subplots(figsize=(1.6 * len(laws) + 3, 0.5 * len(scenarios) + 1.5))
    im = ax.imshow(grid, cmap="RdYlGn_r", vmin=-6, vmax=0, aspect="auto")
    ax.set_xticks(range(len(laws)), labels, rotation=30, ha="right")
    ax.set_yticks(range(len(scenarios)), scenarios)
    for r in rows:
        i, j = scenarios.index(r.scenario), laws.index(r.label or r.law)
        text = "refused" if r.refused else "diverged" if r.diverged_at_trial is not None else f"{r.final_error:.1e}"
        ax.text(j, i, text, ha="center", va="center", fontsize=8)
    fig.colorbar(im, ax=ax, label="log10 final mean |e| after Ts [rad] (diverged = 0)")
    ax.set_title("Does the law survive a digital implementation?")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report_section(rows: list[RobustnessRow]) -> tuple[str, str]:
    """The REPORT.md section "Does the method survive a digital implementation?"."""
    paper_digital = [r for r in rows if r.law == "paper" and r.scenario != "ideal"]
    diverged = all(r.diverged_at_trial is not None for r in paper_digital)
    text = (
        "The paper's law feeds the current q̈ back with gain H2 (positive feedback on S); a sampled controller knows "
        "q̈ only from past samples, which makes a neutral-type delay loop with roots Re s = ln(μ)/Tc for "
        "μ = eig(M⁻¹·H2) > 2: "
        + (
            "every digital run below stops in trial 1 (the digital mode checks |μ| > 1 before a trial; simulated "
            "anyway, the trial leaves the divergence bound within 2 ms). "
            if diverged
            else "see its rows below. "
        )
        + "The `realisable` law keeps the surface and its predefined time and learns between trials instead "
        "(docs/digital.md).\n\n" + robustness_table(rows)
    )
    return "Does the method survive a digital implementation?", text
