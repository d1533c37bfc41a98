"""The logged example of docs/robot.md: the README's controller loop on a simulated UR5, trial by trial.

The controller's model is the nominal UR5; the robot carries a 3 kg payload it does not know, starts
every trial 0.02 rad off q_d(0) at rest, and its sensors add white noise (std 1e-4 rad, 1e-4 rad/s).
1 kHz, 10 s trials, Ts = 4 s, law ``realisable`` (Ks = 300, 300, 150, 30, 30, 30), torque limits at
the URDF's efforts. Writes benchmarks/robot_example.json (read by docs/robot.md's test).

    python benchmarks/robot_example.py [--trials 10]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import pdtilc_pin as p
from pdtilc_pin.controller import Controller
from pdtilc_pin.sim import DigitalSettings
from pdtilc_pin.sim.digital import draw_trial_noise, run_digital_trial
from pdtilc_pin.sim.plant import plant_robot

OUT = Path(__file__).resolve().parent / "robot_example.json"
TS = 4.0


def markdown(data: dict) -> str:
    """The per-trial table of docs/robot.md, from the JSON this script writes."""
    lines = [
        "| trial | worst mean \\|e\\| after Ts [rad] | max \\|e\\| after Ts [rad] | peak \\|u\\| [N·m] |",
        "|---|---|---|---|",
    ]
    for r in data["trials"]:
        lines.append(
            f"| {r['trial']} | {r['mae_after_ts_rad']:.2e} | {r['max_error_after_ts_rad']:.2e} "
            f"| {r['peak_torque_nm']:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    args = ap.parse_args()
    robot = p.load_robot("ur5")
    reference = p.SinusoidReference(amplitude=[0.3] * 6, omega=[1.0] * 6, offset=0.2)
    law = p.LAWS["realisable"](robot, Ks=[300, 300, 150, 30, 30, 30])
    ctrl = Controller(
        robot,
        reference,
        p.PredefinedTimeSurface(Ts=TS),
        law,
        period=1e-3,
        duration=10.0,
        torque_limit=robot.effort_limits,
    )
    plant = plant_robot(robot, payload=3.0)
    settings = DigitalSettings(period=1e-3, noise_q=1e-4, noise_v=1e-4, seed=0)
    x0 = np.concatenate([reference.position(0.0) + 0.02, np.zeros(6)])
    rows = []
    for k in range(1, args.trials + 1):
        trial = run_digital_trial(plant, ctrl, x0, settings, draw_trial_noise(settings, ctrl.samples, 6, k))
        ctrl.memory, ctrl.trials = law.next_memory(ctrl.memory, trial), k
        after = trial.t >= TS
        row = {
            "trial": k,
            "mae_after_ts_rad": float(np.abs(trial.e[after]).mean(axis=0).max()),
            "max_error_after_ts_rad": float(np.abs(trial.e[after]).max()),
            "peak_torque_nm": float(np.abs(trial.u).max()),
        }
        rows.append(row)
        print(
            f"trial {k}: mean |e| after Ts = {row['mae_after_ts_rad']:.2e} rad, max {row['max_error_after_ts_rad']:.2e}"
        )
    meta = {
        "robot": "ur5",
        "payload_kg": 3.0,
        "offset_rad": 0.02,
        "noise_q": 1e-4,
        "noise_v": 1e-4,
        "period_s": 1e-3,
        "duration_s": 10.0,
        "Ts_s": TS,
        "law": law.to_dict(),
        "seed": 0,
    }
    OUT.write_text(json.dumps({"setup": meta, "trials": rows}, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
