"""How closely the MuJoCo plant reproduces the Pinocchio plant (JSON on stdout).

1. Dynamics: max |M_MuJoCo − M_Pinocchio| and |h_MuJoCo − h_Pinocchio| (mj_fullM / qfrc_bias against
   crba / nonLinearEffects) over 50 seeded random states per robot.
2. Trials: one digital trial per registered law on the paper's arm (Tc = 1 ms, 2 substeps, 2 s,
   friction = damping = 0): max |q_MuJoCo − q_Pinocchio| [rad] and max |u_MuJoCo − u_Pinocchio| [N·m],
   per MuJoCo integrator (RK4 is the Pinocchio plant's method; Euler and implicitfast are first order).

    python benchmarks/mujoco_agreement.py > mujoco_agreement.json
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin

import pdtilc_pin as p
from pdtilc_pin.exceptions import DivergenceError
from pdtilc_pin.laws import LAWS, LawContext, law_from_params
from pdtilc_pin.sim import DigitalSettings, PlantSettings, TimeGrid, simulate_trial


def dynamics(name: str) -> dict[str, float]:
    robot = p.load_robot(name)
    plant = PlantSettings(engine="mujoco").build(robot)
    rng = np.random.default_rng(19)
    dm = dh = 0.0
    for _ in range(50):
        q, v = rng.uniform(-3, 3, robot.nv), rng.uniform(-3, 3, robot.nv)
        m, h = plant.dynamics(q, v)
        mp = pin.crba(robot.model, robot.data, q)
        mp = np.triu(mp) + np.triu(mp, 1).T
        dm = max(dm, float(np.abs(m - mp).max()))
        dh = max(dh, float(np.abs(h - pin.nonLinearEffects(robot.model, robot.data, q, v)).max()))
    return {"max_abs_dM": dm, "max_abs_dh": dh}


def trials() -> dict[str, dict[str, object]]:
    robot = p.load_robot("two_link")
    ref, surface = p.SinusoidReference.paper(), p.PredefinedTimeSurface(Ts=1.0)
    ctx = LawContext(robot, np.array([[0.0, 1.0], [1.0, 0.0]]), dt=1e-3)
    x0, grid, digital = np.array([0.3, -0.2, 0.1, 0.0]), TimeGrid(2.0, 1e-3), DigitalSettings(period=1e-3)
    out: dict[str, dict[str, object]] = {}
    for integrator in ("RK4", "implicitfast", "Euler"):
        plant = PlantSettings(engine="mujoco", integrator=integrator).build(robot)
        per_law: dict[str, object] = {}
        for name in LAWS:
            law = law_from_params(name, {}, ctx)
            try:
                a = simulate_trial(robot, ref, surface, law, x0, None, grid, digital=digital, engine="python")
            except DivergenceError as err:
                per_law[name] = f"refused on both plants: {str(err)[:60]}..."
                continue
            b = simulate_trial(robot, ref, surface, law, x0, None, grid, digital=digital, plant=plant, engine="python")
            per_law[name] = {"max_abs_dq": float(np.abs(a.q - b.q).max()), "max_abs_du": float(np.abs(a.u - b.u).max())}
        out[integrator] = per_law
    return out


if __name__ == "__main__":
    report = {"dynamics": {n: dynamics(n) for n in ("two_link", "ur5", "panda")}, "trials_two_link_2s": trials()}
    print(json.dumps(report, indent=1))
