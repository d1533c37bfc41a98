"""What safe storage costs: the checkpoint after each trial, the atomic save, the validated load.

    python benchmarks/bench_storage.py [--trials 10] [--duration 20] [--json benchmarks/storage.json]

On the paper's arm (two_link, dt = 1 ms): the wall time of one trial (compiled kernel), of
one checkpoint write (``ILCResult.save_trials_from``: one trial's ``trial{k}.npz`` plus
``metrics.json``, each fsynced and renamed), of the atomic ``ILCResult.save`` of the whole
run, and of ``ILCResult.load`` with every check. Each is the best of a few repeats.

Also the size of the saved run before and after the compressed format (format 1: the raw
float64 arrays, as ``np.savez``; format 2: :func:`pdtilc_pin.results.encode_array`, lossless),
``np.savez_compressed`` for comparison, and whether the load gives every array back bit for bit;
``--json`` writes them with the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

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
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = parser.parse_args()
    load_before = [round(x, 2) for x in os.getloadavg()]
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
        metrics_size = (folder / "run" / "metrics.json").stat().st_size
        back = ILCResult.load(folder / "run")
        exact = all(
            np.array_equal(getattr(a, name).view(np.int64), getattr(b, name).view(np.int64))
            for a, b in zip(result.trials, back.trials)
            for name in a.ARRAYS
        )
        plain = result._arrays(range(1, len(result) + 1))
        raw_save = best_of(lambda: np.savez(folder / "raw.npz", **plain), 3)
        raw_size = (folder / "raw.npz").stat().st_size
        raw_load = best_of(lambda: [a.copy() for a in np.load(folder / "raw.npz").values()], 3)
        zipped_save = best_of(lambda: np.savez_compressed(folder / "zipped.npz", **plain), 1)
        zipped_size = (folder / "zipped.npz").stat().st_size
    print(f"two_link, {args.trials} trials of {args.duration:g} s at dt = 1 ms ({size / 1e6:.1f} MB saved)")
    print("| one trial | checkpoint after it | atomic save of the run | validated load |")
    print("|---|---|---|---|")
    print(f"| {per_trial:.3f} s | {checkpoint:.3f} s ({checkpoint / per_trial:.0%}) | {save:.3f} s | {load:.3f} s |")
    print(
        f"trials.npz: {raw_size / 1e6:.2f} MB raw (format 1), {zipped_size / 1e6:.2f} MB np.savez_compressed, "
        f"{size / 1e6:.2f} MB format 2; metrics.json {metrics_size} B; bit-exact load: {exact}"
    )
    if args.json:
        doc = {
            "command": f"python benchmarks/bench_storage.py --trials {args.trials} --duration {args.duration:g}",
            "run": f"two_link, {args.trials} trials of {args.duration:g} s, dt = 1 ms (the paper's Case 1)",
            "trials_npz_mb": {
                "format_1_raw": round(raw_size / 1e6, 2),
                "np_savez_compressed": round(zipped_size / 1e6, 2),
                "format_2": round(size / 1e6, 2),
            },
            "metrics_json_bytes": metrics_size,
            "load_is_bit_exact": exact,
            "save_s": {
                "format_1_raw": round(raw_save, 3),
                "np_savez_compressed": round(zipped_save, 3),
                "format_2_atomic": round(save, 3),
            },
            "load_s": {"format_1_raw_no_checks": round(raw_load, 3), "format_2_validated": round(load, 3)},
            "one_trial_s": round(per_trial, 3),
            "checkpoint_s": round(checkpoint, 3),
            "load_average_before": load_before,
            "load_average_after": [round(x, 2) for x in os.getloadavg()],
            "cpus": os.cpu_count(),
            "note": "best of repeats, on a machine shared with other jobs (see load)",
        }
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
