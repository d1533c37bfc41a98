"""Model-based ILC (gradient, norm-optimal): convergence in digital mode and the cost of one update.

Convergence (the issue's goal): digital mode (Tc = 1 ms, ZOH, 2 RK4 substeps), noise_q = noise_v = 1e-4,
the ``friction`` plant (default): a payload of 20 % of the arm's moving mass at the end effector, joint damping
0.5 N·m·s/rad and Coulomb friction 1 N·m per joint (the controller's model knows none of them), the default
config of each arm otherwise (default reference, random initial states per trial unless
``--initial-fractions``), a ``--duration`` s trial with Ts = ``--ts``; the figure is the worst joint's mean |e|
after Ts per trial (of the measured error: the noise alone gives ≈ 0.8e-4 rad). ``--plants`` (:data:`PLANTS`)
adds the payload plant, a plant with every link 20 % heavier and the MuJoCo plant. ``realisable`` runs in the
same call for comparison. One line per run goes to stderr as it finishes (the progress display).

Cost: one update of a ``--cost-duration`` s trial at 1 kHz on Panda, digital mode: the linearisation
(compiled kernel, 8 ∂ABA per sample: RK4 × 2 substeps), the lifted form, the gradient step (line search:
adjoint + forward pass; and with 4 power iterations) and the norm-optimal sweep, beside N × ∂ABA (the floor),
all measured in this one run.

    PYTHONPATH=src python benchmarks/bench_model_based.py [--robots ur5 panda] [--trials 5] [--duration 3]
        [--plants friction] [--initial-fractions default 0] [--cost-duration 10] [--out benchmarks/model_based.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from pdtilc_pin.app.config import parse_config
from pdtilc_pin.app.experiment import run_experiment
from pdtilc_pin.laws import LawContext, law_from_params
from pdtilc_pin.learning import trial_model
from pdtilc_pin.linearise import LiftedSystem, linearise_digital
from pdtilc_pin.references.sinusoid import default_reference
from pdtilc_pin.robot import load_robot
from pdtilc_pin.sim import DigitalSettings, TrialSetup, run_trial
from pdtilc_pin.surface import PredefinedTimeSurface

LAWS = (
    "gradient",
    "norm_optimal",
    "norm_optimal:weight_from=1",
    "gradient:surface_feedback=1",
    "norm_optimal:surface_feedback=1",
    "norm_optimal:omega=10",
    "norm_optimal:omega=10,bandwidth=20",
    "realisable",
)
"""Law specs: a registered name, optionally ``:key=value,...`` (numbers) for its [law] table."""


def law_table(spec: str) -> dict[str, object]:
    """``"norm_optimal:bandwidth=20"`` → {"type": "norm_optimal", "bandwidth": 20.0}."""
    name, _, rest = spec.partition(":")
    table: dict[str, object] = {"type": name}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        table[key] = int(value) if value.lstrip("-").isdigit() else float(value)
    return table


PLANTS = ("friction", "payload", "mass_scale", "mujoco", "model")
"""``friction``: the issue's goal plant, a payload of 20 % of the arm's moving mass at the end effector, joint
damping 0.5 N·m·s/rad and Coulomb friction 1 N·m per joint (smoothed over ``FRICTION_WIDTH``), on the Pinocchio
plant (compiled kernel); ``payload``: a point mass of 20 % of the arm's moving mass at the end effector
(Pinocchio plant); ``mass_scale``: every link 20 % heavier (Pinocchio plant); ``mujoco``: the payload plant in
MuJoCo with joint damping 0.5 N·m·s/rad and Coulomb friction 1 N·m per joint
(MuJoCo's frictionloss, the Python controller);
``model``: the plant is the controller's model (for scale)."""


def plant_table(kind: str, mass: float) -> dict[str, object]:
    """The ``[plant]`` table of one plant kind (:data:`PLANTS`)."""
    if kind == "mass_scale":
        return {"mass_scale": 1.2}
    if kind == "model":
        return {}
    table: dict[str, object] = {"payload": round(0.2 * mass, 3)}
    if kind == "friction":
        table.update(damping=0.5, friction=1.0)
    if kind == "mujoco":
        table.update(engine="mujoco", damping=0.5, friction=1.0)
    return table


def convergence(
    robot_name: str, law: str, trials: int, duration: float, ts: float, plant_kind: str, initial: float | None = None
) -> dict:
    plant = plant_table(plant_kind, load_robot(robot_name).total_mass)
    doc: dict[str, Any] = {
        "robot": {"source": robot_name},
        "law": law_table(law),
        "surface": {"Ts": ts},
        "run": {"trials": trials, "duration": duration},
        "controller": {"mode": "digital"},
        "sensors": {"noise_q": 1e-4, "noise_v": 1e-4},
        "plant": plant,
    }
    if initial is not None:
        doc["initial_state"] = {"position_fraction": initial, "velocity_fraction": initial}
    config = parse_config(doc)
    t0 = time.perf_counter()
    _, result = run_experiment(config, progress=None)
    wall = time.perf_counter() - t0
    worst = result.mae_after_ts.max(axis=1)
    return {
        "robot": robot_name,
        "law": law,
        "plant": plant,
        "initial_state_fraction": "config default (0.1)" if initial is None else initial,
        "trials": trials,
        "duration_s": duration,
        "Ts_s": ts,
        "wall_s": round(wall, 1),
        "worst_mae_after_ts_rad": [float(f"{x:.4g}") for x in worst],
        "first_trial_at_or_below_1e-4": next((k + 1 for k, x in enumerate(worst) if x <= 1e-4), None),
        "monotone_from_trial_2_5pct": bool(np.all(worst[2:] <= worst[1:-1] * 1.05)),
    }


def _best(fn, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def cost(duration: float) -> dict:
    robot = load_robot("panda")
    n = robot.nv
    ref = default_reference(robot)
    surface = PredefinedTimeSurface(Ts=min(2.0, duration / 2))
    setup = TrialSetup.build(robot, ref, surface, duration=duration, digital=DigitalSettings())
    qd = ref.sample(np.linspace(0.0, duration, 200))[0]
    ctx = LawContext(robot, qd)
    laws: dict[str, Any] = {name: law_from_params(name, {}, ctx) for name in ("gradient", "norm_optimal")}
    for law in laws.values():
        law.bind(trial_model(setup))
    x0 = np.concatenate([qd[0], np.zeros(n)])
    memory = np.zeros((setup.grid.steps + 1, n))
    trial = run_trial(setup, laws["norm_optimal"], x0, memory)
    N = setup.grid.steps
    law = laws["norm_optimal"]
    Gp, Gd = -law.Kp, -law.Kd
    model, data = robot.model, robot.model.createData()
    q, v, tau = trial.q, trial.v, trial.u

    def aba_floor() -> None:
        for i in range(N):
            pin.computeABADerivatives(model, data, q[i], v[i], tau[i])

    lin_holder: dict[str, object] = {}

    def linearise() -> None:
        lin_holder["lin"] = linearise_digital(robot, q, v, tau, Gp, Gd, setup.grid.dt, 2)

    t_floor = _best(aba_floor, 2)
    t_lin = _best(linearise, 1)
    lin = lin_holder["lin"]
    t_lift = _best(lambda: LiftedSystem.of(lin), 3)  # type: ignore[arg-type]
    system = LiftedSystem.of(lin)  # type: ignore[arg-type]
    e = trial.e
    t_grad = _best(lambda: laws["gradient"].step(system, e, memory), 2)
    powered: Any = law_from_params("gradient", {"power_iterations": 4}, ctx)
    t_power = _best(lambda: powered.step(system, e, memory), 2)
    t_no = _best(lambda: laws["norm_optimal"].step(system, e, memory), 2)
    t_fwd = _best(lambda: system.forward(memory), 3)
    t_adj = _best(lambda: system.adjoint(e), 3)
    nx = system.A.shape[1]
    return {
        "robot": "panda",
        "load_average_1min": round(os.getloadavg()[0], 2),
        "duration_s": duration,
        "samples": N + 1,
        "mode": "digital (Tc = 1 ms, 2 substeps)",
        "floor_N_x_dABA_s": round(t_floor, 4),
        "dABA_us": round(1e6 * t_floor / N, 2),
        "linearisation_s": round(t_lin, 3),
        "linearisation_over_floor": round(t_lin / t_floor, 2),
        "lifted_form_s": round(t_lift, 4),
        "forward_pass_s": round(t_fwd, 4),
        "adjoint_pass_s": round(t_adj, 4),
        "gradient_step_s": round(t_grad, 3),
        "gradient_power_iterations": laws["gradient"].power_iterations,
        "gradient_power_iterations_4_step_s": round(t_power, 3),
        "norm_optimal_step_s": round(t_no, 3),
        "model_memory_MB": round((system.A.nbytes + system.B.nbytes) / 2**20, 1),
        "riccati_gain_memory_MB": round((N + 1) * n * (nx + 1) * 8 / 2**20, 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="+", default=["ur5", "panda"])
    ap.add_argument("--laws", nargs="+", default=list(LAWS))
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--ts", type=float, default=2.0)
    ap.add_argument("--plants", nargs="+", default=["friction"], choices=PLANTS)
    ap.add_argument("--cost-duration", type=float, default=10.0)
    ap.add_argument(
        "--initial-fractions",
        nargs="+",
        default=["default"],
        help="[initial_state] position/velocity_fraction per run: 'default' (the config's random states) or a "
        "number (0: every trial starts on the reference)",
    )
    ap.add_argument("--skip-convergence", action="store_true")
    ap.add_argument("--skip-cost", action="store_true")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("model_based.json"))
    args = ap.parse_args(argv)
    out: dict[str, object] = {"command": "python benchmarks/bench_model_based.py " + " ".join(sys.argv[1:])}
    runs = []
    if not args.skip_convergence:
        fractions = [None if f == "default" else float(f) for f in args.initial_fractions]
        for initial in fractions:
            for plant in args.plants:
                for robot in args.robots:
                    for law in args.laws:
                        row = convergence(robot, law, args.trials, args.duration, args.ts, plant, initial)
                        print(f"{robot} {law} {plant} x0 {initial}: {row['worst_mae_after_ts_rad']}", file=sys.stderr)
                        runs.append(row)
    out["convergence"] = runs
    if not args.skip_cost:
        out["cost"] = cost(args.cost_duration)
        print(json.dumps(out["cost"]), flush=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
