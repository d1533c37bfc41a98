"""Cost of one controlled RK4 stage of every registered law against the bare C++ calls, in one run.

    python benchmarks/bench_laws.py [--json benchmarks/laws_results.json] [--duration 4]

For two_link, UR5 and Panda and every law of the registry (defaults derived from the arm):
the compiled kernel's wall time per stage (one trial / (4·steps), best of 5) and the cost of
the bare crba + nonLinearEffects pair called from C++ (the floor of a stage that needs
M and h), and their ratio ``ratio_vs_cpp`` (goal ≤ 1.3). Ratios are measured in the same
process, one right after the other, so machine load affects both alike.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_speed import bare_cpp_call, best_of  # noqa: E402

from pdtilc_pin import kernel  # noqa: E402
from pdtilc_pin.app.config import parse_config  # noqa: E402
from pdtilc_pin.app.experiment import build_experiment  # noqa: E402
from pdtilc_pin.laws import LAWS  # noqa: E402
from pdtilc_pin.sim import TimeGrid, simulate_trial  # noqa: E402

GOAL = 1.3


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="benchmarks/laws_results.json")
    parser.add_argument("--duration", type=float, default=4.0, help="trial length per timing [s]")
    args = parser.parse_args()
    if kernel.kernel_status() != "compiled":
        print(f"the compiled kernel is not available: {kernel.kernel_status()}", file=sys.stderr)
        return 1
    report: dict[str, dict[str, dict[str, float]]] = {}
    print(f"{'robot':<9} {'law':<16} {'stage [µs]':>10} {'bare C++ [µs]':>13} {'ratio_vs_cpp':>12}")
    for robot_name in ("two_link", "ur5", "panda"):
        report[robot_name] = {}
        for law_name in LAWS:
            doc = {"robot": {"source": robot_name}, "law": {"type": law_name}, "run": {"duration": args.duration}}
            if robot_name == "two_link":
                doc["reference"] = {"preset": "paper"}
            exp = build_experiment(parse_config(doc))
            robot = exp.robot
            grid = TimeGrid(args.duration, 1e-3)
            x0 = exp.initial_states[0]

            def trial(exp=exp, grid=grid, x0=x0):
                simulate_trial(exp.robot, exp.reference, exp.surface, exp.law, x0, None, grid, engine="compiled")

            stage = best_of(trial, 5) / (4 * grid.steps)
            q = robot.neutral() + 0.1
            bare = bare_cpp_call(robot, q, np.full(robot.nv, 0.3))
            entry = {"stage_us": stage * 1e6, "bare_cpp_us": bare * 1e6, "ratio_vs_cpp": stage / bare}
            report[robot_name][law_name] = entry
            print(f"{robot_name:<9} {law_name:<16} {stage * 1e6:>10.2f} {bare * 1e6:>13.2f} {stage / bare:>12.2f}")
    worst = max(e["ratio_vs_cpp"] for r in report.values() for e in r.values())
    print(f"\nworst ratio_vs_cpp: {worst:.2f} (goal ≤ {GOAL})")
    Path(args.json).write_text(json.dumps({"goal": GOAL, "robots": report}, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
