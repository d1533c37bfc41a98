"""The README's main job, ``pdtilc paper --out DIR --html`` in full: total wall time and where it goes.

    python benchmarks/bench_main_job.py [--workers N] [--out benchmarks/main_job.json]

Runs the command in a fresh Python process (import time included) and times, inside it, each
stage of ``pdtilc paper`` (start and end, from the command's start): the two cases, the
comparison with every law, the sensitivity runs, the digital (robustness) section, the
identical-x0 run of the claims, the figures, the HTML page and the report. The compare,
sensitivity, digital and identical-x0 stages run concurrently (app/parallel.py), so their
spans overlap. Also written: the process's CPU time, the load average before and after
(``os.getloadavg``) and the core count. ``--workers 1`` sets ``PDTILC_WORKERS=1``: the serial
loop, for comparison. Writes benchmarks/main_job.json (or ``--out``).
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

ROOT = Path(__file__).resolve().parents[1]

# Run inside the child: wrap the stages, run the CLI, print the spans as JSON on the last line.
CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
spans = []
from pdtilc_pin.app import cli, visualize

def timed(owner, name, stage):
    real = getattr(owner, name, None)
    if real is None:  # an older version without this stage function
        return
    def wrapper(*a, **kw):
        start = time.perf_counter() - t0
        try:
            return real(*a, **kw)
        finally:
            spans.append({"stage": stage, "start_s": round(start, 3), "end_s": round(time.perf_counter() - t0, 3)})
    setattr(owner, name, wrapper)

imported = time.perf_counter() - t0
timed(cli, "run_paper_case", "run_paper_case (each call)")
timed(cli, "_paper_comparison", "compare (every law + ablations)")
timed(cli, "_sensitivity", "sensitivity (λ and T = 30 s)")
timed(cli, "_digital_section", "digital section (robustness cells)")
timed(cli, "identical_x0_run", "identical-x0 run (claims)")
timed(cli, "write_figures", "figures")
timed(visualize, "export_html", "HTML page")
timed(cli, "write_report", "report")
code = cli.main(["paper", "--out", sys.argv[1], "--html"])
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"code": code, "import_s": round(imported, 3), "spans": spans,
                  "cpu_s": round(ru.ru_utime + ru.ru_stime, 2), "in_process_s": round(time.perf_counter() - t0, 2)}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=None, help="PDTILC_WORKERS for the run (default: all cores)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "main_job.json"))
    parser.add_argument("--src", default=str(ROOT / "src"), help="the package source to run (default: this tree's)")
    args = parser.parse_args()
    env = dict(os.environ)
    if args.workers is not None:
        env["PDTILC_WORKERS"] = str(args.workers)
    env["PYTHONPATH"] = os.pathsep.join([args.src, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    load_before = [round(x, 2) for x in os.getloadavg()]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-c", CHILD, str(Path(tmp) / "results")], env=env, capture_output=True, text=True
        )
        wall = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"the run failed:\n{done.stderr[-3000:]}")
    inner = json.loads(done.stdout.strip().splitlines()[-1])
    spans = inner["spans"]
    stages: dict[str, dict[str, float]] = {}
    for s in spans:
        entry = stages.setdefault(s["stage"], {"calls": 0, "first_start_s": s["start_s"], "last_end_s": 0.0})
        entry["calls"] += 1
        entry["first_start_s"] = min(entry["first_start_s"], s["start_s"])
        entry["last_end_s"] = max(entry["last_end_s"], s["end_s"])
        entry["span_s"] = round(entry["last_end_s"] - entry["first_start_s"], 3)
    result = {
        "command": "pdtilc paper --out DIR --html",
        "benchmark": "python benchmarks/bench_main_job.py" + (f" --workers {args.workers}" if args.workers else ""),
        "workers": args.workers or "all cores",
        "src": os.path.relpath(args.src, ROOT),
        "wall_s": round(wall, 2),
        "cpu_s": inner["cpu_s"],
        "import_s": inner["import_s"],
        "stages": stages,
        "load_before": load_before,
        "load_after": [round(x, 2) for x in os.getloadavg()],
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "note": "stages overlap (compare, sensitivity, digital and identical-x0 run concurrently); "
        "times measured on the machine as it was (see load): the goal is for the idle 2-core machine",
    }
    Path(args.out).write_text(json.dumps(result, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    print(json.dumps(result, indent=2, ensure_ascii=False))


if __name__ == "__main__":
    main()
