"""From a validated config to a finished, written-out learning run (``pdtilc run``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..defaults import default_gains, default_initial_states, default_reference
from ..disturbance import SinusoidDisturbance, paper_disturbance
from ..exceptions import ConfigError, PdtilcError, ShapeError
from ..laws import PDTypeILC
from ..learning import ProgressPrinter, paper_initial_states, run_ilc
from ..reference import SinusoidReference, sample_reference
from ..results import ILCResult
from ..robot import Robot, load_robot
from ..surface import PredefinedTimeSurface
from .config import ExperimentConfig
from .plots import write_figures
from .report import console_table, settling_verdict, write_report

__all__ = ["Experiment", "build_experiment", "run_experiment", "write_outputs"]

GAIN_SAMPLES = 400  # configurations along the reference used to size default gains


@dataclass
class Experiment:
    """Everything a run needs, resolved from a config (defaults filled in)."""

    config: ExperimentConfig
    robot: Robot
    reference: SinusoidReference
    surface: PredefinedTimeSurface
    law: PDTypeILC
    initial_states: np.ndarray
    disturbance: Callable[..., object] | None
    notes: list[str] = field(default_factory=list)


def _per_joint(values: tuple[float, ...] | None, n: int, key: str) -> np.ndarray | None:
    if values is None:
        return None
    if len(values) not in (1, n):
        raise ConfigError(f"{key} has {len(values)} entries; the robot has {n} joints (give 1 or {n})")
    return np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()


def build_experiment(config: ExperimentConfig) -> Experiment:
    """Load the robot and derive every default the config leaves open."""
    c = config
    robot = load_robot(c.robot_source(), locked_joints=c.locked_joints, gravity=c.gravity)
    n = robot.nv
    notes = [f"robot {robot.name!r}: {n} joints {robot.joint_names}, total mass {robot.total_mass:.3f} kg"]
    if robot.locked_joints:
        notes.append(f"locked joints: {robot.locked_joints}")

    if c.reference_preset == "paper":
        if n != 2:
            raise ConfigError(f"reference.preset = 'paper' is the 2-joint [sin 3t, cos 3t]; robot has {n} joints")
        reference = SinusoidReference.paper()
    else:
        base = default_reference(robot, amplitude_fraction=c.amplitude_fraction, speed_fraction=c.speed_fraction)
        parts = {k: _per_joint(getattr(c, k), n, f"reference.{k}") for k in ("amplitude", "omega", "phase", "offset")}
        reference = SinusoidReference(**{k: (v if v is not None else getattr(base, k)) for k, v in parts.items()})
        derived = [k for k, v in parts.items() if v is None]
        if derived:
            shown = ", ".join(f"{k} = [{', '.join(f'{x:.4g}' for x in v)}]" for k, v in reference.to_dict().items())
            notes.append(f"reference: {', '.join(derived)} derived from the joint limits: {shown}")
    if reference.n != n:
        raise ConfigError(f"the reference has {reference.n} joints; the robot has {n}")

    Ts = c.Ts if c.Ts is not None else 0.4 * c.duration
    if c.Ts is None:
        notes.append(f"surface.Ts = 0.4·duration = {Ts:g} s")
    surface = PredefinedTimeSurface(Ts=Ts, lam=c.lam, a=c.a, b=c.b, alpha=c.alpha, t_delta=c.t_delta, eps=c.eps)

    if c.initial_mode == "explicit":
        x0 = np.asarray(c.initial_states, dtype=float)
        if x0.shape != (c.trials, 2 * n):
            raise ConfigError(
                f"initial_state.states must be {c.trials} rows of {2 * n} numbers (q then v); got shape {x0.shape}"
            )
    elif c.initial_mode == "paper":
        x0 = paper_initial_states(c.trials, n, c.seed, spread=c.spread)
    else:
        x0 = default_initial_states(
            robot,
            c.trials,
            center=reference.position(0.0),
            position_fraction=c.position_fraction,
            velocity_fraction=c.velocity_fraction,
            seed=c.seed,
        )

    if c.H1 is not None:
        try:
            law = PDTypeILC(c.H1, c.H2)
        except PdtilcError as err:
            raise ConfigError(f"gains: {err}") from err
        if law.n != n:
            raise ConfigError(f"gains.H1/H2 are sized for {law.n} joints; the robot has {n}")
    else:
        law = default_gains(robot, _visited_configurations(reference, x0, c.duration), margin=c.margin, rate=c.rate)
        notes.append(
            f"gains derived from M(q) (margin {c.margin:g}: every eigenvalue of M⁻¹·H2 ≥ 2·margin = "
            f"{2 * c.margin:g} at the sampled configurations, so ρ ≤ 1/{2 * c.margin - 1:g} = "
            f"{1 / (2 * c.margin - 1):.4f} there; rate {c.rate:g} 1/s): "
            f"H2 = diag({', '.join(f'{x:.4g}' for x in np.diag(law.H2))}), H1 = {c.rate:g}·H2"
        )

    disturbance: Callable[..., object] | None
    if c.disturbance == "paper":
        if n != 2:
            raise ConfigError(f"disturbance.type = 'paper' is 2 torques; the robot has {n} joints")
        disturbance = paper_disturbance
    elif c.disturbance == "sinusoid":
        try:
            disturbance = SinusoidDisturbance(
                c.disturbance_amplitude, c.disturbance_omega or (1.0,), c.disturbance_offset or (0.0,), n=n
            )
        except ShapeError as err:
            raise ConfigError(f"disturbance: {err}") from err
    else:
        disturbance = None
    return Experiment(c, robot, reference, surface, law, x0, disturbance, notes)


def _visited_configurations(reference: SinusoidReference, x0: np.ndarray, duration: float) -> np.ndarray:
    """Where a run goes: the reference over the trial, and from each q(0) straight to q_d(0)."""
    n = reference.n
    qd, _, _ = sample_reference(reference, np.linspace(0.0, duration, GAIN_SAMPLES), n)
    start = reference.position(0.0)
    paths = [q0 + s * (start - q0) for q0 in x0[:, :n] for s in np.linspace(0.0, 1.0, 5)]
    return np.vstack([qd, np.array(paths)])


def run_experiment(
    config: ExperimentConfig, *, progress: Callable[..., None] | bool | None = True
) -> tuple[Experiment, ILCResult]:
    """Build and run; returns the experiment (with its derived defaults) and the result."""
    exp = build_experiment(config)
    if progress is True:
        progress = ProgressPrinter(f"{exp.robot.name} ")
    result = run_ilc(
        exp.robot,
        exp.reference,
        exp.surface,
        exp.law,
        trials=config.trials,
        duration=config.duration,
        dt=config.dt,
        initial_states=exp.initial_states,
        disturbance=exp.disturbance,
        progress=progress,
        engine=config.engine,
    )
    result.meta["seed"] = config.seed
    result.meta["config"] = config.source_file
    return exp, result


def write_outputs(exp: Experiment, result: ILCResult, out: Path, *, html: bool = False) -> list[Path]:
    """Saved result, figures, REPORT.md (and trials.html) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    result.save(out / "run")
    label = exp.robot.name
    figures = write_figures(out, {label: result})
    written = [out / "run", *figures]
    rho = float(np.max(result.rho_max))
    sections = [
        ("Setup derived from the config", "\n".join(f"- {note}" for note in exp.notes)),
        (
            "Convergence condition",
            f"max ρ((I − M⁻¹·H2)⁻¹) over every sample of every trial: {rho:.4f} "
            f"({'< 1: Theorem 3 holds' if rho < 1 else '≥ 1: Theorem 3 does NOT hold'}).",
        ),
        ("Settling against the predefined time", settling_verdict(result)),
    ]
    if html:
        from .visualize import export_html

        written.append(export_html({label: result}, out / "trials.html", robot=exp.robot))
    written.append(
        write_report(
            out / "REPORT.md",
            f"Predefined-time PD-type ILC on {label}",
            {label: result},
            sections=sections,
            figures=figures,
        )
    )
    return written


def summary(exp: Experiment, result: ILCResult) -> str:
    """Console summary: derived defaults, per-trial table, ρ."""
    lines = [
        *exp.notes,
        "",
        console_table(result),
        "",
        f"max ρ((I − M⁻¹·H2)⁻¹) = {float(np.max(result.rho_max)):.4f} (Theorem 3 needs < 1)",
        "settling before Ts: " + settling_verdict(result).replace("**", ""),
    ]
    return "\n".join(lines)
