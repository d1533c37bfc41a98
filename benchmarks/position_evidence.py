"""Evidence for the position interface: UR5 with a 500 Hz joint servo, law ``reference_ilc``, digital, noisy.

The controller (Tc = 2 ms, the servo's rate, as ur_rtde's ``servoJ``) commands q_cmd = q_d + m_k; the
servo (critically damped per joint at 5 Hz from M(q_d(0))'s diagonal, velocity feedforward, gravity
compensation with the arm's own model) drives the Pinocchio UR5. Sensor noise std 1e-4 rad and
1e-4 rad/s on what the controller measures; 10 s trials, Ts = 4 s; cases: the nominal arm, and 3 kg
of payload (the servo's gravity model includes it, as a vendor's payload setting does). Goal: worst
joint's mean |e| after Ts ≤ 1e-4 rad within 5 trials. Writes benchmarks/position_evidence.json.

    python benchmarks/position_evidence.py [--trials 8]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import pdtilc_pin as p
from pdtilc_pin.controller import Controller
from pdtilc_pin.laws.position import ReferenceUpdateILC
from pdtilc_pin.sim import DigitalSettings
from pdtilc_pin.sim.digital import draw_trial_noise, run_digital_trial
from pdtilc_pin.sim.plant import PinocchioPlant, plant_robot
from pdtilc_pin.sim.servo import ServoPlant, ServoSettings

OUT = Path(__file__).resolve().parent / "position_evidence.json"
TC, TS, DURATION, GOAL = 2e-3, 4.0, 10.0, 1e-4


def run_case(robot: p.Robot, payload: float, trials: int) -> list[dict[str, float]]:
    """Per trial: the worst joint's mean |e| after Ts as measured (noisy) and true, and the max true |e|."""
    reference = p.SinusoidReference(amplitude=[0.3] * robot.nv, omega=[1.0] * robot.nv, offset=0.2)
    surface = p.PredefinedTimeSurface(Ts=TS)
    law = ReferenceUpdateILC(robot.nv, surface, TC)
    servo = ServoSettings.critically_damped(robot, reference.position(0.0), 5.0, rate=500.0)
    plant = ServoPlant(PinocchioPlant(plant_robot(robot, payload=payload)), servo)
    ctrl = Controller(robot, reference, surface, law, period=TC, duration=DURATION)
    settings = DigitalSettings(period=TC, noise_q=1e-4, noise_v=1e-4, seed=0)
    x0 = np.concatenate([reference.position(0.0), np.zeros(robot.nv)])
    rows = []
    for k in range(1, trials + 1):
        record: dict[str, np.ndarray] = {}
        noise = draw_trial_noise(settings, ctrl.samples, robot.nv, k)
        trial = run_digital_trial(plant, ctrl, x0, settings, noise, record=record, trial_index=k)
        ctrl.memory, ctrl.trials = law.next_memory(ctrl.memory, trial), k
        after = trial.t >= TS
        true_e = record["q"] - ctrl._qd
        rows.append(
            {
                "trial": k,
                "mae_after_ts_rad": float(np.abs(trial.e[after]).mean(axis=0).max()),
                "true_mae_after_ts_rad": float(np.abs(true_e[after]).mean(axis=0).max()),
                "true_max_error_after_ts_rad": float(np.abs(true_e[after]).max()),
            }
        )
        print(
            f"payload {payload:g} kg, trial {k}: mean |e| after Ts = {rows[-1]['mae_after_ts_rad']:.2e} rad "
            f"(true {rows[-1]['true_mae_after_ts_rad']:.2e}, max {rows[-1]['true_max_error_after_ts_rad']:.2e})"
        )
    return rows


def markdown(data: dict) -> str:
    """docs/robot.md's table: per trial, the worst joint's mean |e| after Ts, measured (true), per case."""
    cases = data["cases"]
    head = " | ".join(f"{name.replace('payload_', '').replace('kg', ' kg')}: measured (true) [rad]" for name in cases)
    lines = [f"| trial | {head} |", "|---|" + "---|" * len(cases)]
    for k in range(len(next(iter(cases.values())))):
        cells = " | ".join(
            f"{rows[k]['mae_after_ts_rad']:.2e} ({rows[k]['true_mae_after_ts_rad']:.1e})" for rows in cases.values()
        )
        lines.append(f"| {k + 1} | {cells} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=8)
    args = ap.parse_args()
    robot = p.load_robot("ur5")
    cases = {f"payload_{m:g}kg": run_case(robot, m, args.trials) for m in (0.0, 3.0)}
    met = {
        name: next((r["trial"] for r in rows if r["mae_after_ts_rad"] <= GOAL), None) for name, rows in cases.items()
    }
    setup = {
        "robot": "ur5",
        "period_s": TC,
        "servo_rate_hz": 500.0,
        "servo_bandwidth_hz": 5.0,
        "Ts_s": TS,
        "duration_s": DURATION,
        "noise_q": 1e-4,
        "noise_v": 1e-4,
        "law": "reference_ilc (defaults)",
        "goal_rad": GOAL,
        "first_trial_at_goal": met,
    }
    OUT.write_text(json.dumps({"setup": setup, "cases": cases}, indent=2) + "\n", encoding="utf-8")
    print(f"first trial at the goal: {met}; wrote {OUT}")


if __name__ == "__main__":
    main()
