"""The ``pdtilc`` console script: ``paper``, ``run``, ``robots``, ``view``, ``robustness``."""

from __future__ import annotations

import argparse
import contextlib
import functools
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import __version__
from ..exceptions import DisturbanceError, DivergenceError, ParameterError, PdtilcError

if TYPE_CHECKING:  # the commands import what they use when they run: `pdtilc --version` loads none of it
    from ..results import ILCResult
    from .config import ExperimentConfig
    from .paper import PaperSetup

__all__ = ["main"]

DESCRIPTION = (
    "Predefined-time PD-type iterative learning control for URDF arms. "
    "`pdtilc paper` reproduces the paper's experiment, `pdtilc run` runs a TOML config on any arm, "
    "`pdtilc view` plays saved trials in Meshcat, `pdtilc robots` lists the arms that load."
)


@contextlib.contextmanager
def _keep_partial(folder: Path) -> Iterator[None]:
    """On divergence, save the trials that finished before it into ``folder`` and say so."""
    try:
        yield
    except (DivergenceError, DisturbanceError) as err:
        if err.partial is not None and len(err.partial) > 0:
            err.partial.save(folder)
            raise type(err)(
                f"{err} — the {len(err.partial)} trial(s) finished before it are saved in {folder}",
                trial=err.trial,
                time=err.time,
                partial=err.partial,
            ) from err
        raise


def _heading(title: str) -> None:
    """A section heading on stderr, where the section's progress lines go (as the cases' ``== Case 1: …``)."""
    print(f"\n== {title}", file=sys.stderr)


def _lam_label(lam: float) -> str:
    return "1/7" if abs(lam - 1 / 7) < 1e-12 else f"{lam:g}"


def _check_paper_args(args: argparse.Namespace) -> None:
    """Refuse bad arguments before anything runs, prints or is written (the checks run_ilc makes)."""
    from ..surface import PredefinedTimeSurface
    from ..trial import TimeGrid

    if args.trials < 1:
        raise ParameterError(f"--trials must be an integer >= 1, got {args.trials}")
    if args.seed < 0:
        raise ParameterError(f"--seed must be a non-negative integer, got {args.seed}")
    surface = PredefinedTimeSurface.paper(lam=args.lam)  # 0 < λ < 1
    TimeGrid(args.duration, args.dt)  # dt > 0, T a whole number of steps
    if not surface.Ts < args.duration:
        raise ParameterError(
            f"the predefined time Ts = {surface.Ts!r} s must be shorter than the trial duration "
            f"{args.duration!r} s, or no error after Ts is measured"
        )


