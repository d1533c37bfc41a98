"""The Controller's cost at 1 kHz: its step (Python and compiled, UR5 and Panda, per law) and end_trial
(the learning update of a 10 s trial on UR5, per law). Writes benchmarks/controller.json.

    python benchmarks/bench_controller.py                      # every law; 10^6 compiled steps per law and arm
    python benchmarks/bench_controller.py --laws realisable --steps 100000 --python-steps 10000

A step is timed as a user's loop pays it: ``time.perf_counter_ns`` around the Python call
``ctrl.step(t, q, v)`` (argument passing, the returned array and the timer's own two calls
included), with q, q̇ the reference's rows. The compiled step runs ``--steps`` steps (trials of
``--duration`` s, back to back, without learning), the Python step ``--python-steps`` (it is about
20× slower). Goals (issue 22): compiled p50 ≤ 5 µs, p99 ≤ 20 µs, max ≤ 200 µs; end_trial ≤ 50 ms.
The machine is shared: the load average is recorded beside the figures; end_trial is the median of
``--repeats`` calls after the first (the first also pays imports; it is reported separately).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

import pdtilc_pin as p
from pdtilc_pin.controller import Controller
from pdtilc_pin.laws import LawContext, LearningLaw, law_from_params

OUT = Path(__file__).resolve().parent / "controller.json"
GOALS = {"step_p50_us": 5.0, "step_p99_us": 20.0, "step_max_us": 200.0, "end_trial_s": 0.05}


def _reference(n: int) -> p.SinusoidReference:
    return p.SinusoidReference(amplitude=[0.3] * n, omega=[1.0] * n, offset=0.2)


def _law(robot: p.Robot, name: str) -> LearningLaw:
    """The registry's law with its default gains (derived from the arm: seconds for some laws)."""
    return law_from_params(name, {}, LawContext(robot, np.atleast_2d(_reference(robot.nv).position(0.0))))


def _controller(robot: p.Robot, law: LearningLaw, duration: float, engine: str) -> Controller:
    reference = _reference(robot.nv)
    return Controller(
        robot,
        reference,
        p.PredefinedTimeSurface(Ts=4.0),
        copy.deepcopy(law),
        period=1e-3,
        duration=duration,
        engine=engine,
    )


def _step_times(ctrl: Controller, steps: int) -> np.ndarray:
    """``steps`` step durations [ns], trials back to back (started again, not learned)."""
    out = np.empty(steps, dtype=np.int64)
    qd, vd, tc, clock, done = ctrl._qd, ctrl._vd, ctrl.period, time.perf_counter_ns, 0
    while done < steps:
        ctrl.start_trial()
        step = ctrl.step
        for i in range(min(ctrl.samples, steps - done)):
            q, v, t = qd[i], vd[i], i * tc
            t0 = clock()
            step(t, q, v)
            out[done] = clock() - t0
            done += 1
    return out


def _figures(ns: np.ndarray) -> dict[str, float]:
    us = ns / 1e3
    return {
        "steps": int(len(us)),
        "step_p50_us": float(np.percentile(us, 50)),
        "step_p99_us": float(np.percentile(us, 99)),
        "step_max_us": float(us.max()),
        "steps_over_200us": int(np.count_nonzero(us > 200.0)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--laws", nargs="*", default=None)
    ap.add_argument("--arms", nargs="*", default=["ur5", "panda"])
    ap.add_argument("--steps", type=int, default=1_000_000, help="compiled steps per law and arm")
    ap.add_argument("--python-steps", type=int, default=20_000, help="Python steps per law and arm")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--skip-end-trial", action="store_true")
    args = ap.parse_args()
    names = args.laws or list(p.LAWS)
    out: dict[str, object] = {
        "period_s": 1e-3,
        "duration_s": args.duration,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, shared by other work",
        "load_average_at_start": list(os.getloadavg()),
        "command": "python benchmarks/bench_controller.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k in ("steps", "python_steps")),
        "goals": GOALS,
        "step": {},
        "end_trial_robot": "ur5",
        "laws": {},
    }
    built: dict[tuple[str, str], LearningLaw] = {}
    for arm in args.arms:
        robot = p.load_robot(arm)
        rows: dict[str, object] = {}
        for name in names:
            row = {}
            law = built[arm, name] = _law(robot, name)
            for engine, steps in (("compiled", args.steps), ("python", args.python_steps)):
                ctrl = _controller(robot, law, args.duration, engine)
                assert ctrl.engine == engine
                _step_times(ctrl, min(steps, 2000))  # warm up
                row[engine] = _figures(_step_times(ctrl, steps))
            row["load_average"] = list(os.getloadavg())
            rows[name] = row
            c, py = row["compiled"], row["python"]
            print(
                f"{arm:6s} {name:18s} compiled p50 {c['step_p50_us']:5.2f} p99 {c['step_p99_us']:6.2f} "
                f"max {c['step_max_us']:7.1f} µs ({c['steps']} steps) | python p50 {py['step_p50_us']:5.1f} "
                f"p99 {py['step_p99_us']:6.1f} max {py['step_max_us']:7.1f} µs ({py['steps']} steps)",
                flush=True,
            )
        out["step"][arm] = rows  # type: ignore[index]
    if not args.skip_end_trial:
        robot = p.load_robot("ur5")
        for name in names:
            law = built.get(("ur5", name)) or _law(robot, name)
            ctrl = _controller(robot, law, args.duration, "compiled")
            ends = []
            for _ in range(args.repeats + 1):
                _step_times(ctrl, ctrl.samples)
                t0 = time.perf_counter()
                ctrl.end_trial()
                ends.append(time.perf_counter() - t0)
            row = {
                "end_trial_first_s": ends[0],
                "end_trial_median_s": float(np.median(ends[1:])),
                "load_average": list(os.getloadavg()),
            }
            out["laws"][name] = row  # type: ignore[index]
            print(
                f"ur5    {name:18s} end_trial {row['end_trial_median_s'] * 1e3:7.1f} ms (first {ends[0] * 1e3:.0f} ms)"
            )
    OUT.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
