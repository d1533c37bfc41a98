"""Speed of the simulator against the bare Pinocchio calls it needs, measured in one run.

    python benchmarks/bench_speed.py [--json benchmarks/results.json] [--quick] [--update-readme]
    python benchmarks/bench_speed.py --laws-only [--json PATH]  # the per-law floor table alone
    python benchmarks/bench_speed.py --readme-only     # rewrite the README's block from the JSON

For two_link, UR5 and Panda: the cost of one controlled RK4 stage of the real
simulator (compiled kernel and numpy reference engine), the cost of the bare Pinocchio
calls one stage needs (crba + nonLinearEffects, called from Python, and from C++),
and their ratio; the wall time of the full ``pdtilc paper`` (both cases, 20 trials of
20 s), of one 20 s trial of UR5 and of Panda; the peak memory of a 10-trial paper
run; batched Monte Carlo trials per second against B. Prints a table, writes JSON.

Per law of the registry and robot (``"laws"``): the stage against its own floor
(``"ratio_vs_floor"``, goal ≤ :data:`GOAL`), the bare C++ cost of the Pinocchio algorithms that
stage cannot avoid — ABA (the plant's forward dynamics), + one RNEA for a law whose feedback
uses the model, + crba at the samples where ρ is measured (one stage in four) — each timed in
C++ by the kernel's ``time_terms`` in the same process, right after the stage; beside it
``"ratio_vs_cpp"`` against crba + nonLinearEffects, the C++ loop's own share (``"loop_us"``, the
rest is the Python adapter: sampling the reference, allocating the outputs, ρ), and the
digital mode's period against its floor (4·substeps plant ABAs + RNEA + crba as above).
Stage costs and floors are CPU time (best of several runs), so that other processes on a shared
machine do not enter them; the trial and paper wall times and the batch rates are wall time.

The README's speed section is generated from the JSON (:func:`readme_block`, between the
markers below), and ``tests/test_docs.py`` checks that it still is.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import pdtilc_pin as p
from pdtilc_pin import kernel
from pdtilc_pin.app.config import parse_config
from pdtilc_pin.app.experiment import build_experiment
from pdtilc_pin.batch import run_ilc_batch
from pdtilc_pin.exceptions import DivergenceError
from pdtilc_pin.laws import LAWS
from pdtilc_pin.sim import DigitalSettings, TimeGrid, simulate_trial

GOAL = 1.3
"""Every law's stage should cost at most this times its floor (issue: one C++ loop)."""


def best_of(fn, repeats: int, clock=time.process_time) -> float:
    """Smallest time of ``repeats`` calls [s] (the least disturbed by other load).

    CPU time of the process by default: on a shared machine the time spent waiting for a core is
    not counted (the kernel's C++ timers count their thread's CPU time too); pass
    ``time.perf_counter`` for wall time.
    """
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return min(times)


def bare_python_call(robot: p.Robot, q: np.ndarray, v: np.ndarray, calls: int = 20000) -> float:
    """Seconds per crba + nonLinearEffects pair, called from Python."""
    model, data = robot.model, robot.data

    def loop():
        for _ in range(calls):
            pin.crba(model, data, q)
            pin.nonLinearEffects(model, data, q, v)

    return best_of(loop, 5) / calls


def bare_cpp_call(robot: p.Robot, q: np.ndarray, v: np.ndarray, calls: int = 200000) -> float:
    """Seconds per crba + nonLinearEffects pair inside the kernel (no Python in the loop)."""
    compiled = kernel.build_kernel(kernel.load_kernel(), robot.model)
    return best_of(lambda: compiled.bare_calls(q, v, calls), 5) / calls


def cpp_terms(robot: p.Robot, q: np.ndarray, v: np.ndarray, reps: int = 20000) -> dict[str, float]:
    """Seconds per call, timed in C++ (best of 5): aba, rnea, crba, nle, crba_nle, mu (crba + eigenvalues)."""
    compiled = kernel.build_kernel(kernel.load_kernel(), robot.model)
    return dict(compiled.time_terms(q, v, reps, 5))


def measures_mu(law) -> bool:
    """True when the law's ρ is a function of μ = eig(M⁻¹·R): the kernel forms M at every sample."""
    return law.rho_matrix() is not None and law.rho_uses_mass


def stage_floor(terms: dict[str, float], law, steps: int) -> float:
    """Seconds a stage of this law cannot go below: ABA, + RNEA (model-based), + crba at the samples (ρ needs M)."""
    form = law.form()
    floor = terms["aba"] + (terms["rnea"] if form.model else 0.0)
    return floor + (terms["crba"] * (steps + 1) / (4 * steps) if measures_mu(law) else 0.0)


