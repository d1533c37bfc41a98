"""Evidence for the realisable law as a digital controller (issue: "a predefined-time variant that survives it").

Default digital settings (Tc = 1 ms, ZOH, q̈ from a backward difference, URDF torque limits) with
noise_q = noise_v = 1e-4, the realisable law with its default gains, 30 trials, on the paper's arm
(the paper's config: reference, surface, random initial states), UR5 and Panda (default configs).
Checks: mean |e| after Ts < 1e-3 rad in every joint from trial 5 to the last; peak |u| after the
transient at the last trial within 10 % of trial 5. Writes benchmarks/digital_evidence.json.

    PYTHONPATH=src python benchmarks/digital_evidence.py [--trials 30] [--robots two_link ur5 panda]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from pdtilc_pin.app.config import parse_config, shipped_configs, tomllib
from pdtilc_pin.app.experiment import run_experiment

DIGITAL = {"controller": {"mode": "digital"}, "sensors": {"noise_q": 1e-4, "noise_v": 1e-4}}


def config_doc(robot: str, trials: int) -> dict:
    """The experiment: the paper's config for the paper's arm, defaults for any other arm."""
    if robot == "two_link":
        doc = tomllib.loads(shipped_configs()["paper"].read_text(encoding="utf-8"))
        doc.pop("gains")
        doc.pop("output")
    else:
        doc = {"robot": {"source": robot}}
    doc["law"] = {"type": "realisable"}
    doc.setdefault("run", {})["trials"] = trials
    return {**doc, **DIGITAL}


def evidence(robot: str, trials: int) -> dict:
    config = parse_config(config_doc(robot, trials))
    t0 = time.perf_counter()
    _, result = run_experiment(config, progress=True)
    wall = time.perf_counter() - t0
    mae = result.mae_after_ts
    peak = result.peak_torque_after_transient
    first = next((k + 1 for k in range(len(mae)) if np.all(mae[k:] < 1e-3)), None)
    drift = np.abs(peak[-1] - peak[4]) / peak[4]
    return {
        "robot": robot,
        "trials": trials,
        "duration_s": config.duration,
        "wall_s": round(wall, 1),
        "mae_after_ts_rad": mae.tolist(),
        "peak_torque_after_transient_Nm": peak.tolist(),
        "first_trial_below_1e-3_for_good": first,
        "below_1e-3_from_trial_5": bool(np.all(mae[4:] < 1e-3)),
        "peak_change_last_vs_trial5": drift.tolist(),
        "peak_within_10pct": bool(np.all(drift <= 0.10)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--robots", nargs="+", default=["two_link", "ur5", "panda"])
    parser.add_argument("--out", default=str(Path(__file__).with_name("digital_evidence.json")))
    args = parser.parse_args(argv)
    rows = [evidence(robot, args.trials) for robot in args.robots]
    Path(args.out).write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    for row in rows:
        print(
            row["robot"],
            "first trial below 1e-3 for good:",
            row["first_trial_below_1e-3_for_good"],
            "peak change:",
            [round(x, 4) for x in row["peak_change_last_vs_trial5"]],
            file=sys.stderr,
        )
    return 0 if all(r["below_1e-3_from_trial_5"] and r["peak_within_10pct"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
