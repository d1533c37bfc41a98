"""Numerics near e = 0: how the regularisation of φ' sets the error floor, torque smoothness, sensitivity.

    python benchmarks/study_numerics.py [--json benchmarks/numerics_study.json] [--md benchmarks/numerics_study.md]
                                        [--docs docs/numerics.md] [--quick] [--from-json FILE]

For λ ∈ {1/7, 0.5, 0.7} on the paper's experiment (two_link, Case 1, 20 s trials, seed 0)
and on UR5, Panda and kinova with the ``pdtilc run`` defaults, and for each regularisation:

- ``legacy``: φ' frozen below ε = 1e-9 rad (the rule before this study);
- ``γ=g``: φ' frozen below ε = (c·a·(1−λ)·dt/g)^(1/λ) (``PredefinedTimeSurface.step_eps``);
- ``smooth γ=g`` (two_link, numpy engine only): the smooth odd φ_ε(e) = c·e·(a·r^(−λ/2) + b·r^(λ/2)),
  r = e² + ε², whose φ_ε' is its exact derivative, ε = (c·a·dt/g)^(1/λ) (φ_ε'(0)·dt = g);

it measures the error floor (worst joint's mean |e| over [Ts, T] from trial 3), the peak
torque after Ts and the largest torque step after Ts against the inverse-dynamics peak along
the reference, monotonicity from trial 3 (worst mean |e| never above twice the previous
trial's), the sensitivity (compiled engine, every x0 moved by 1e-13) and the agreement of
the compiled and numpy engines (on the default choice and the legacy rule; shorter trials
where the numpy engine would take long). Writes JSON, a Markdown table, and the table into
docs/numerics.md between its study markers.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

import pdtilc_pin as p
from pdtilc_pin.app.config import parse_config
from pdtilc_pin.app.experiment import run_experiment
from pdtilc_pin.app.paper import PaperSetup, run_paper_case
from pdtilc_pin.references import sample_reference
from pdtilc_pin.surface import DEFAULT_STEP_GAIN

LAMBDAS = (1.0 / 7.0, 0.5, 0.7)
ARMS = ("ur5", "panda", "kinova")
GAMMAS = (1.0, 0.3, 0.1, 0.03, 0.01)
LEGACY_EPS = 1e-9
PERTURBATION = 1e-13  # [rad, rad/s] added to every initial state for the sensitivity
GOALS = {"floor": 1e-8, "peak_ratio": 1.2, "step_ratio": 0.01, "rise": 2.0, "dq": 1e-6, "du": 1e-3}


@dataclass(frozen=True)
class SmoothSurface(p.PredefinedTimeSurface):
    """The consistent alternative: φ_ε smooth and odd, φ_ε' its exact derivative (numpy engine only)."""

    def phi_dphi(self, e: np.typing.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """φ_ε = c·e·(a·r^(−λ/2) + b·r^(λ/2)), φ_ε' = c·(a·((1−λ)e² + ε²)/p + b·((1+λ)e² + ε²)·p)/r."""
        e = np.asarray(e, dtype=float)
        eps2 = float(self.eps or 0.0) ** 2
        c, a, b, lam = self.c, self.a, self.b, self.lam
        e2 = e * e
        r = e2 + eps2
        pw = r ** (0.5 * lam)
        return c * e * (a / pw + b * pw), c * (a * ((1 - lam) * e2 + eps2) / pw + b * ((1 + lam) * e2 + eps2) * pw) / r


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def variant_eps(surface: p.PredefinedTimeSurface, dt: float, variant: str) -> float:
    """ε of a variant name: 'legacy', 'γ=g' or 'smooth γ=g'."""
    if variant == "legacy":
        return LEGACY_EPS
    gamma = float(variant.split("=")[1])
    if variant.startswith("smooth"):
        return (surface.c * surface.a * dt / gamma) ** (1.0 / surface.lam)
    return surface.step_eps(dt, gamma)


# ---------------------------------------------------------------- runs
def paper_run(lam: float, variant: str, engine: str, trials: int, x0: np.ndarray | None = None) -> tuple:
    """The paper's Case 1 (run_paper_case's arguments) with this variant's ε; returns (result, robot, reference)."""
    setup = PaperSetup(lam=lam)
    if variant == f"γ={DEFAULT_STEP_GAIN:g}" and x0 is None and engine == "auto":
        result = run_paper_case(1, trials=trials, lam=lam)  # the default, as `pdtilc paper` runs it
        return result, setup.robot, setup.reference
    base = setup.surface
    cls = SmoothSurface if variant.startswith("smooth") else p.PredefinedTimeSurface
    surface = cls(Ts=base.Ts, lam=lam, a=base.a, b=base.b, alpha=base.alpha, eps=variant_eps(base, setup.dt, variant))
    result = p.run_ilc(
        setup.robot,
        setup.reference,
        surface,
        setup.law,
        trials=trials,
        duration=20.0,
        dt=setup.dt,
        seed=0 if x0 is None else None,
        initial_states=x0,
        engine=engine,
    )
    return result, setup.robot, setup.reference


def arm_config(arm: str, lam: float, variant: str, engine: str, run: dict | None = None, states=None):
    """The `pdtilc run` defaults for this arm, with λ, the variant's ε and the engine."""
    surface: dict[str, float] = {"lam": lam}
    doc: dict = {"robot": {"source": arm}, "surface": surface, "run": {"engine": engine, **(run or {})}}
    if states is not None:
        doc["initial_state"] = {"mode": "explicit", "states": [list(map(float, r)) for r in states]}
    config = parse_config(doc)
    ts = config.Ts if config.Ts is not None else 0.4 * config.duration
    if variant != f"γ={DEFAULT_STEP_GAIN:g}":
        surface["eps"] = variant_eps(p.PredefinedTimeSurface(Ts=ts, lam=lam), config.dt, variant)
        config = parse_config(doc)
    return config


def arm_run(arm: str, lam: float, variant: str, engine: str, run: dict | None = None, states=None) -> tuple:
    exp, result = run_experiment(arm_config(arm, lam, variant, engine, run, states), progress=False)
    return result, exp.robot, exp.reference, exp.initial_states


# ---------------------------------------------------------------- measures
def id_peak(robot: p.Robot, reference: object, t: np.ndarray) -> float:
    """max over joints and samples of |τ| = |M(q_d)·q̈_d + h(q_d, q̇_d)| along the reference [N·m]."""
    qd, vd, ad = sample_reference(reference, t, robot.nv)
    data = robot.model.createData()
    return max(float(np.abs(pin.rnea(robot.model, data, q, v, a)).max()) for q, v, a in zip(qd, vd, ad))


def measures(result: p.ILCResult, tau_peak: float) -> dict[str, float]:
    ts = result.surface.Ts
    mae = result.mae_after_ts.max(axis=1)  # worst joint, per trial
    peak = step = 0.0
    for trial in result.trials:
        after = trial.t >= ts - 1e-12
        peak = max(peak, float(np.abs(trial.u[after]).max()))
        step = max(step, float(np.abs(np.diff(trial.u[after], axis=0)).max()))
    rise = max((mae[k] / mae[k - 1] for k in range(2, len(mae))), default=float("nan"))
    return {
        "floor": float(mae[2:].max()) if len(mae) > 2 else float("nan"),
        "floor_last": float(mae[-1]),
        "mae": mae.tolist(),
        "peak_after_ts": peak,
        "peak_ratio": peak / tau_peak,
        "step_after_ts": step,
        "step_ratio": step / tau_peak,
        "rise": float(rise),
        "peak_whole": float(result.peak_torque.max()),
        "settling_max": float(np.max(result.settling_time[1:])),
    }


def difference(a: p.ILCResult, b: p.ILCResult) -> dict[str, float]:
    dq = max(float(np.abs(x.q - y.q).max()) for x, y in zip(a.trials, b.trials))
    du = max(float(np.abs(x.u - y.u).max()) for x, y in zip(a.trials, b.trials))
    return {"dq": dq, "du": du}


# ---------------------------------------------------------------- the study
def study(quick: bool) -> dict:
    gammas = GAMMAS[:3] if quick else GAMMAS
    if DEFAULT_STEP_GAIN not in gammas:
        gammas = (*gammas, DEFAULT_STEP_GAIN)
    variants = ["legacy", *(f"γ={g:g}" for g in gammas)]
    default = f"γ={DEFAULT_STEP_GAIN:g}"
    rows: list[dict] = []
    t0 = time.perf_counter()
    paper_trials = 4 if quick else 6
    for lam in LAMBDAS:
        cases = [("two_link", None)] + [(arm, None) for arm in ARMS]
        for case, _ in cases:
            for variant in variants:
                if case == "two_link":
                    result, robot, ref = paper_run(lam, variant, "auto", paper_trials)
                    x0 = np.array([t.x0 for t in result.trials])
                    moved, *_ = paper_run(lam, variant, "compiled", paper_trials, x0 + PERTURBATION)
                else:
                    result, robot, ref, x0 = arm_run(case, lam, variant, "compiled")
                    moved, *_ = arm_run(case, lam, variant, "compiled", states=x0 + PERTURBATION)
                tau = id_peak(robot, ref, result.trials[0].t)
                row = {"case": case, "lam": lam, "variant": variant, "eps": eps_of(result)}
                row.update(measures(result, tau))
                row["id_peak"] = tau
                row["sensitivity"] = difference(result, moved)
                rows.append(row)
                log(
                    f"[{time.perf_counter() - t0:6.1f} s] {case:8s} λ={lam:.3f} {variant:10s} ε={row['eps']:.2e} "
                    f"floor {row['floor']:.2e} peak/τ {row['peak_ratio']:.3f} step/τ {row['step_ratio']:.2e} "
                    f"rise {row['rise']:.2f} Δ(x0+1e-13) q {row['sensitivity']['dq']:.1e} "
                    f"u {row['sensitivity']['du']:.1e}"
                )
    # The consistent smooth form: numpy engine only, two_link, fewer trials.
    smooth_rows = []
    for lam in LAMBDAS:
        for variant in (f"smooth γ={DEFAULT_STEP_GAIN:g}", default):
            result, robot, ref = paper_run(lam, variant, "python", 4)
            row = {"case": "two_link", "lam": lam, "variant": variant, "eps": eps_of(result), "engine": "python"}
            row.update(measures(result, id_peak(robot, ref, result.trials[0].t)))
            smooth_rows.append(row)
            log(f"[{time.perf_counter() - t0:6.1f} s] smooth-vs-cap λ={lam:.3f} {variant:14s} floor {row['floor']:.2e}")
    # Engine agreement, compiled against numpy.
    engine_rows = []
    plans = [("two_link", 0.5, v, None) for v in ("legacy", default)]
    full = {} if not quick else {"trials": 3, "duration": 5.0}
    plans += [(arm, 0.5, v, full) for arm in ARMS for v in ("legacy", default)]
    plans += [(arm, lam, default, {"trials": 3, "duration": 5.0}) for arm in ARMS for lam in (LAMBDAS[0], LAMBDAS[2])]
    for case, lam, variant, run in plans:
        if case == "two_link":
            pair = [paper_run(lam, variant, e, 4)[0] for e in ("compiled", "python")]
        else:
            pair = [arm_run(case, lam, variant, e, run)[0] for e in ("compiled", "python")]
        shape = f"{len(pair[0])} × {pair[0].meta['duration']:g} s"
        row = {"case": case, "lam": lam, "variant": variant, "trials": shape, **difference(*pair)}
        engine_rows.append(row)
        log(
            f"[{time.perf_counter() - t0:6.1f} s] engines {case:8s} λ={lam:.3f} {variant:8s} {shape}: "
            f"|Δq| {row['dq']:.1e} rad, |Δu| {row['du']:.1e} N·m"
        )
    return {
        "default_step_gain": DEFAULT_STEP_GAIN,
        "goals": GOALS,
        "legacy_eps": LEGACY_EPS,
        "perturbation": PERTURBATION,
        "paper_trials": paper_trials,
        "rows": rows,
        "smooth": smooth_rows,
        "engines": engine_rows,
        "wall_s": time.perf_counter() - t0,
    }


def eps_of(result: p.ILCResult) -> float:
    return float(result.surface.at_step(result.meta["dt"]).eps or 0.0)


# ---------------------------------------------------------------- tables
def _lam(lam: float) -> str:
    return "1/7" if math.isclose(lam, 1 / 7) else f"{lam:g}"


def _mark(value: float, goal: float, digits: int = 2) -> str:
    text = f"{value:.{digits}g}"
    return text if value <= goal else f"**{text}**"


def markdown(doc: dict) -> str:
    g = doc["goals"]
    lines = [
        f"Regularisation study ({doc['paper_trials']} trials of the paper's Case 1; UR5, Panda, kinova: `pdtilc run` "
        f"defaults, 5 trials of 10 s, Ts = 4 s). floor: worst joint's mean |e| over [Ts, T], max over trials ≥ 3 "
        f"(goal on two_link λ = 0.5: ≤ {g['floor']:g} rad); peak, step: max |u| and max |u(t_i+1) − u(t_i)| over "
        f"t ≥ Ts in every trial, over the inverse-dynamics peak τ_ID along the reference (goals ≤ {g['peak_ratio']:g}, "
        f"≤ {g['step_ratio']:g}); rise: max over trials k ≥ 3 of floor_k / floor_k−1 (goal ≤ {g['rise']:g}); "
        f"x0 ± 1e-13: max |Δq| [rad], |Δu| [N·m] of the compiled engine when every initial state moves by "
        f"{doc['perturbation']:g}. Bold: goal missed.",
        "",
        "| arm | λ | rule | ε [rad] | floor [rad] | peak / τ_ID | step / τ_ID | rise | x0 ± 1e-13: Δq, Δu "
        "| τ_ID [N·m] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        floor_goal = g["floor"] if (r["case"] == "two_link" and r["lam"] == 0.5) else math.inf
        rule = r["variant"] + (" (default)" if r["variant"] == f"γ={doc['default_step_gain']:g}" else "")
        s = r["sensitivity"]
        lines.append(
            f"| {r['case']} | {_lam(r['lam'])} | {rule} | {r['eps']:.2g} | "
            f"{_mark(r['floor'], floor_goal)} | {_mark(r['peak_ratio'], g['peak_ratio'], 3)} | "
            f"{_mark(r['step_ratio'], g['step_ratio'])} | {_mark(r['rise'], g['rise'])} | "
            f"{s['dq']:.1e}, {s['du']:.1e} | {r['id_peak']:.1f} |"
        )
    lines += [
        "",
        "Capped φ' (the rule kept) against the smooth, consistent φ_ε (numpy engine, two_link, 4 trials):",
        "",
        "| λ | form | ε [rad] | floor [rad] | peak / τ_ID | step / τ_ID | rise |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in doc["smooth"]:
        form = (
            "smooth φ_ε, " + r["variant"].split()[1]
            if r["variant"].startswith("smooth")
            else "capped φ', " + r["variant"]
        )
        lines.append(
            f"| {_lam(r['lam'])} | {form} | {r['eps']:.2g} | {r['floor']:.2g} | {r['peak_ratio']:.3f} | "
            f"{r['step_ratio']:.2g} | {r['rise']:.2g} |"
        )
    lines += [
        "",
        f"Compiled against numpy engine, max over all trials and samples (goals ≤ {g['dq']:g} rad, ≤ {g['du']:g} N·m):",
        "",
        "| arm | λ | rule | trials | max \\|Δq\\| [rad] | max \\|Δu\\| [N·m] |",
        "|---|---|---|---|---|---|",
    ]
    for r in doc["engines"]:
        lines.append(
            f"| {r['case']} | {_lam(r['lam'])} | {r['variant']} | {r['trials']} | {_mark(r['dq'], g['dq'])} | "
            f"{_mark(r['du'], g['du'])} |"
        )
    lines += ["", f"Whole study: {doc['wall_s']:.0f} s wall (`python benchmarks/study_numerics.py`)."]
    return "\n".join(lines) + "\n"


def write_into_docs(path: Path, table: str) -> None:
    text = path.read_text(encoding="utf-8")
    begin, end = "<!-- study:begin -->", "<!-- study:end -->"
    if begin not in text or end not in text:
        raise SystemExit(f"{path} has no {begin} … {end} block")
    new = re.sub(re.escape(begin) + r".*?" + re.escape(end), lambda _m: f"{begin}\n{table}{end}", text, flags=re.S)
    path.write_text(new, encoding="utf-8")


def main() -> None:
    root = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=root / "benchmarks" / "numerics_study.json")
    ap.add_argument("--md", type=Path, default=root / "benchmarks" / "numerics_study.md")
    ap.add_argument("--docs", type=Path, default=root / "docs" / "numerics.md")
    ap.add_argument("--quick", action="store_true", help="fewer γ, trials and shorter engine comparisons")
    ap.add_argument("--from-json", type=Path, help="write the tables from a saved study instead of running it")
    args = ap.parse_args()
    if args.from_json:
        doc = json.loads(args.from_json.read_text(encoding="utf-8"))
    else:
        doc = study(args.quick)
        args.json.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    table = markdown(doc)
    args.md.write_text(table, encoding="utf-8")
    if args.docs.is_file():
        write_into_docs(args.docs, table)
    print(table)


if __name__ == "__main__":
    main()