def _timed_calls(fn) -> tuple[float, dict[str, float]]:
    """(CPU time [s], the kernel's calls of its last trial) of one call of fn."""
    seen: list[dict[str, float]] = []
    real = {name: getattr(kernel, name) for name in ("run_ideal", "run_digital")}

    def spy(name: str):
        def run(*args, **kwargs):
            result = real[name](*args, **kwargs)
            seen.append(result.calls)
            return result

        return run

    for name in real:
        setattr(kernel, name, spy(name))
    try:
        t0 = time.process_time()
        fn()
        spent = time.process_time() - t0
    finally:
        for name, fn_ in real.items():
            setattr(kernel, name, fn_)
    return spent, seen[-1]


def law_costs(robot_name: str, law_name: str, duration: float) -> dict[str, object]:
    """One law on one robot: its ideal stage and digital period against their floors, in this process."""
    doc = {"robot": {"source": robot_name}, "law": {"type": law_name}, "run": {"duration": duration}}
    if robot_name == "two_link":
        doc["reference"] = {"preset": "paper"}
    exp = build_experiment(parse_config(doc))
    robot, law = exp.robot, exp.law
    grid = TimeGrid(duration, 1e-3)
    x0 = exp.initial_states[0]

    def trial(**kw):
        return simulate_trial(robot, exp.reference, exp.surface, law, x0, None, grid, engine="compiled", **kw)

    runs = [_timed_calls(trial) for _ in range(5)]
    spent, calls = min(runs, key=lambda r: r[0])
    stages = 4 * grid.steps
    stage = spent / stages
    terms = cpp_terms(robot, robot.neutral() + 0.1, np.full(robot.nv, 0.3))
    floor = stage_floor(terms, law, grid.steps)
    loop = calls["seconds"] / stages
    algorithms = terms["aba"] + (terms["rnea"] if law.form().model else 0.0)
    mu = terms["mu"] * calls["crba"] / stages  # crba + eigenvalues at the samples, from the C++ timer
    entry: dict[str, object] = {
        "stage_us": stage * 1e6,
        "loop_us": loop * 1e6,
        "floor_us": floor * 1e6,
        "ratio_vs_floor": stage / floor,
        "ratio_vs_cpp": stage / terms["crba_nle"],
        # Where a stage's time goes [µs]: ABA (+ RNEA), crba + μ at the samples (their C++ timings times the
        # calls the trial made), the rest of the C++ loop, and Python around the kernel (stage − loop).
        "split_us": {
            "aba_rnea": algorithms * 1e6,
            "crba_and_mu": mu * 1e6,
            "loop_rest": (loop - mu - algorithms) * 1e6,
            "python": (stage - loop) * 1e6,
        },
        "trial_s": duration,
        "calls_per_stage": {k: calls[k] / stages for k in ("aba", "rnea", "crba", "eig")},
        "terms_us": {k: v * 1e6 for k, v in terms.items()},
    }
    settings = DigitalSettings()
    try:
        runs = [_timed_calls(lambda: trial(digital=settings)) for _ in range(3)]
    except DivergenceError as err:  # the paper's law cannot run sampled (docs/digital.md)
        entry["digital"] = {"refused": str(err).split(";")[0]}
        return entry
    spent, calls = min(runs, key=lambda r: r[0])
    period = spent / grid.steps
    dfloor = 4 * settings.substeps * terms["aba"] + (terms["rnea"] if law.form().model else 0.0)
    dfloor += terms["crba"] if measures_mu(law) else 0.0
    entry["digital"] = {
        "period_us": period * 1e6,
        "loop_us": calls["seconds"] / grid.steps * 1e6,
        "floor_us": dfloor * 1e6,
        "ratio_vs_floor": period / dfloor,
    }
    return entry


def laws_table(duration: float) -> dict[str, dict[str, object]]:
    """law_costs for every robot and law, printed as it goes."""
    out: dict[str, dict[str, object]] = {}
    print(
        f"{'robot':<9} {'law':<16} {'stage':>8} {'C++ loop':>8} {'floor':>8} {'vs floor':>8} {'vs crba+nle':>11} "
        f"{'digital vs floor':>16}"
    )
    for robot_name in ("two_link", "ur5", "panda"):
        out[robot_name] = {}
        for law_name in LAWS:
            e = law_costs(robot_name, law_name, duration)
            out[robot_name][law_name] = e
            d = e["digital"]
            shown = f"{d['ratio_vs_floor']:.2f}" if "ratio_vs_floor" in d else "refused"
            print(
                f"{robot_name:<9} {law_name:<16} {e['stage_us']:>5.2f} µs {e['loop_us']:>5.2f} µs "
                f"{e['floor_us']:>5.2f} µs {e['ratio_vs_floor']:>8.2f} {e['ratio_vs_cpp']:>11.2f} {shown:>16}"
            )
    worst = max(e["ratio_vs_floor"] for r in out.values() for e in r.values())
    print(f"worst ratio_vs_floor: {worst:.2f} (goal ≤ {GOAL})")
    return out