def _paper(args: argparse.Namespace) -> int:
    from ..learning import ProgressPrinter
    from .paper import (
        PAPER_MAE_CLAIM,
        PAPER_TORQUE_CLAIM,
        PaperSetup,
        evaluate_claims,
        identical_x0_run,
        run_paper_case,
    )
    from .parallel import parallel_map, worker_count
    from .plots import write_figures
    from .report import console_table, write_report

    _check_paper_args(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    shown = Path(getattr(args, "published_as", out))  # the folder the outputs are moved into (never the staging one)
    cases = [1, 2] if args.case == "all" else [int(args.case)]
    setup = PaperSetup(lam=args.lam, dt=args.dt)
    start = time.perf_counter()
    runs: dict[str, ILCResult] = {}
    for case in cases:
        print(
            f"== Case {case}: {'with' if case == 2 else 'without'} disturbance, {args.trials} trials of "
            f"{args.duration:g} s, λ = {_lam_label(args.lam)}",
            file=sys.stderr,
        )

    def run_case(case: int) -> ILCResult:
        with _keep_partial(out / f"case{case}_partial"):
            return run_paper_case(
                case,
                trials=args.trials,
                duration=args.duration,
                lam=args.lam,
                seed=args.seed,
                setup=PaperSetup(lam=args.lam, dt=args.dt),  # its own robot: the cases run concurrently
                progress=ProgressPrinter(f"Case {case} "),
            )

    for case, result in zip(cases, parallel_map(run_case, cases)):
        label = f"Case {case}"
        runs[label] = result
        print(f"\n{label} (λ = {_lam_label(args.lam)}, T = {args.duration:g} s)\n{console_table(result)}\n")

    # The sections' runs share nothing with each other: they overlap on the cores (app/parallel.py),
    # all at once (the GIL-free kernel of one fills the gaps of another's Python), the longest first;
    # the cases are saved (compressed; zlib frees the GIL too) meanwhile.
    jobs: dict[str, Callable[[], Any]] = {}
    if not args.no_compare and 1 in cases:
        _heading("Against classic ILC and computed torque: Case 1 with every registered law (--no-compare skips)")
        jobs["compare"] = lambda: _paper_comparison(args, out)
    if not args.no_sensitivity:
        _heading("Sensitivity: λ ∈ {1/7, 0.5, 0.7} and T = 30 s (--no-sensitivity skips)")
        jobs["sensitivity"] = lambda: _sensitivity(args, cases, runs, setup)
        _heading("Ideal and digital mode: the paper's law and realisable (--no-sensitivity skips)")
        jobs["digital"] = lambda: _digital_section(args)
    if "Case 1" in runs and len(runs["Case 1"]) >= 2:
        jobs["identical"] = lambda: identical_x0_run(runs["Case 1"])
    for case in cases:
        jobs[f"save {case}"] = functools.partial(runs[f"Case {case}"].save, out / f"case{case}")
    workers = 1 if worker_count() == 1 else len(jobs)  # PDTILC_WORKERS=1: the serial loop
    done = dict(zip(jobs, parallel_map(lambda job: job(), list(jobs.values()), workers=workers)))
    sections: list[tuple[str, str]] = []
    if "compare" in done:
        sections.append(("Against classic ILC and computed torque", done["compare"]))
    if "sensitivity" in done:
        sections.append(("Sensitivity of the last-trial error", done["sensitivity"]))
    sections.append(("Torque against gravity", _gravity_note(setup)))
    if "digital" in done:
        sections.append(done["digital"])
    sections.append(("Choices made where the paper is ambiguous", _ambiguities(args)))
    figures = write_figures(
        out,
        runs,
        mae_threshold=PAPER_MAE_CLAIM,
        torque_limits=PAPER_TORQUE_CLAIM,
        mae_threshold_label=f"paper's claim {PAPER_MAE_CLAIM:g} rad",
        torque_limits_label="paper's claim",
    )
    if args.html:
        from .visualize import export_html

        figures_html = export_html(runs, out / "trials.html", robot=setup.robot)
        print(f"wrote {shown / figures_html.name}", file=sys.stderr)
    claims = evaluate_claims(runs.get("Case 1"), runs.get("Case 2"), case1_identical=done.get("identical"))
    report = write_report(
        out / "REPORT.md",
        "Predefined-time PD-type ILC: the paper's experiment reproduced",
        runs,
        claims=claims,
        sections=sections,
        figures=figures,
    )
    print("\n== The paper's claims, measured")
    for c in claims:  # wrapped to the terminal's 100 columns (REPORT.md has each claim on one line)
        print(textwrap.fill(f"[{c.verdict:>11}] {c.claim}: {c.measured}", 100, subsequent_indent=" " * 14))
    print(
        f"\nwrote {shown / report.name} and {len(figures)} figures into {shown} in {time.perf_counter() - start:.1f} s"
    )
    return 0


def _paper_in_folder(args: argparse.Namespace) -> int:
    """``pdtilc paper`` in a checked, locked output folder, its outputs published whole (see rundir)."""
    import copy

    from .rundir import RunFolder

    _check_paper_args(args)  # before the folder is created or locked
    out = Path(args.out)
    with RunFolder(out, "pdtilc paper " + " ".join(sys.argv[2:]), kind="paper") as folder:
        staged = copy.copy(args)
        staged.published_as = str(out)
        codes: list[int] = []

        def write(staging: Path) -> None:
            staged.out = str(staging)
            with folder.keep_partial_from(staging):
                codes.append(_paper(staged))

        folder.publish(write, results=["case1", "case2"])
    return codes[0]


def _sensitivity(args: argparse.Namespace, cases: list[int], runs: dict[str, ILCResult], setup: PaperSetup) -> str:
    from ..learning import ProgressPrinter
    from .paper import LAMBDA_READINGS, PaperSetup, run_paper_case
    from .parallel import parallel_map

    lines = [
        "Same seed and initial states as the main run; mean |e| over [Ts, T] at the last trial [rad].",
        "",
        "| variant | " + " | ".join(f"Case {c} j1 | Case {c} j2" for c in cases) + " |",
        "|---|" + "---|---|" * len(cases),
    ]
    variants = [(f"λ = {_lam_label(lam)}, T = {args.duration:g} s", lam, args.duration) for lam in LAMBDA_READINGS]
    variants.append((f"λ = {_lam_label(args.lam)}, T = 30 s (Table 2)", args.lam, 30.0))
    todo = [
        (label, lam, duration, case)
        for label, lam, duration in variants
        for case in cases
        if not (abs(lam - args.lam) < 1e-12 and duration == args.duration)
    ]

    def run(item: tuple[str, float, float, int]) -> ILCResult:
        label, lam, duration, case = item
        return run_paper_case(
            case,
            trials=args.trials,
            duration=duration,
            lam=lam,
            seed=args.seed,
            setup=PaperSetup(lam=lam, dt=setup.dt),  # its own robot: the variants run concurrently
            progress=ProgressPrinter(f"sensitivity {label}, Case {case} "),
        )

    ran = dict(zip(todo, parallel_map(run, todo)))
    for label, lam, duration in variants:
        cells = []
        for case in cases:
            key = (label, lam, duration, case)
            result = ran[key] if key in ran else runs[f"Case {case}"]
            cells += [f"{x:.2e}" for x in result.mae_after_ts[-1]]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _paper_comparison(args: argparse.Namespace, out: Path) -> str:
    """Case 1 with every registered law (the paper's gains for its own; defaults for the others)."""
    from ..laws import LAWS
    from .compare import compare_laws, comparison_section, write_comparison
    from .config import load_config, shipped_configs

    config = load_config(shipped_configs()["paper"]).with_overrides(
        trials=args.trials, duration=args.duration, seed=args.seed, lam=args.lam, dt=args.dt
    )
    comparison = compare_laws(config, list(LAWS))
    write_comparison(comparison, out / "compare")
    return comparison_section(comparison) + "\n\nFigure: `compare/compare_error.png`; numbers: `compare/compare.json`."


def _gravity_note(setup: PaperSetup) -> str:
    import numpy as np

    from .paper import PAPER_TORQUE_CLAIM

    t = np.linspace(0.0, 2 * np.pi / 3, 2001)
    qd, vd, ad = setup.reference.sample(t)
    g1 = np.array([setup.robot.gravity_torque(q)[0] for q in qd])
    tau = np.array([setup.robot.inverse_dynamics(q, v, a) for q, v, a in zip(qd, vd, ad)])
    return (
        f"Along the reference, gravity alone on joint 1 ranges over |g1| ∈ [{np.abs(g1).min():.1f}, "
        f"{np.abs(g1).max():.1f}] N·m and the exact inverse-dynamics torque peaks at "
        f"|τ1| = {np.abs(tau[:, 0]).max():.1f} N·m, |τ2| = {np.abs(tau[:, 1]).max():.1f} N·m. "
        f"A controller that tracks q_d must apply at least this, so the paper's 'below "
        f"{PAPER_TORQUE_CLAIM[0]:g} N·m' for u1 cannot hold for the Table 1 arm; the model was not tuned to meet it."
    )


def _ambiguities(args: argparse.Namespace) -> str:
    return "\n".join(
        [
            f"- Trial length: the text says 20 s, Table 2 says 30 s; this run used {args.duration:g} s "
            "(30 s is in the sensitivity table).",
            f"- 'p = 7' is not a valid λ ∈ (0, 1); this run used λ = {_lam_label(args.lam)} "
            "(1/7 and 0.7 are in the sensitivity table).",
            f"- Integrator: not given in the paper; fixed-step RK4 at dt = {args.dt:g} s.",
            "- The surface keeps the exponential term for the whole trial (tΔ = never): the paper's switch at tΔ "
            "makes S jump, which the H2·Ṡ term turns into an impulse.",
            "- The printed D and C matrices have typos; the arm is the textbook (Spong) model with a symmetric "
            "inertia matrix (docs/paper.md, 'Typos in the printed model').",
            "- The algebraic loop of the closed-loop law is solved exactly with measured q̈: (M − H2)·q̈ = u0 + d − h.",
        ]
    )


def _digital_section(args: argparse.Namespace) -> tuple[str, str]:
    """The paper's law and the realisable one in ideal, digital and noisy digital mode (Case 1 setup)."""
    from .config import load_config, shipped_configs
    from .robustness import SCENARIOS, report_section, run_robustness

    config = load_config(shipped_configs()["paper"]).with_overrides(
        trials=args.trials, duration=args.duration, seed=args.seed, Ts=min(8.0, 0.4 * args.duration)
    )
    rows = run_robustness(
        config,
        laws=("paper", "realisable"),
        scenarios=SCENARIOS[:3],
        ablations=False,  # the two laws themselves (`pdtilc robustness` runs the ablations too)
        progress=lambda line: print(line, file=sys.stderr),
    )
    return report_section(rows)


LAWS_HELP = "registered laws, comma- or space-separated: --laws paper,pd or --laws paper pd"
"""Every list option (``--laws``, ``view --trial``) takes both spellings, and may be repeated (docs/conventions.md)."""


def _items(values: list[str] | None) -> list[str]:
    """``["a,b", "c"]`` → ``["a", "b", "c"]``: a list option's values, comma- or space-separated."""
    return [x.strip() for v in values or [] for x in v.split(",") if x.strip()]


def _trials(values: list[str] | None) -> list[int] | None:
    """``view --trial 1,10`` / ``--trial 1 10`` → ``[1, 10]`` (None: every trial)."""
    items = _items(values)
    if not items:
        return None
    if not all(x.isdigit() for x in items):
        raise ParameterError(f"--trial takes trial numbers (1-based), comma- or space-separated; got {values!r}")
    return [int(x) for x in items]


def _laws(values: list[str] | None) -> list[str]:
    """``--laws a,b`` and ``--laws a b`` (and a mix): the names, checked against the registry; [] when not given."""
    from .compare import parse_laws

    return parse_laws(",".join(_items(values))) if _items(values) else []


def _config_source(name: str) -> Path:
    """A config file path, or the path of a shipped config called ``name``."""
    from .config import shipped_configs

    source = Path(name)
    shipped = shipped_configs()
    if not source.is_file() and name in shipped:
        source = shipped[name]
    if not source.is_file():
        raise PdtilcError(f"config file not found: {name!r}; shipped configs are {sorted(shipped)}")
    return source


def _robustness(args: argparse.Namespace) -> int:
    from .config import load_config
    from .robustness import robustness_console, run_robustness, write_robustness
    from .rundir import RunFolder

    source = _config_source(args.config)
    config = load_config(source).with_overrides(trials=args.trials, duration=args.duration, seed=args.seed)
    start = time.perf_counter()
    out = Path(args.out) if args.out else config.output_dir("robustness")
    with RunFolder(out, "pdtilc robustness " + " ".join(sys.argv[2:]), kind="robustness") as folder:
        rows = run_robustness(
            config, laws=tuple(_laws(args.laws)) or None, progress=lambda line: print(line, file=sys.stderr)
        )
        meta = {"config": str(source), "trials": config.trials, "duration": config.duration, "seed": config.seed}
        paths = folder.publish(lambda staging: write_robustness(rows, staging, meta=meta), results=[])
    print(robustness_console(rows))
    print(f"\nwrote {', '.join(str(p) for p in paths)} in {time.perf_counter() - start:.1f} s")
    return 0


def _load_run_config(args: argparse.Namespace) -> ExperimentConfig:
    """The config file (or shipped config) named on the command line, with its overrides."""
    from .config import load_config

    source = _config_source(args.config)
    config = load_config(source).with_overrides(
        trials=args.trials,
        duration=args.duration,
        out=getattr(args, "out", None),
        seed=args.seed,
        engine=args.engine,
        html=True if getattr(args, "html", False) else None,
    )
    law = getattr(args, "law", None)
    return config.for_law(law) if law else config


def _run(args: argparse.Namespace) -> int:
    from ..learning import ProgressPrinter
    from .experiment import run_experiment, summary, write_outputs
    from .rundir import RunFolder, config_fingerprint

    config = _load_run_config(args)
    start = time.perf_counter()
    out = config.output_dir()
    with RunFolder(out, f"pdtilc run {' '.join(sys.argv[2:]) or args.config}") as folder:
        fingerprint = config_fingerprint(config)
        if args.resume:
            resume = folder.load_checkpoint(fingerprint)
            print(
                f"resuming from {folder.checkpoint_dir}: {len(resume)} of {config.trials} trials done", file=sys.stderr
            )
        else:
            resume = None
            dropped = folder.discard_checkpoint()
            if dropped:
                print(
                    f"note: discarded the checkpoint of an interrupted run ({dropped} trials); --resume continues one",
                    file=sys.stderr,
                )
        extra = {"seed": config.seed, "config": config.source_file}
        progress = folder.checkpointer(fingerprint, extra, ProgressPrinter(f"{Path(config.robot).stem} "))
        with folder.keep_partial("run_partial"):
            exp, result = run_experiment(config, progress=progress, resume=resume)
        result.meta["config_hash"] = fingerprint[0]
        kept = (
            f"the {len(result)} finished trials are saved in {folder.checkpoint_dir} (the same command with --resume "
            "writes the outputs without running them again)"
        )
        folder.publish(
            lambda staging: write_outputs(exp, result, staging, html=config.html), results=["run"], kept=kept
        )
    print(summary(exp, result))
    print(
        f"\nwrote {out / 'REPORT.md'}, figures and the saved run ({out / 'run'}) in {time.perf_counter() - start:.1f} s"
    )
    return 0


def _compare(args: argparse.Namespace) -> int:
    from ..laws import LAWS
    from .compare import compare_laws, comparison_console, write_comparison
    from .rundir import RunFolder

    laws = _laws(args.laws) or list(LAWS)
    config = _load_run_config(args)
    start = time.perf_counter()
    out = Path(args.out) if args.out else config.output_dir("compare")
    with RunFolder(out, "pdtilc compare " + " ".join(sys.argv[2:]), kind="compare") as folder:
        comparison = compare_laws(config, laws)
        written = folder.publish(lambda staging: write_comparison(comparison, staging), results=[])
    print(comparison_console(comparison))
    for o in comparison.outcomes:
        if o.diverged:
            print(f"{o.law}: {o.diverged}")
    print(f"\nwrote {', '.join(p.name for p in written)} into {out} in {time.perf_counter() - start:.1f} s")
    return 0


def _dryrun(args: argparse.Namespace) -> int:
    from .dryrun import progress_bar, run_dryrun, summary, write_dryrun
    from .rundir import RunFolder

    config = _load_run_config(args)
    if config.trials > 1000 or config.duration * config.trials > 3600:
        print("note: a long dry run (wall-clock time = trials × duration)", file=sys.stderr)
    out = Path(args.out) if args.out else config.output_dir("dryrun")
    start = time.perf_counter()
    with RunFolder(out, "pdtilc dryrun " + " ".join(sys.argv[2:]), kind="dryrun") as folder:
        run = run_dryrun(config, bar=None if args.no_progress else progress_bar())
        written = folder.publish(lambda staging: write_dryrun(run, staging), results=[])
    print(summary(run))
    print(f"\nwrote {', '.join(p.name for p in written)} into {out} in {time.perf_counter() - start:.1f} s")
    return 0


LIVE_SPEED, LIVE_FPS = 1.0, 30.0
"""``pdtilc view``'s live playback: simulated seconds per second, frames per second sent to the viewer."""


def _view(args: argparse.Namespace) -> int:
    from .visualize import HTML_FPS, HTML_SPEED, export_html, load_results, view_live

    if args.html:
        from .rundir import write_file_into

        def render(tmp: Path) -> None:  # called once the folder is checked and locked
            export_html(
                load_results(args.results),
                tmp,
                trials=_trials(args.trial),
                speed=HTML_SPEED if args.speed is None else args.speed,
                fps=HTML_FPS if args.fps is None else args.fps,
            )

        path = write_file_into(args.html, render, "pdtilc view " + " ".join(sys.argv[2:]))
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): open it in a browser, use Animations → play/time")
        return 0
    results = load_results(args.results)
    frames = view_live(
        results,
        trials=_trials(args.trial),
        speed=LIVE_SPEED if args.speed is None else args.speed,
        fps=LIVE_FPS if args.fps is None else args.fps,
        print_fn=lambda line: print(line, end="" if line.startswith("\r") else "\n", flush=True),
    )
    print(f"\nplayed {frames} frames.")
    if args.hold is None:
        print("The server stays up until Ctrl-C.")
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            return 0
    time.sleep(args.hold)
    return 0


