"""The Controller's cost on UR5 at 1 kHz over a 10 s trial: end_trial (the learning update) per law, and
the Python step's p50 / p99 / max. Writes benchmarks/controller.json.

    python benchmarks/bench_controller.py            # every law of the registry that runs digitally
    python benchmarks/bench_controller.py --laws realisable

The machine is shared: figures are the median of ``--repeats`` end_trial calls after the first (the
first also pays imports; it is reported separately). The goal for end_trial is ≤ 50 ms.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

import pdtilc_pin as p
from pdtilc_pin.controller import Controller
from pdtilc_pin.laws import LawContext, law_from_params

OUT = Path(__file__).resolve().parent / "controller.json"


def _trial(ctrl: Controller) -> np.ndarray:
    ctrl.start_trial()
    times = np.empty(ctrl.samples)
    for i in range(ctrl.samples):
        t0 = time.perf_counter()
        ctrl.step(i * ctrl.period, ctrl._qd[i], ctrl._vd[i])
        times[i] = time.perf_counter() - t0
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--laws", nargs="*", default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    robot = p.load_robot("ur5")
    reference = p.SinusoidReference(amplitude=[0.3] * 6, omega=[1.0] * 6, offset=0.2)
    surface = p.PredefinedTimeSurface(Ts=4.0)
    names = args.laws or [n for n in p.LAWS if n != "paper"]
    out: dict[str, object] = {
        "robot": "ur5",
        "period_s": 1e-3,
        "duration_s": args.duration,
        "machine": f"{platform.processor() or platform.machine()}, shared by other work (figures vary with load)",
        "goal_end_trial_s": 0.05,
        "laws": {},
    }
    for name in names:
        law = law_from_params(name, {}, LawContext(robot, np.atleast_2d(reference.position(0.0))))
        ctrl = Controller(robot, reference, surface, law, period=1e-3, duration=args.duration)
        ends, steps = [], []
        for _ in range(args.repeats + 1):
            steps.append(_trial(ctrl))
            t0 = time.perf_counter()
            ctrl.end_trial()
            ends.append(time.perf_counter() - t0)
        st = np.concatenate(steps)
        row = {
            "end_trial_first_s": ends[0],
            "end_trial_median_s": float(np.median(ends[1:])),
            "step_p50_s": float(np.percentile(st, 50)),
            "step_p99_s": float(np.percentile(st, 99)),
            "step_max_s": float(st.max()),
        }
        out["laws"][name] = row  # type: ignore[index]
        print(
            f"{name:18s} end_trial {row['end_trial_median_s'] * 1e3:7.1f} ms (first {ends[0] * 1e3:.0f} ms)  "
            f"step p50 {row['step_p50_s'] * 1e6:.0f} µs p99 {row['step_p99_s'] * 1e6:.0f} µs "
            f"max {row['step_max_s'] * 1e6:.0f} µs"
        )
    OUT.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
