"""``pdtilc dryrun CONFIG``: the controller at its period in wall-clock time against a simulated robot.

Two threads, as on a robot: the *plant* thread is the robot, ticking every Tc of wall-clock time; the
*controller* thread runs :meth:`Controller.step` on what the plant publishes. At tick i (wall time
t0 + i·Tc) the plant applies the command u_(i−1−da) over [t_(i−1), t_i) (ZOH, actuator delay da), if the
controller wrote it before the tick; else it is a **deadline miss** and the plant holds the last
command it applied (as a robot's drive does). It then publishes the measurement q_m(t_i) =
q(t_(i−ds)) + n_q (encoder quantisation, sensor delay ds, noise from the config's seed), which the
controller reads. The learning update (``end_trial``) runs between trials, the robot at rest.

Reported per trial: deadline misses, the controller's own overruns (step computation > Tc), the
step-time histogram and percentiles, the command latency (tick to command written), the
``end_trial`` time, and the learning curve (worst joint's mean |e| after Ts, measured and true).
Both threads share one Python interpreter (the GIL) and the machine: the figures measure this
machine under its present load, which is the point of a dry run.
"""

from __future__ import annotations

import json
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..controller import Controller
from ..sim.digital import DigitalSettings, draw_trial_noise, stage_disturbance
from ..sim.plant import PinocchioPlant, as_plant
from .config import ExperimentConfig
from .experiment import build_experiment

__all__ = ["DRYRUN_JSON", "HISTOGRAM_EDGES_US", "DryRun", "run_dryrun", "write_dryrun"]

DRYRUN_JSON = "dryrun.json"
HISTOGRAM_EDGES_US = (0, 25, 50, 75, 100, 150, 200, 300, 500, 750, 1000, 2000, 5000, 10000, math.inf)
"""Bin edges [µs] of the step-time histogram (the last bin is open)."""


@dataclass
class DryRun:
    """What a dry run measured (per trial lists, and the setup)."""

    setup: dict[str, Any]
    trials: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"setup": self.setup, "trials": self.trials}


def _histogram(seconds: np.ndarray) -> list[dict[str, object]]:
    us = seconds[np.isfinite(seconds)] * 1e6
    edges = np.array(HISTOGRAM_EDGES_US, dtype=float)
    counts, _ = np.histogram(us, bins=edges)
    return [
        {"from_us": float(a), "to_us": (None if math.isinf(b) else float(b)), "count": int(c)}
        for a, b, c in zip(edges[:-1], edges[1:], counts)
    ]


def _sleep_until(t: float) -> None:
    """Sleep until perf_counter() ≥ t (a short sleep, then a yield-spin for the last 0.2 ms)."""
    while True:
        left = t - time.perf_counter()
        if left <= 0:
            return
        time.sleep(left - 2e-4 if left > 3e-4 else 0)


