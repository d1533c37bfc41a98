"""Cost of running learning runs as a Dask sweep, against a plain loop over the same runs.

    python benchmarks/bench_sweep.py [--json benchmarks/sweep_results.json] [--block 16] [--repeats 3]

The runs: two_link with the paper's gains, 5 trials of 10 s (Ts = 4 s), random initial
states of spread 10 and 20. Three ways of running the same block of runs:

1. a plain loop in this process: ``execute_run`` (parse the config, run, build the rows) for
   every run, no Dask, no files;
2. the sweep (``run_sweep``: Dask tasks, results streamed, one Parquet file per run) on a
   ``LocalCluster`` of 1 worker;
3. the same on a ``LocalCluster`` of 2 workers.

Both clusters are started (and warmed by a 2-run sweep) before timing; their start-up is
reported apart. The machine is shared, and its load moves by tens of percent within a minute,
so the three are interleaved: ``--repeats`` rounds of (loop, 1 worker, 2 workers), each on a
new block of ``--block`` runs (new seeds), and the times are summed per way. Overhead with one
worker = Σ sweep₁ / Σ loop − 1 in wall time, and in CPU time (driver, with the scheduler it
hosts, plus workers, against the loop's process), which the other users' load moves far less;
speed-up = Σ sweep₁ / Σ sweep₂ in wall time. The driver's CPU is also split (runs of 20 ms on
1 worker) into an idle part (event loops of the scheduler, nanny and client, as a fraction of a
core) and a part per task (scheduling, transfer, one Parquet file); ``--driver-only`` measures
just that. In the rounds, the driver hosts both clusters, so its CPU counts two idle parts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from dask.distributed import Client, LocalCluster

from pdtilc_pin.app.sweep import parse_sweep
from pdtilc_pin.app.sweep_run import _task, execute_run, run_sweep


def spec_doc(seeds: int, first_seed: int = 0) -> dict:
    return {
        "base": "paper",
        "seeds": seeds,
        "set": {"run.trials": 5, "run.duration": 10.0, "surface.Ts": 4.0, "run.seed": first_seed},
        "axes": {"initial_state.spread": [10.0, 20.0]},
    }


def plain_loop(spec) -> tuple[float, float]:
    cpu0, start = time.process_time(), time.perf_counter()
    for run in spec.runs:
        record = execute_run(_task(spec, run))
        assert record.status == "ok", record.rows[-1]["message"]
    return time.perf_counter() - start, time.process_time() - cpu0


def workers_cpu(cluster: LocalCluster) -> float:
    """CPU seconds used so far by the cluster's worker processes."""
    with Client(cluster.scheduler_address) as client:
        return sum(client.run(time.process_time).values())


def start_cluster(workers: int, folder: Path) -> tuple[LocalCluster, float]:
    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=":0")  # fmt: skip
    elapsed = time.perf_counter() - t0
    warm = parse_sweep(spec_doc(1, first_seed=10_000))
    run_sweep(warm, folder / f"warm{workers}", scheduler=cluster.scheduler_address, progress=False)
    return cluster, elapsed


