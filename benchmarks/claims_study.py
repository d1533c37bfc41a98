"""Figures behind the README's corrected claims (issue 18), written to benchmarks/claims_study.json.

- Theorem 3's premise: max |S| over t ≥ 0.1 s per trial, the paper's Case 1 with its random x0 and
  with trial 1's x0 repeated;
- arimoto with the former default feedback (omega = 10 rad/s, learning gains = feedback gains): the
  random-x0 and identical-x0 runs' worst-joint mean |e| after Ts per trial, their largest relative
  difference, and the ratio of successive trials' errors (the per-trial contraction);
- the exact surface dynamics S ≡ 0 from e(0) = 0, ė(0) = 1e12 rad/s: the time e reaches 1e-12 rad.

Run: ``python benchmarks/claims_study.py`` (about a minute on 2 cores).
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

import numpy as np

from pdtilc_pin.app.compare import config_for
from pdtilc_pin.app.config import load_config, shipped_configs
from pdtilc_pin.app.experiment import build_experiment, run_built
from pdtilc_pin.app.paper import identical_x0_run, run_paper_case, surface_after
from pdtilc_pin.surface import PredefinedTimeSurface

OUT = Path(__file__).with_name("claims_study.json")


def main() -> None:
    case1 = run_paper_case(1)
    same = identical_x0_run(case1)
    slow = config_for(load_config(shipped_configs()["paper"]), "arimoto", {"omega": 10.0, "zeta": 1.0})
    runs = {}
    for label, identical in (("random", False), ("identical", True)):
        exp = build_experiment(slow)
        if identical:
            exp.initial_states = np.repeat(exp.initial_states[:1], len(exp.initial_states), axis=0)
        runs[label] = run_built(exp).mae_after_ts.max(axis=1)
    rel = float(np.max(np.abs(runs["random"] / runs["identical"] - 1.0)))
    surface = PredefinedTimeSurface.paper()
    doc = {
        "theorem3_premise": {
            "max_abs_S_after_0.1s_random_x0": surface_after(case1).tolist(),
            "max_abs_S_after_0.1s_identical_x0": surface_after(same).tolist(),
        },
        "arimoto_omega10": {
            "worst_mae_after_ts_random_x0": runs["random"].tolist(),
            "worst_mae_after_ts_identical_x0": runs["identical"].tolist(),
            "max_relative_difference": rel,
            "ratio_of_successive_trials": (runs["random"][1:] / runs["random"][:-1]).tolist(),
        },
        "surface_settling_edot0_1e12": float(surface.surface_settling_time(0.0, 1e12, 1e-12)),
        "python": platform.python_version(),
    }
    OUT.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