def run_trial_wallclock(
    ctrl: Controller,
    plant: Any,
    x0: np.ndarray,
    settings: DigitalSettings,
    trial_index: int,
    *,
    disturbance: Callable[..., object] | None = None,
    on_tick: Callable[[int], None] | None = None,
    step: Callable[[Controller, float, np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> tuple[dict[str, Any], Any]:
    """One trial in wall-clock time (module docstring). Returns (figures, the controller's trial).

    ``step`` replaces ``ctrl.step`` (a test's slow controller); ``on_tick(i)`` is called by the plant.
    """
    plant = as_plant(plant)
    n, steps, tc = plant.nv, ctrl.grid.steps, ctrl.period
    noise = draw_trial_noise(settings, steps + 1, n, trial_index)
    d = stage_disturbance(settings, noise, disturbance, steps, tc, n)
    sub, ds, da = settings.substeps, settings.sensor_delay, settings.actuator_delay
    quant = 2.0 * math.pi / settings.encoder_counts if settings.encoder_counts else 0.0
    advance = plant.start_trial(tc, sub)
    commands = np.full((steps + 1, n), np.nan)
    written = np.full(steps + 1, np.nan)  # wall time each command was written [s]
    ticks = np.zeros(steps + 1)
    true_q, true_v = np.zeros((steps + 1, n)), np.zeros((steps + 1, n))
    measurements: queue.Queue[tuple[int, np.ndarray, np.ndarray] | None] = queue.Queue()
    misses = [0]
    errors: list[BaseException] = []
    do_step = step or (lambda c, t, q, v: c.step(t, q, v))

    def controller_thread() -> None:
        try:
            while True:
                item = measurements.get()
                if item is None:
                    return
                i, q, v = item
                commands[i] = do_step(ctrl, i * tc, q, v)
                written[i] = time.perf_counter()
        except BaseException as err:  # handed to the caller
            errors.append(err)

    worker = threading.Thread(target=controller_thread, name="pdtilc-controller", daemon=True)
    hold = np.zeros(n)
    q, v = x0[:n].copy(), x0[n:].copy()
    ctrl.start_trial()
    worker.start()
    t0 = time.perf_counter() + 2 * tc
    try:
        for i in range(steps + 1):
            _sleep_until(t0 + i * tc)
            ticks[i] = time.perf_counter()
            if errors:
                break
            if i > 0:
                j = i - 1 - da
                if j >= 0:
                    if math.isnan(written[i - 1]) or written[i - 1] > ticks[i]:
                        misses[0] += 1  # u_(i−1) was not there at tick i
                    if not np.isnan(written[j]) and written[j] <= ticks[i]:
                        hold = commands[j].copy()
                tau = np.clip(hold, -ctrl.torque_limit, ctrl.torque_limit)
                base = 2 * (i - 1) * sub
                q, v = advance(q, v, tau, d[base : base + 2 * sub + 1])
            true_q[i], true_v[i] = q, v
            k = max(i - ds, 0)
            qm = true_q[k] if not quant else np.round(true_q[k] / quant) * quant
            measurements.put((i, qm + noise.q[i], true_v[k] + noise.v[i]))
            if on_tick is not None:
                on_tick(i)
    finally:
        measurements.put(None)
        worker.join()
    if errors:
        raise errors[0]
    last = time.perf_counter() + tc
    if math.isnan(written[steps]) or written[steps] > last:
        misses[0] += 1
    step_times = ctrl.step_times.copy()
    overruns = ctrl.overruns
    start = time.perf_counter()
    trial = ctrl.end_trial()
    end_trial_ms = (time.perf_counter() - start) * 1e3
    latency = written - ticks
    fig = {
        "deadline_misses": misses[0],
        "controller_overruns": int(overruns),
        "steps": steps + 1,
        "step_p50_us": float(np.nanpercentile(step_times, 50) * 1e6),
        "step_p99_us": float(np.nanpercentile(step_times, 99) * 1e6),
        "step_max_us": float(np.nanmax(step_times) * 1e6),
        "latency_p50_us": float(np.nanpercentile(latency, 50) * 1e6),
        "latency_max_us": float(np.nanmax(latency) * 1e6),
        "tick_jitter_max_us": float(np.max(np.abs(ticks - (t0 + np.arange(steps + 1) * tc))) * 1e6),
        "end_trial_ms": end_trial_ms,
        "histogram": _histogram(step_times),
    }
    return fig, (trial, true_q)


def run_dryrun(
    config: ExperimentConfig,
    *,
    progress: Callable[[str], None] | None = None,
    bar: Callable[[int, int, int, int], None] | None = None,
) -> DryRun:
    """Run ``config.trials`` trials of the config's controller in wall-clock time (module docstring)."""
    exp = build_experiment(config)
    notes = list(exp.notes)
    digital = exp.digital
    if digital is None:
        digital = DigitalSettings(period=config.dt, seed=config.seed)
        notes.append(f"the config runs the ideal mode: the dry run uses a digital controller at Tc = {config.dt:g} s")
    plant = exp.plant if exp.plant is not None else PinocchioPlant(exp.robot)
    ctrl = digital.controller(exp.robot, exp.reference, exp.surface, exp.law, config.duration)
    x0 = np.asarray(exp.initial_states[0], dtype=float)
    ts = exp.surface.Ts
    result = DryRun(
        setup={
            "robot": exp.robot.name,
            "plant": plant.name,
            "law": exp.law.to_dict(),
            "interface": ctrl.interface,
            "period_s": ctrl.period,
            "duration_s": config.duration,
            "trials": config.trials,
            "Ts_s": ts,
            "digital": digital.to_dict(),
            "notes": notes,
            "machine": "this machine, shared by whatever else runs on it",
        }
    )

    for k in range(1, config.trials + 1):
        x = x0 if k - 1 >= len(exp.initial_states) else np.asarray(exp.initial_states[k - 1], dtype=float)
        on_tick = None
        if bar is not None:
            every = max(1, ctrl.samples // 50)

            def on_tick(i: int, k: int = k, every: int = every) -> None:
                if i % every == 0 or i == ctrl.samples - 1:
                    bar(k, config.trials, i + 1, ctrl.samples)

        fig, (trial, true_q) = run_trial_wallclock(
            ctrl, plant, x, digital, k, disturbance=exp.disturbance, on_tick=on_tick
        )
        after = trial.t >= ts
        fig["trial"] = k
        fig["mae_after_ts_rad"] = float(np.abs(trial.e[after]).mean(axis=0).max()) if after.any() else None
        true_e = true_q - ctrl._qd
        fig["true_mae_after_ts_rad"] = float(np.abs(true_e[after]).mean(axis=0).max()) if after.any() else None
        result.trials.append(fig)
        if progress is not None:
            progress(trial_line(fig))
    return result


def trial_line(fig: dict[str, Any]) -> str:
    """One line per trial."""
    mae = fig["mae_after_ts_rad"]
    return (
        f"trial {fig['trial']}: {fig['deadline_misses']} deadline misses of {fig['steps']} steps, "
        f"{fig['controller_overruns']} overruns; step p50 {fig['step_p50_us']:.0f} µs, "
        f"p99 {fig['step_p99_us']:.0f} µs, "
        f"max {fig['step_max_us']:.0f} µs; end_trial {fig['end_trial_ms']:.0f} ms; mean |e| after Ts = "
        + ("—" if mae is None else f"{mae:.2e} rad")
    )


def summary(run: DryRun) -> str:
    """The console summary: the per-trial lines and the last trial's histogram."""
    s = run.setup
    lines = [
        f"dry run: {s['robot']} on {s['plant']}, {s['interface']} interface, Tc = {s['period_s'] * 1e3:g} ms, "
        f"{s['trials']} trials of {s['duration_s']:g} s in wall-clock time",
        *(trial_line(f) for f in run.trials),
    ]
    total = sum(f["deadline_misses"] for f in run.trials)
    steps = sum(f["steps"] for f in run.trials)
    lines.append(f"deadline misses: {total} of {steps} steps ({100.0 * total / max(steps, 1):.3g} %)")
    if run.trials:
        hist = run.trials[-1]["histogram"]
        top = max(1, max(h["count"] for h in hist))
        lines.append("step time histogram (last trial):")
        for h in hist:
            label = f"{h['from_us']:>6.0f}–{'' if h['to_us'] is None else format(h['to_us'], '.0f'):<6} µs"
            lines.append(f"  {label} {'#' * round(40 * h['count'] / top):<40} {h['count']}")
    return "\n".join(lines)


def write_dryrun(run: DryRun, folder: Path) -> list[Path]:
    """dryrun.json and DRYRUN.md into ``folder``."""
    js = folder / DRYRUN_JSON
    js.write_text(json.dumps(run.to_dict(), indent=2) + "\n", encoding="utf-8")
    md = folder / "DRYRUN.md"
    md.write_text("# pdtilc dryrun\n\n```\n" + summary(run) + "\n```\n", encoding="utf-8")
    return [js, md]


def progress_bar(stream: Any = None) -> Callable[[int, int, int, int], None]:
    """A one-line progress bar on stderr: trial k of K, step i of N."""
    out = stream if stream is not None else sys.stderr

    def draw(k: int, trials: int, i: int, samples: int) -> None:
        frac = i / samples
        out.write(f"\r[{'#' * int(30 * frac):<30}] trial {k}/{trials} {100 * frac:5.1f} %")
        if i == samples:
            out.write("\n")
        out.flush()

    return draw
