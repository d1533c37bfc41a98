"""From a validated config to a finished, written-out learning run (``pdtilc run``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..disturbance import SinusoidDisturbance, paper_disturbance
from ..exceptions import ConfigError, ParameterError, ShapeError
from ..laws import LawContext, LearningLaw, law_from_params
from ..learning import ProgressPrinter, default_initial_states, paper_initial_states, run_ilc
from ..references import SinusoidReference, check_reference_limits, reference_class, sample_reference
from ..results import ILCResult
from ..robot import Robot, degenerate_limits, load_robot
from ..sim import DigitalSettings, Plant
from ..surface import PredefinedTimeSurface
from ..trial import TimeGrid
from .config import ExperimentConfig
from .plots import write_figures
from .report import CONSOLE_WIDTH, console_table, settling_verdict, write_report

__all__ = ["Experiment", "build_experiment", "run_experiment", "write_outputs"]

GAIN_SAMPLES = 400  # configurations along the reference used to size default gains


@dataclass
class Experiment:
    """Everything a run needs, resolved from a config (defaults filled in)."""

    config: ExperimentConfig
    robot: Robot
    reference: Any
    surface: PredefinedTimeSurface
    law: LearningLaw
    initial_states: np.ndarray
    disturbance: Callable[..., object] | None
    notes: list[str] = field(default_factory=list)
    digital: DigitalSettings | None = None
    plant: Plant | None = None


def _per_joint(values: tuple[float, ...] | None, n: int, key: str) -> np.ndarray | None:
    """One value per joint from 1 or n config entries."""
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

    flat, still = degenerate_limits(robot)
    if flat or still:
        notes.append(f"degenerate URDF limits (treated as absent): lower = upper on {flat}, zero velocity on {still}")
    reference = _build_reference(c, robot, notes)
    ref_n = len(np.atleast_1d(reference.position(0.0)))
    if ref_n != n:
        raise ConfigError(f"the reference has {ref_n} joints; the robot has {n}")
    if c.check_limits:
        margins = check_reference_limits(robot, reference, TimeGrid(c.duration, c.dt).times)
        peaks = {k: getattr(margins, k)[np.isfinite(getattr(margins, k))] for k in ("position", "velocity", "torque")}
        notes.append(
            "reference within the joint limits; its peak share of each (|q_d − mid-range| / half-range, "
            "|q̇_d| / v_max, |τ_d| / τ_max): "
            + ", ".join(f"{k} {v.max():.2f}" if v.size else f"{k} (no limit)" for k, v in peaks.items())
        )
    else:
        notes.append("reference limit check off (reference.check_limits = false)")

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

    digital_mode = c.mode == "digital"
    visited = _visited_configurations(reference, x0, c.duration)
    ctx = LawContext(
        robot,
        visited,
        tracked=visited[:GAIN_SAMPLES],
        dt=c.step,
        delay=c.digital_settings.sensor_delay + c.digital_settings.actuator_delay if digital_mode else 0,
        acceleration=c.digital_settings.acceleration if digital_mode else "difference",
        cutoff=c.digital_settings.cutoff,
    )
    law = law_from_params(c.law_type, c.law_params, ctx, path=c.law_path)
    if law.n != n:
        raise ConfigError(f"{c.law_path}: the gains are sized for {law.n} joints; the robot has {n}")
    notes.extend(ctx.notes)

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
    digital, plant = _digital_setup(c, robot, notes)
    return Experiment(c, robot, reference, surface, law, x0, disturbance, notes, digital, plant)


def _digital_setup(c: ExperimentConfig, robot: Robot, notes: list[str]) -> tuple[DigitalSettings | None, Plant | None]:
    """The digital settings (its typed section, with the run's seed) and the plant; (None, None) in ideal mode."""
    if c.mode != "digital":
        return None, None
    n = robot.nv
    if c.torque_limit is None:
        effort = robot.effort_limits
        limit = None if np.all(np.isinf(effort)) else tuple(float(x) for x in effort)
    elif isinstance(c.torque_limit, str):
        limit = None
    else:
        values = _per_joint(tuple(c.torque_limit), n, "actuators.torque_limit")
        assert values is not None
        limit = tuple(float(x) for x in values)
    try:
        digital = replace(c.digital_settings, torque_limit=limit, seed=c.seed)
        plant = c.plant.build(robot)
    except ParameterError as err:
        raise ConfigError(f"[plant]: {err}") from err
    s = c.digital_settings
    what = "plant RK4 steps" if c.plant.engine == "pinocchio" else f"MuJoCo {c.plant.integrator} steps"
    notes.append(
        f"digital mode: Tc = {s.period:g} s, {s.substeps} {what} per period, torque limit "
        f"{'none' if limit is None else [round(x, 4) for x in limit]} N·m, plant mass {plant.total_mass:.4g} kg "
        f"(model {robot.total_mass:.4g} kg)"
    )
    if c.plant.engine != "pinocchio":
        p = c.plant
        notes.append(
            f"plant: {plant.name}, friction {p.friction} N·m, damping {p.damping} N·m·s/rad, armature {p.armature} "
            "kg·m² (the controller's model has none)"
        )
    return digital, plant


def _build_reference(c: ExperimentConfig, robot: Robot, notes: list[str]) -> Any:
    """The ``[reference]`` of its ``type`` (the registry's ``from_params``), noting what was derived."""
    if c.reference_type == "sinusoid":
        keys = ("amplitude", "omega", "phase", "offset")
        params = c.reference_params
        reference = SinusoidReference.from_params(params, robot=robot)
        derived = [k for k in keys if k not in params]
        if derived and params["preset"] != "paper":
            notes.append(f"reference: {', '.join(derived)} derived from the joint limits: {reference.to_dict()}")
        return reference
    reference = reference_class(c.reference_type).from_params(c.reference_params, robot=robot, base_dir=c.base_dir())
    notes.append(f"reference: {c.reference_type} {reference!r}")
    return reference


def _visited_configurations(reference: Any, x0: np.ndarray, duration: float) -> np.ndarray:
    """Where a run goes: the reference over the trial, and from each q(0) straight to q_d(0)."""
    n = x0.shape[1] // 2
    qd, _, _ = sample_reference(reference, np.linspace(0.0, duration, GAIN_SAMPLES), n)
    start = reference.position(0.0)
    paths = [q0 + s * (start - q0) for q0 in x0[:, :n] for s in np.linspace(0.0, 1.0, 5)]
    return np.vstack([qd, np.array(paths)])


def run_built(
    exp: Experiment, *, progress: Callable[..., None] | None = None, resume: ILCResult | None = None
) -> ILCResult:
    """Run an experiment already built (defaults derived); the seed and config go into the metadata.

    ``resume``: the trials of an interrupted run of the same config, continued bit-identically.
    """
    result = run_ilc(
        exp.robot,
        exp.reference,
        exp.surface,
        exp.law,
        trials=exp.config.trials,
        duration=exp.config.duration,
        dt=exp.config.dt,
        initial_states=exp.initial_states,
        disturbance=exp.disturbance,
        progress=progress,
        engine=exp.config.engine,
        resume=resume,
        digital=exp.digital,
        plant=exp.plant,
    )
    result.meta["seed"] = exp.config.seed
    result.meta["config"] = exp.config.source_file
    return result


def run_experiment(
    config: ExperimentConfig,
    *,
    progress: Callable[..., None] | bool | None = True,
    resume: ILCResult | None = None,
) -> tuple[Experiment, ILCResult]:
    """Build and run; returns the experiment (with its derived defaults) and the result.

    ``resume``: the trials of an interrupted run of the same config, continued bit-identically.
    """
    exp = build_experiment(config)
    if progress is True:
        progress = ProgressPrinter(f"{exp.robot.name} ")
    return exp, run_built(exp, progress=progress or None, resume=resume)


def write_outputs(exp: Experiment, result: ILCResult, out: Path, *, html: bool = False) -> list[Path]:
    """Saved result, figures, REPORT.md (and trials.html) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    result.save(out / "run")
    label = exp.robot.name
    figures = write_figures(out, {label: result})
    written = [out / "run", *figures]
    sections = [
        ("Setup derived from the config", "\n".join(f"- {note}" for note in exp.notes)),
        ("Convergence condition", _convergence_line(exp, result)),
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
    """Console summary: derived defaults, per-trial table, ρ; lines wrapped to 100 columns (REPORT.md: whole)."""
    import textwrap

    def wrap(text: str) -> list[str]:
        return textwrap.wrap(text, CONSOLE_WIDTH, subsequent_indent="    ", break_on_hyphens=False) or [""]

    lines = [
        *(line for note in exp.notes for line in wrap(note)),
        "",
        console_table(result),
        "",
        *wrap(_convergence_line(exp, result)),
        *wrap("settling before Ts: " + settling_verdict(result).replace("**", "")),
    ]
    return "\n".join(lines)


def _convergence_line(exp: Experiment, result: ILCResult) -> str:
    """The law's contraction factor over the run, or why it has none."""
    law = exp.law
    rho = result.rho_max
    if not law.rho_label or not np.all(np.isfinite(rho)):
        return f"law {law.name!r} ({law.summary}): no pointwise contraction factor to report."
    top = float(np.max(rho))
    verdict = "< 1: the convergence condition holds" if top < 1 else "≥ 1: the convergence condition does NOT hold"
    return f"law {law.name!r}: max {law.rho_label} over every sample of every trial = {top:.4f} ({verdict})."