def experiment_for(name: str):
    if name == "two_link":
        robot = p.load_robot("two_link")
        return robot, p.SinusoidReference.paper(), p.PredefinedTimeSurface.paper(), p.PDTypeILC.paper()
    exp = build_experiment(parse_config({"robot": {"source": name}, "run": {"duration": 20.0}}))
    return exp.robot, exp.reference, exp.surface, exp.law


def stage_cost(name: str, engine: str, duration: float) -> float:
    """Seconds per controlled RK4 stage: one trial's wall time / (4·steps)."""
    robot, ref, surface, law = experiment_for(name)
    grid = TimeGrid(duration, 1e-3)
    x0 = np.concatenate([robot.neutral() + 0.05, np.zeros(robot.nv)])
    if name == "two_link":
        x0 = np.array([1.0, -2.0, 0.5, 3.0])
    run = lambda: simulate_trial(robot, ref, surface, law, x0, None, grid, engine=engine)  # noqa: E731
    return best_of(run, 3 if engine == "compiled" else 1) / (4 * grid.steps)


def paper_wall_time() -> float:
    """Wall time of `pdtilc paper --no-sensitivity` (both cases, 20 trials of 20 s, figures, report)."""
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "pdtilc_pin.app.cli", "paper", "--no-sensitivity", "--out", out],
            check=True,
            capture_output=True,
        )
        return time.perf_counter() - t0


def paper_simulation_time() -> float:
    """Wall time of the 20 trials alone (both cases), in this process."""
    from pdtilc_pin.app.paper import run_paper_case

    t0 = time.perf_counter()
    run_paper_case(1)
    run_paper_case(2)
    return time.perf_counter() - t0


def peak_memory_mib() -> tuple[float, float, float]:
    """Memory of one 10-trial paper case in a fresh process [MiB].

    Returns (peak resident set of the process, resident set after the imports alone,
    peak of the allocations traced during the run — numpy arrays included).
    """
    code = (
        "import resource, tracemalloc; from pdtilc_pin.app.paper import run_paper_case; "
        "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss; tracemalloc.start(); r = run_paper_case(1); "
        "peak = tracemalloc.get_traced_memory()[1]; "
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, base, peak)"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    return float(out[-3]) / 1024, float(out[-2]) / 1024, float(out[-1]) / 2**20


def one_trial_time(name: str) -> float:
    robot, ref, surface, law = experiment_for(name)
    x0 = np.concatenate([robot.neutral() + 0.05, np.zeros(robot.nv)])
    trial = lambda: simulate_trial(robot, ref, surface, law, x0, None, TimeGrid(20.0, 1e-3))  # noqa: E731
    return best_of(trial, 3, time.perf_counter)


def batch_rates(sizes: list[int], trials: int, duration: float, repeats: int = 2) -> dict[int, float]:
    """Trials per second for B runs of the paper's setup advanced together (best of ``repeats``).

    One warm-up batch first: the first call pays for the thread pool and the first kernel call,
    which made B = 1 look slower than it is (and B = 2 more than twice as fast on 2 cores).
    """
    robot, ref, surface, law = experiment_for("two_link")
    run_ilc_batch(robot, ref, surface, law, seeds=[0], trials=1, duration=duration)
    rates = {}
    for b in sizes:
        run = lambda: run_ilc_batch(robot, ref, surface, law, seeds=list(range(b)), trials=trials, duration=duration)  # noqa: E731,B023
        rates[b] = b * trials / best_of(run, repeats, time.perf_counter)
    return rates


README = Path(__file__).resolve().parents[1] / "README.md"
BEGIN = "<!-- speed: generated by `python benchmarks/bench_speed.py` from benchmarks/results.json; do not edit -->"
END = "<!-- speed: end of generated block -->"


def _us(x: float | None) -> str:
    return "–" if x is None or x != x else f"{x:.2f} µs" if x < 10 else f"{x:.1f} µs"


