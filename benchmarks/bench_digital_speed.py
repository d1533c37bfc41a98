"""Wall time of one trial: ideal vs digital mode, compiled kernel vs numpy engine (realisable law).

PYTHONPATH=src python benchmarks/bench_digital_speed.py     # writes benchmarks/digital_speed.json
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

import pdtilc_pin as p
from pdtilc_pin.laws import LawContext, law_from_params
from pdtilc_pin.sim import DigitalSettings, TimeGrid, simulate_trial


def _time(*args, repeat: int, **kwargs) -> float:
    """Best wall time [s] of ``repeat`` calls of simulate_trial(*args, **kwargs)."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate_trial(*args, **kwargs)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    rows = []
    for name in ("two_link", "ur5", "panda"):
        robot = p.load_robot(name)
        n = robot.nv
        ref = p.SinusoidReference(amplitude=np.full(n, 0.3), omega=np.linspace(1.0, 2.0, n), offset=0.1)
        surface = p.PredefinedTimeSurface(Ts=2.0)
        law = law_from_params("realisable", {}, LawContext(robot, np.zeros((1, n)) + 0.1))
        grid = TimeGrid(5.0, 1e-3)
        x0 = np.concatenate([ref.position(0.0) + 0.05, np.zeros(n)])
        digital = DigitalSettings(noise_q=1e-4, noise_v=1e-4)
        row = {"robot": name, "dof": n, "trial_s": grid.duration}
        for label, kw in (("ideal", {}), ("digital", {"digital": digital})):
            for engine in ("compiled", "python"):
                wall = _time(
                    robot,
                    ref,
                    surface,
                    law,
                    x0,
                    None,
                    grid,
                    engine=engine,
                    repeat=3 if engine == "compiled" else 1,
                    **kw,
                )
                row[f"{label}_{engine}_s"] = round(wall, 4)
        row["digital_over_ideal_compiled"] = round(row["digital_compiled_s"] / row["ideal_compiled_s"], 2)
        print(row)
        rows.append(row)
    Path(__file__).with_name("digital_speed.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
