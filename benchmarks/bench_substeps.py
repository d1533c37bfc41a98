"""How many plant RK4 steps per control period the digital mode needs (the default of [simulation] substeps).

One digital trial of the paper's arm (realisable law, Tc = 1 ms, 4 s, no noise) with 1, 2, 4, 8 substeps,
compared with 32 substeps: max |q − q_32| [rad] and the wall time. Writes benchmarks/substeps.json.

    PYTHONPATH=src python benchmarks/bench_substeps.py
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

import pdtilc_pin as p
from pdtilc_pin.laws import LawContext, law_from_params
from pdtilc_pin.sim import DigitalSettings, TimeGrid, simulate_trial


def main() -> None:
    robot = p.load_robot("two_link")
    ref = p.SinusoidReference.paper()
    surface = p.PredefinedTimeSurface.paper(Ts=1.6)
    law = law_from_params("realisable", {}, LawContext(robot, np.array([[0.0, 1.0], [1.0, 0.0]])))
    grid = TimeGrid(4.0, 1e-3)
    x0 = np.array([0.5, 0.5, 1.0, -1.0])
    runs = {}
    for sub in (32, 1, 2, 4, 8):
        t0 = time.perf_counter()
        trial = simulate_trial(robot, ref, surface, law, x0, None, grid, digital=DigitalSettings(substeps=sub))
        runs[sub] = (trial, time.perf_counter() - t0)
    best = runs[32][0]
    rows = [
        {"substeps": s, "max_q_error_rad": float(np.abs(tr.q - best.q).max()), "wall_s": round(w, 3)}
        for s, (tr, w) in sorted(runs.items())
    ]
    for row in rows:
        print(row)
    Path(__file__).with_name("substeps.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