def _sweep(args: argparse.Namespace) -> int:
    target = Path(args.target)
    if target.is_dir():
        if not args.summary:
            raise PdtilcError(f"{str(target)!r} is a folder: give --summary to summarise it, or a sweep .toml to run")
        out = target
    else:
        from .sweep import load_sweep, scheduler_address
        from .sweep_run import describe, run_sweep

        scheduler_address(args.scheduler)
        spec = load_sweep(target)
        out = Path(args.out or spec.out or Path("results") / "sweep" / target.stem)
        print(f"sweep {target}: {spec.points} points × {spec.seeds} seeds = {len(spec.runs)} runs → {out}")
        outcome = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers)
        print(describe(outcome, out))
        if outcome.interrupted:
            return 130
        if not outcome.complete:
            return 1
    if args.summary:
        from .sweep_summary import write_summary

        table, written = write_summary(out)
        print(table)
        print(f"\nwrote {', '.join(p.name for p in written)} into {out}")
    return 0


def _robots(args: argparse.Namespace) -> int:
    from ..robot import available_robots, load_robot

    print(f"{'name':<12} {'DOF':>4} {'mass [kg]':>10}  joints")
    for name in available_robots():
        robot = load_robot(name)
        locked = f"  (locked: {', '.join(robot.locked_joints)})" if robot.locked_joints else ""
        print(f"{name:<12} {robot.nv:>4} {robot.total_mass:>10.3f}  {', '.join(robot.joint_names)}{locked}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pdtilc``."""
    from ..laws import LAWS
    from ..sim import ENGINES
    from .paper import PAPER_DURATION, PAPER_TRIALS

    parser = argparse.ArgumentParser(prog="pdtilc", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("paper", help="reproduce the paper's experiment (Case 1 and Case 2)")
    p.add_argument(
        "--case",
        choices=["1", "2", "all"],
        default="all",
        help="1: no disturbance, 2: with d(t) = [3·sin t, 1 − e^(−t)], all: both (default)",
    )
    p.add_argument(
        "--trials", type=int, default=PAPER_TRIALS, help=f"learning trials per case (default {PAPER_TRIALS})"
    )
    p.add_argument("--duration", type=float, default=PAPER_DURATION, help="trial length T [s] (default 20)")
    p.add_argument("--lam", type=float, default=0.5, help="surface exponent λ in (0, 1) (default 0.5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random initial states (default 0)")
    p.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s] (default 0.001)")
    p.add_argument("--out", default="results/paper", help="output folder (default results/paper)")
    p.add_argument("--no-sensitivity", action="store_true", help="skip the λ and T = 30 s sensitivity runs")
    p.add_argument("--no-compare", action="store_true", help="skip the comparison with the other registered laws")
    p.add_argument("--html", action="store_true", help="also write trials.html (Meshcat animation)")
    p.set_defaults(func=_paper_in_folder)

    c = sub.add_parser("run", help="run an experiment described by a TOML config (only [robot] source is required)")
    c.add_argument("config", help="path to a .toml config, or a shipped one: paper, paper_case2")
    c.add_argument("--trials", type=int, help="override run.trials")
    c.add_argument("--duration", type=float, help="override run.duration [s]")
    c.add_argument("--seed", type=int, help="override run.seed")
    c.add_argument("--engine", choices=list(ENGINES), help="override run.engine")
    c.add_argument("--law", choices=list(LAWS), help="override law.type (its parameters from [law.<name>])")
    c.add_argument("--out", help="override output.dir (default: results/run/<config>)")
    c.add_argument("--html", action="store_true", help="also write trials.html (Meshcat animation)")
    c.add_argument("--resume", action="store_true", help="continue the interrupted run saved in OUT/checkpoint")
    c.set_defaults(func=_run)

    m = sub.add_parser(
        "compare", help="run several laws on one experiment (same robot, reference, initial states) side by side"
    )
    m.add_argument("config", help="path to a .toml config, or a shipped one: paper, paper_case2")
    m.add_argument("--laws", nargs="+", action="extend", help=f"{LAWS_HELP} (default: every registered law)")
    m.add_argument("--trials", type=int, help="override run.trials")
    m.add_argument("--duration", type=float, help="override run.duration [s]")
    m.add_argument("--seed", type=int, help="override run.seed")
    m.add_argument("--engine", choices=list(ENGINES), help="override run.engine")
    m.add_argument("--out", help="output folder (default: <output.dir>/compare, else results/compare/<config>)")
    m.set_defaults(func=_compare)

    v = sub.add_parser("view", help="play saved trials in Meshcat (browser), or write them as one HTML page")
    v.add_argument("results", help="a folder written by `pdtilc paper` or `pdtilc run` (or one saved run)")
    v.add_argument(
        "--trial",
        nargs="+",
        action="extend",
        help="play only these trials: --trial 1,10 or --trial 1 10 (default: all)",
    )
    v.add_argument(
        "--speed", type=float, help="simulated seconds per second (default: 1 live, 2 with --html, as paper/run --html)"
    )
    v.add_argument("--fps", type=float, help="frames per second (default: 30 live, 20 with --html, as paper --html)")
    v.add_argument("--html", help="write a standalone HTML page to this file instead of serving")
    v.add_argument("--hold", type=float, help="seconds to keep serving after playing (default: until Ctrl-C)")
    v.set_defaults(func=_view)

    w = sub.add_parser("sweep", help="run a sweep of configs on Dask (resumable), or summarise a sweep folder")
    w.add_argument("target", help="a sweep .toml to run, or a sweep folder (with --summary)")
    w.add_argument("--out", help="sweep folder (default: [output] dir, else results/sweep/<file name>)")
    w.add_argument("--scheduler", help="tcp://HOST:PORT of a running Dask scheduler (default: a local cluster)")
    w.add_argument("--workers", type=int, help="worker processes of the local cluster (default: one per core)")
    w.add_argument("--summary", action="store_true", help="write SUMMARY.md, summary.json and figures into the folder")
    w.set_defaults(func=_sweep)

    b = sub.add_parser("robustness", help="scenario table: ideal, digital, noise, delay, saturation, payload, d_nr")
    b.add_argument("config", help="path to a .toml config, or a shipped one: paper, paper_case2")
    b.add_argument("--laws", nargs="+", action="extend", help=f"{LAWS_HELP} (default: every registered law)")
    b.add_argument("--trials", type=int, help="override run.trials")
    b.add_argument("--duration", type=float, help="override run.duration [s]")
    b.add_argument("--seed", type=int, help="override run.seed")
    b.add_argument("--out", help="output folder (default: <output.dir>/robustness, else results/robustness/<config>)")
    b.set_defaults(func=_robustness)

    d = sub.add_parser(
        "dryrun", help="the controller at its period in wall-clock time against the simulated robot, before a robot"
    )
    d.add_argument("config", help="path to a .toml config, or a shipped one: paper, paper_case2")
    d.add_argument("--trials", type=int, help="override run.trials")
    d.add_argument("--duration", type=float, help="override run.duration [s]")
    d.add_argument("--seed", type=int, help="override run.seed")
    d.add_argument("--out", help="output folder (default: <output.dir>/dryrun, else results/dryrun/<config>)")
    d.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    d.set_defaults(func=_dryrun, engine=None)

    r = sub.add_parser("robots", help="list the robots that load, with DOF and mass")
    r.set_defaults(func=_robots)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pdtilc`` console script."""
    if (sys.argv[1:] if argv is None else argv) == ["--version"]:  # without building the parser (the registries)
        print(f"pdtilc {__version__}")
        return 0
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except PdtilcError as err:
        print(f"pdtilc: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pdtilc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
