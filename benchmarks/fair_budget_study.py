"""Evidence for the budget's shape, the exact multivariable S-loop check and learning through the sampled loop.

Part 1: along each arm's reference (the paper's config for its arm, the default configs for UR5 and
Panda; digital mode), min/max eig(M⁻¹·K) for the diagonal shape D and the coupled shape M̄, and the
bound 1/max_(q,q') eig(M(q)⁻¹·M(q')) no constant gain can beat.
Part 2: a seeded search (20 000 random 2-joint M, diagonal Ks, Ka; d = 0, 1, 2) comparing the per-mode
rule (each μs with the largest μa) with the companion matrix's spectral radius.
Part 3: the budget's PD mode's sampled sensitivity (``pd_sensitivity``) and, on the paper's config in
digital mode, ``arimoto`` for 10 trials: without the memory's projection onto the torque limit and
without a Q-filter (the old law), with the projection only, and as shipped (projection and 5 Hz).

    PYTHONPATH=src python benchmarks/fair_budget_study.py

Writes benchmarks/fair_budget_study.json.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from pdtilc_pin.app.config import parse_config
from pdtilc_pin.app.experiment import _visited_configurations, build_experiment, run_built
from pdtilc_pin.laws.budget import effective_inertia, harmonic_inertia
from pdtilc_pin.laws.sampled_loop import max_root, mode_pairs, pd_sensitivity, spectral_radius

sys.path.insert(0, str(Path(__file__).parent))
from consistent_evidence import config_doc  # noqa: E402

HERE = Path(__file__).parent


def shapes(robot: str) -> dict:
    exp = build_experiment(parse_config(config_doc(robot, 30, {"type": "paper_consistent"})))
    visited = _visited_configurations(exp.reference, exp.initial_states, exp.config.duration)
    masses = np.array([exp.robot.mass_matrix(q) for q in visited])
    tracked = masses[:400]

    def ratio(K: np.ndarray) -> float:
        rates = np.array([np.linalg.eigvals(np.linalg.solve(m, K)).real for m in masses])
        along = np.array([np.linalg.eigvals(np.linalg.solve(m, K)).real for m in tracked])
        return float(along.min() / rates.max())

    spread = max(np.linalg.eigvals(np.linalg.solve(a, b)).real.max() for a in tracked[::8] for b in tracked[::8])
    return {
        "robot": robot,
        "ratio_diagonal_D": ratio(np.diag(effective_inertia(masses))),
        "ratio_coupled_Mbar": ratio(harmonic_inertia(tracked)),
        "best_constant_bound": float(1.0 / spread),
        "max_eig_M_inv_M_along_reference": float(spread),
    }


def search(draws: int = 20000, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    stricter, looser, tried = 0, 0, 0
    example = None
    for _ in range(draws):
        L = rng.normal(size=(2, 2))
        M = L @ L.T + 0.05 * np.eye(2)
        Ks = np.diag(rng.uniform(10.0, 3000.0, 2))
        Ka = np.diag(rng.uniform(0.0, 1.0, 2)) * np.trace(M)
        d, a = int(rng.integers(0, 3)), float(rng.choice([0.01, 0.05, 0.1]))
        if np.linalg.eigvals(np.linalg.solve(M, Ka)).real.max() >= 1.0:
            continue
        tried += 1
        per_mode = max(max_root(1e-3 * s, a, d, max(m, 0.0)) for s, m in mode_pairs(M, Ks, Ka))
        exact = spectral_radius(M, Ks, Ka, 1e-3, a, d)
        if per_mode >= 1.0 > exact:
            stricter += 1
            example = example or {"d": d, "a": a, "per_mode": per_mode, "exact": exact}
        elif exact >= 1.0 > per_mode:
            looser += 1
    return {
        "draws": draws,
        "seed": seed,
        "within_neutral_bound": tried,
        "per_mode_rejects_exact_accepts": stricter,
        "per_mode_accepts_exact_rejects": looser,
        "example": example,
    }


def arimoto(variant: str, trials: int, noise: float) -> dict:
    doc = config_doc("two_link", trials, {"type": "arimoto"})
    doc["sensors"] = {"noise_q": noise, "noise_v": noise}
    exp = build_experiment(parse_config(doc))
    if variant != "shipped":
        exp.law.q_filter = None
    if variant == "old":
        base = type(exp.law).next_memory
        exp.law.next_memory = lambda m, t, limit=None: base(exp.law, m, t)  # type: ignore[method-assign]
    t0 = time.perf_counter()
    try:
        result = run_built(exp)
        worst = result.mae_after_ts.max(axis=1).tolist()
        late = [float(np.abs(tr.u[tr.t >= 2.0]).max()) for tr in result.trials]
        saturated = [int((np.abs(tr.u) >= 0.9999e4).any(axis=1).sum()) for tr in result.trials]
        error = None
    except Exception as err:  # a diverged run is a result here
        worst, late, saturated, error = [], [], [], f"{type(err).__name__}: {str(err)[:200]}"
    return {
        "variant": variant,
        "noise": noise,
        "trials": trials,
        "worst_mae_after_ts_rad": worst,
        "peak_u_after_2s": late,
        "saturated_samples": saturated,
        "error": error,
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def main() -> int:
    out = {
        "shapes": [shapes(r) for r in ("two_link", "ur5", "panda")],
        "search": search(),
        "pd_sensitivity": {
            f"omega_{w:g}_delay_{d}": dict(
                zip(("max_S", "f_max_hz", "f_above_1_hz"), pd_sensitivity(w, 1e-3, d), strict=True)
            )
            for w in (300.0, 100.0, 30.0)
            for d in (0, 1)
        },
        "arimoto": [
            arimoto(v, 10, n) for v, n in (("old", 0.0), ("projected", 0.0), ("projected", 1e-4), ("shipped", 1e-4))
        ],
    }
    (HERE / "fair_budget_study.json").write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(json.dumps({k: out[k] for k in ("shapes", "search")}, indent=1), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
