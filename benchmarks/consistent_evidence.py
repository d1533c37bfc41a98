"""Evidence for the sign-consistent paper law (``paper_consistent``) as a digital controller, and the drift study.

Part 1 (issue 18, item 1): default digital settings (Tc = 1 ms, ZOH, backward-difference q̈, URDF torque
limits), noise_q = noise_v = 1e-4, the law's derived gains (model-free), 30 trials, on the paper's arm
(the paper's config: 20 s, Ts = 8 s, random initial states of ±5 rad, ±5 rad/s) and on UR5 and Panda
(default configs). Checks: worst joint's mean |e| after Ts ≤ 1e-4 rad at trial 3 and at trial 30; peak
|u| after the transient, trial 30 vs 5, within 10 %.

Part 2 (item 6): UR5 with a payload of 20 % of its mass, noise 1e-4, 40 trials, the realisable law with
the 10 Hz Q-filter it used to default to and with today's 5 Hz: the floor at trial 40 against its best.
Also ρ(I − M̂·M⁻¹) with the plant's M along the reference for the 20 % payload (paper arm, UR5).

    PYTHONPATH=src python benchmarks/consistent_evidence.py [--part 1 2] [--robots two_link ur5 panda]

Writes benchmarks/consistent_evidence.json (part 1) and benchmarks/drift_study.json (part 2).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from pdtilc_pin.app.config import parse_config, shipped_configs, tomllib
from pdtilc_pin.app.experiment import build_experiment, run_experiment
from pdtilc_pin.references import sample_reference
from pdtilc_pin.sampled import plant_robot

HERE = Path(__file__).parent
DIGITAL = {"controller": {"mode": "digital"}, "sensors": {"noise_q": 1e-4, "noise_v": 1e-4}}


def config_doc(robot: str, trials: int, law: dict) -> dict:
    """The paper's config for the paper's arm, defaults for any other arm, in digital mode with noise."""
    if robot == "two_link":
        doc = tomllib.loads(shipped_configs()["paper"].read_text(encoding="utf-8"))
        doc.pop("gains")
        doc.pop("output")
    else:
        doc = {"robot": {"source": robot}}
    doc["law"] = dict(law)
    doc.setdefault("run", {})["trials"] = trials
    return {**doc, **DIGITAL}


def evidence(robot: str, trials: int, law: dict) -> dict:
    config = parse_config(config_doc(robot, trials, law))
    t0 = time.perf_counter()
    exp, result = run_experiment(config, progress=True)
    worst = result.mae_after_ts.max(axis=1)
    peak = result.peak_torque_after_transient
    drift = np.abs(peak[-1] - peak[4]) / peak[4]
    return {
        "robot": robot,
        "law": exp.law.to_dict(),
        "trials": trials,
        "duration_s": config.duration,
        "wall_s": round(time.perf_counter() - t0, 1),
        "worst_mae_after_ts_rad": worst.tolist(),
        "trial3_le_1e-4": bool(worst[2] <= 1e-4),
        "last_le_1e-4": bool(worst[-1] <= 1e-4),
        "peak_change_last_vs_trial5": drift.tolist(),
        "peak_within_10pct": bool(np.all(drift <= 0.10)),
    }


def payload_rho(robot_name: str) -> float:
    """max over the reference of ρ(I − M̂·M_plant⁻¹) for a payload of 20 % of the arm's mass (γ = 1)."""
    doc = config_doc(robot_name, 1, {"type": "realisable"})
    exp = build_experiment(parse_config(doc))
    plant = plant_robot(exp.robot, payload=0.2 * exp.robot.total_mass)
    qd = sample_reference(exp.reference, np.linspace(0.0, exp.config.duration, 200), exp.robot.nv)[0]
    n = exp.robot.nv
    rho = [
        np.abs(np.linalg.eigvals(np.eye(n) - exp.robot.mass_matrix(q) @ np.linalg.inv(plant.mass_matrix(q)))).max()
        for q in qd
    ]
    return float(max(rho))


def drift(q_filter: float, trials: int) -> dict:
    mass = build_experiment(parse_config({"robot": {"source": "ur5"}})).robot.total_mass
    doc = {
        "robot": {"source": "ur5"},
        "law": {"type": "realisable", "q_filter": q_filter},
        "run": {"trials": trials},
        "plant": {"payload": 0.2 * mass},
        **DIGITAL,
    }
    _, result = run_experiment(parse_config(doc), progress=True)
    worst = result.mae_after_ts.max(axis=1)
    best = float(worst[2:].min())
    return {
        "q_filter_hz": q_filter,
        "worst_mae_after_ts_rad": worst.tolist(),
        "best_from_trial_3": best,
        "last_over_best": float(worst[-1] / best),
        "last_le_1.2_best": bool(worst[-1] <= 1.2 * best),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--robots", nargs="+", default=["two_link", "ur5", "panda"])
    args = parser.parse_args(argv)
    ok = True
    if 1 in args.part:
        rows = [evidence(robot, args.trials, {"type": "paper_consistent"}) for robot in args.robots]
        (HERE / "consistent_evidence.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
        for row in rows:
            print(row["robot"], row["worst_mae_after_ts_rad"][2], row["worst_mae_after_ts_rad"][-1],
                  max(row["peak_change_last_vs_trial5"]), file=sys.stderr)
        ok = ok and all(r["trial3_le_1e-4"] and r["last_le_1e-4"] and r["peak_within_10pct"] for r in rows)
    if 2 in args.part:
        out = {
            "payload_rho_20pct": {name: payload_rho(name) for name in ("two_link", "ur5")},
            "runs": [drift(q, 40) for q in (10.0, 5.0)],
        }
        (HERE / "drift_study.json").write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        print(out["payload_rho_20pct"], [(r["q_filter_hz"], r["last_over_best"]) for r in out["runs"]], file=sys.stderr)
        ok = ok and out["runs"][-1]["last_le_1.2_best"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