def timed_sweep(spec, cluster: LocalCluster, folder: Path) -> tuple[float, float, float]:
    """Wall time, the driver's CPU time (with the scheduler, which runs in it) and the workers' CPU time."""
    workers0 = workers_cpu(cluster)
    cpu0, t0 = time.process_time(), time.perf_counter()
    outcome = run_sweep(spec, folder, scheduler=cluster.scheduler_address, progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    assert outcome.complete and outcome.written == len(spec.runs), outcome
    return wall, cpu, workers_cpu(cluster) - workers0


def tiny_doc(seeds: int, first_seed: int) -> dict:
    """Runs of 2 trials of 1 s (about 20 ms each): what the driver spends per task shows."""
    return {
        "base": "paper",
        "seeds": seeds,
        "set": {"run.trials": 2, "run.duration": 1.0, "surface.Ts": 0.5, "run.seed": first_seed},
    }


def driver_costs(folder: Path) -> dict:
    """The driver's CPU: idle (scheduler, nanny and client event loops) and per task, on 1 worker."""
    cluster, _ = start_cluster(1, folder)
    try:
        cpu0, t0 = time.process_time(), time.perf_counter()
        time.sleep(10.0)
        idle = (time.process_time() - cpu0) / (time.perf_counter() - t0)
        costs = {}
        for n in (10, 100):
            spec = parse_sweep(tiny_doc(n, first_seed=1000 * n))
            wall, cpu, _ = timed_sweep(spec, cluster, folder / f"tiny{n}")
            costs[n] = (wall, cpu)
    finally:
        cluster.close()
    (w10, c10), (w100, c100) = costs[10], costs[100]
    per_task = ((c100 - c10) - idle * (w100 - w10)) / 90
    return {"idle_cpu_fraction": idle, "cpu_ms_per_task": 1e3 * per_task, "tiny_runs_per_s": 100 / w100}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default=str(Path(__file__).with_name("sweep_results.json")))
    parser.add_argument("--block", type=int, default=16, help="runs per block (even: 2 spreads)")
    parser.add_argument("--repeats", type=int, default=3, help="rounds of (loop, 1 worker, 2 workers)")
    parser.add_argument("--driver-only", action="store_true", help="only measure the driver's costs (into --json)")
    args = parser.parse_args()
    if args.driver_only:
        with tempfile.TemporaryDirectory() as tmp:
            driver = driver_costs(Path(tmp))
        doc = json.loads(Path(args.json).read_text()) if Path(args.json).is_file() else {}
        doc["driver"] = driver
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
        print(f"driver: {driver}")
        return
    load_before = os.getloadavg()
    times: dict[str, list[float]] = {"loop": [], "sweep1": [], "sweep2": []}
    cpu = {"loop": 0.0, "sweep1_driver": 0.0, "sweep1_workers": 0.0, "sweep2_driver": 0.0, "sweep2_workers": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        driver = driver_costs(folder)
        one, start1 = start_cluster(1, folder)
        two, start2 = start_cluster(2, folder)
        try:
            first = parse_sweep(spec_doc(1, first_seed=20_000))
            execute_run(_task(first, first.runs[0]))  # warm this process too
            for r in range(args.repeats):
                spec = parse_sweep(spec_doc(args.block // 2, first_seed=r * args.block))
                wall, used = plain_loop(spec)
                times["loop"].append(wall)
                cpu["loop"] += used
                for name, cluster in (("sweep1", one), ("sweep2", two)):
                    wall, driver, workers = timed_sweep(spec, cluster, folder / f"{name}-{r}")
                    times[name].append(wall)
                    cpu[f"{name}_driver"] += driver
                    cpu[f"{name}_workers"] += workers
                print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in times.items()), flush=True)
        finally:
            one.close()
            two.close()
    n = args.block * args.repeats
    total = {k: sum(v) for k, v in times.items()}
    result = {
        "runs_per_way": n,
        "run": "two_link, paper gains, 5 trials of 10 s, Ts = 4 s, spread 10 and 20",
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "rounds_s": times,
        "runs_per_s": {k: n / v for k, v in total.items()},
        "cluster_start_s": {"1_worker": start1, "2_workers": start2},
        "cpu_ms_per_run": {k: 1e3 * v / n for k, v in cpu.items()},
        "driver": driver,
        "overhead_1_worker": total["sweep1"] / total["loop"] - 1.0,
        "cpu_overhead_1_worker": (cpu["sweep1_driver"] + cpu["sweep1_workers"]) / cpu["loop"] - 1.0,
        "speedup_2_workers": total["sweep1"] / total["sweep2"],
        "speedup_2_workers_vs_loop": total["loop"] / total["sweep2"],
        "note": "measured on a 2-core machine shared with other users at the same time (see the load averages); "
        "the speed-up is bounded by the cores the others leave free",
    }
    Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    print(
        f"{n} runs each: loop {n / total['loop']:.2f} runs/s, 1 worker {n / total['sweep1']:.2f} runs/s, "
        f"2 workers {n / total['sweep2']:.2f} runs/s; "
        f"overhead with 1 worker {100 * result['overhead_1_worker']:+.1f} % "
        f"(in CPU time {100 * result['cpu_overhead_1_worker']:+.1f} %), "
        f"speed-up with 2 workers {result['speedup_2_workers']:.2f}× "
        f"(vs the loop {result['speedup_2_workers_vs_loop']:.2f}×); "
        f"load average {result['load_average_after'][0]}; wrote {args.json}"
    )


if __name__ == "__main__":
    main()