def readme_block(report: dict) -> str:
    """The README's speed table and figures, from a results.json document."""
    m = report["machine"]
    lines = [
        BEGIN,
        "| robot | DOF | stage, compiled | stage, numpy | crba + nle from Python | crba + nle in C++ "
        "| ratio (stage / Python calls) | 20 s trial |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in report["robots"].items():
        lines.append(
            f"| {name} | {r['dof']} | {_us(r['stage_compiled_us'])} | {_us(r['stage_numpy_us'])} "
            f"| {_us(r['bare_pinocchio_python_us'])} | {_us(r['bare_pinocchio_cpp_us'])} | **{r['ratio']:.2f}** "
            f"| {r['trial_20s_s']:.3f} s |"
        )
    laws = report.get("laws")
    if laws:
        robots = list(laws)
        lines += [
            "",
            f"Every law's compiled stage against its floor (ABA, + RNEA for a model-based law, + crba at the samples "
            f"where ρ needs M, each timed in C++ in the same run; goal ≤ {GOAL:g}), and in brackets against crba + nle "
            f"in C++ (CPU time, {laws[robots[0]][next(iter(laws[robots[0]]))]['trial_s']:g} s trials):",
            "",
            "| law | " + " | ".join(robots) + " |",
            "|---|" + "---|" * len(robots),
        ]
        for law in laws[robots[0]]:
            cells = [f"{laws[r][law]['ratio_vs_floor']:.2f} ({laws[r][law]['ratio_vs_cpp']:.2f})" for r in robots]
            lines.append(f"| {law} | " + " | ".join(cells) + " |")
    paper = report["paper"]
    two = report["robots"]["two_link"]
    numpy_paper = two["stage_numpy_us"] * 1e-6 * 4 * 20000 * 20
    rates = {int(k): v for k, v in report["batch_trials_per_s"].items()}
    wall = paper.get("cli_wall_s")
    lines += [
        "",
        "- `pdtilc paper --no-sensitivity --out DIR` (both cases, 20 trials of 20 s, the comparison, figures and "
        "report; no sensitivity runs, no digital section, no HTML): "
        + (f"{wall:.1f} s wall; " if wall is not None and wall == wall else "")
        + f"the 20 trials alone {paper['simulation_s']:.2f} s (on the numpy engine ≈ {numpy_paper:.0f} s).",
        f"- Peak memory of a 10-trial paper run: {paper['peak_rss_mib']:.0f} MiB resident "
        f"({paper['import_rss_mib']:.0f} MiB after the imports alone); the allocations traced during "
        f"the run peak at {paper['traced_peak_mib']:.0f} MiB.",
        "- Batched Monte Carlo (`pdtilc_pin.batch.run_ilc_batch`, paper setup): "
        + ", ".join(f"B = {b}: {v:.0f} trials/s" for b, v in sorted(rates.items()))
        + (
            f"; B = 2 runs {rates[2] / rates[1]:.2f}× as many trials per second as B = 1"
            if 1 in rates and 2 in rates
            else ""
        )
        + f" ({m['cores']} cores; the kernel releases the GIL)"
        + (
            f". A speed-up above {min(2, m['cores'])} from B = 1 to B = 2 means that B = 1 was timed with one-time "
            "start-up costs (the benchmark now warms up first): rerun it"
            if {1, 2} <= set(rates) and rates[2] / rates[1] > 1.05 * min(2, m["cores"])
            else ""
        )
        + ".",
        f"- Measured with Python {m['python']}, Pinocchio {m['pinocchio']}, {m['cores']} cores, kernel {m['kernel']}"
        + ("; stage costs in CPU time, the trial, paper and batch figures in wall time." if laws else "."),
        END,
    ]
    return "\n".join(lines)


def update_readme(report: dict, readme: Path = README) -> None:
    """Replace the README's generated speed block."""
    text = readme.read_text(encoding="utf-8")
    start, end = text.index(BEGIN), text.index(END) + len(END)
    readme.write_text(text[:start] + readme_block(report) + text[end:], encoding="utf-8")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--json", help="where to write the JSON table (default benchmarks/results.json; --quick: not written)"
    )
    parser.add_argument("--quick", action="store_true", help="shorter runs (a rough table in seconds)")
    parser.add_argument("--update-readme", action="store_true", help="rewrite the README's speed block from the JSON")
    parser.add_argument("--readme-only", action="store_true", help="only rewrite the README block from the JSON")
    parser.add_argument(
        "--laws-only", action="store_true", help='only the per-law floor table, merged into the JSON as "laws"'
    )
    parser.add_argument(
        "--law-duration", type=float, default=10.0, help="trial length of the per-law timings [s] (config default)"
    )
    args = parser.parse_args()
    json_path = args.json or (None if args.quick else "benchmarks/results.json")
    if args.readme_only:
        update_readme(json.loads(Path(args.json or "benchmarks/results.json").read_text()))
        print(f"rewrote the speed block of {README}")
        return 0
    if kernel.kernel_status() != "compiled":
        print(f"warning: {kernel.kernel_status()}; only the numpy engine is measured", file=sys.stderr)
    if args.laws_only:
        path = Path(args.json or "benchmarks/results.json")
        report = json.loads(path.read_text()) if path.is_file() else {}
        report["laws"] = laws_table(args.law_duration)
        path.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote the laws of {path}")
        if args.update_readme:
            update_readme(report)
        return 0
    duration = 2.0 if args.quick else 20.0
    report: dict[str, object] = {
        "machine": {
            "python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "pinocchio": pin.__version__,
            "kernel": kernel.kernel_status(),
        },
        "robots": {},
    }
    print(
        f"{'robot':<9} {'DOF':>3} {'stage, compiled':>16} {'stage, numpy':>13} {'bare pin (Py)':>14} "
        f"{'bare pin (C++)':>15} {'ratio':>6} {'numpy ratio':>11} {'20 s trial':>10}"
    )
    for name in ("two_link", "ur5", "panda"):
        robot, _, _, law = experiment_for(name)
        q = robot.neutral() + 0.1
        v = np.full(robot.nv, 0.3)
        py_call = bare_python_call(robot, q, v)
        cpp_call = bare_cpp_call(robot, q, v) if kernel.kernel_status() == "compiled" else float("nan")
        compiled = stage_cost(name, "compiled", duration) if kernel.kernel_status() == "compiled" else float("nan")
        floor = (
            stage_floor(cpp_terms(robot, q, v), law, int(round(duration / 1e-3)))
            if kernel.kernel_status() == "compiled"
            else float("nan")
        )
        numpy_stage = stage_cost(name, "python", min(duration, 2.0))
        trial = one_trial_time(name) if not args.quick else compiled * 4 * 20000
        entry = {
            "dof": robot.nv,
            "stage_compiled_us": compiled * 1e6,
            "stage_numpy_us": numpy_stage * 1e6,
            "bare_pinocchio_python_us": py_call * 1e6,
            "bare_pinocchio_cpp_us": cpp_call * 1e6,
            "ratio": compiled / py_call,
            "ratio_vs_cpp": compiled / cpp_call,
            "floor_us": floor * 1e6,
            "ratio_vs_floor": compiled / floor,
            "ratio_numpy": numpy_stage / py_call,
            "trial_20s_s": trial,
        }
        report["robots"][name] = entry
        print(
            f"{name:<9} {robot.nv:>3} {compiled * 1e6:>13.2f} µs {numpy_stage * 1e6:>10.1f} µs "
            f"{py_call * 1e6:>11.2f} µs {cpp_call * 1e6:>12.2f} µs {entry['ratio']:>6.2f} "
            f"{entry['ratio_numpy']:>11.1f} {trial:>8.3f} s"
        )
    sim = paper_simulation_time()
    wall = paper_wall_time() if not args.quick else None
    peak, base, traced = peak_memory_mib()
    rates = batch_rates([1, 2, 4, 8], trials=2 if args.quick else 5, duration=10.0 if not args.quick else 9.0)
    report["paper"] = {
        "cli_wall_s": wall,
        "simulation_s": sim,
        "peak_rss_mib": peak,
        "import_rss_mib": base,
        "traced_peak_mib": traced,
    }
    report["batch_trials_per_s"] = {str(k): v for k, v in rates.items()}
    if kernel.kernel_status() == "compiled":
        print()
        report["laws"] = laws_table(min(duration, args.law_duration))
    shown_wall = f"{wall:.2f} s wall" if wall is not None else "wall time not measured (--quick)"
    print(
        f"\npdtilc paper (both cases, 20 trials of 20 s, figures and report): {shown_wall}; "
        f"the 20 trials alone: {sim:.2f} s"
    )
    print(
        f"peak memory of a 10-trial paper run: {peak:.0f} MiB resident ({base:.0f} MiB after the imports alone); "
        f"allocations traced during the run peak at {traced:.1f} MiB"
    )
    print("batched Monte Carlo (paper setup): " + ", ".join(f"B={k}: {v:.1f} trials/s" for k, v in rates.items()))
    if json_path is None:
        print("not written (--quick; give --json PATH to keep it)")
        return 0
    Path(json_path).parent.mkdir(parents=True, exist_ok=True)
    Path(json_path).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {json_path}")
    if args.update_readme:
        update_readme(report)
        print(f"rewrote the speed block of {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
