"""What safe storage costs: the checkpoint after each trial, the atomic save, the validated load.

    python benchmarks/bench_storage.py [--trials 10] [--duration 20]

On the paper's arm (two_link, dt = 1 ms): the wall time of one trial (compiled kernel), of
one checkpoint write (``ILCResult.save_trials_from``: one trial's ``trial{k}.npz`` plus
``metrics.json``, each fsynced and renamed), of the atomic ``ILCResult.save`` of the whole
run, and of ``ILCResult.load`` with every check. Each is the best of a few repeats.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pdtilc_pin as p
from pdtilc_pin.results import ILCResult


def best_of(fn, repeats: int = 5) -> float:
    """Smallest wall time of ``repeats`` calls [s]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--duration", type=float, default=20.0)
    args = parser.parse_args()
    robot = p.load_robot("two_link")
    setup = (robot, p.SinusoidReference.paper(), p.PredefinedTimeSurface.paper(Ts=8.0), p.PDTypeILC.paper())
    t0 = time.perf_counter()
    result = p.run_ilc(*setup, trials=args.trials, duration=args.duration, seed=0)
    per_trial = (time.perf_counter() - t0) / args.trials
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        result.save_trials_from(folder / "checkpoint", 1)
        last = len(result)
        checkpoint = best_of(lambda: result.save_trials_from(folder / "checkpoint", last))
        save = best_of(lambda: result.save(folder / "run"))
        load = best_of(lambda: ILCResult.load(folder / "run"))
        size = (folder / "run" / "trials.npz").stat().st_size
    print(f"two_link, {args.trials} trials of {args.duration:g} s at dt = 1 ms ({size / 1e6:.1f} MB saved)")
    print("| one trial | checkpoint after it | atomic save of the run | validated load |")
    print("|---|---|---|---|")
    print(f"| {per_trial:.3f} s | {checkpoint:.3f} s ({checkpoint / per_trial:.0%}) | {save:.3f} s | {load:.3f} s |")


if __name__ == "__main__":
    main()
