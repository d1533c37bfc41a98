"""The README's main-job figures are those of benchmarks/main_job.json (``python benchmarks/bench_main_job.py``)."""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_main_job_figures_are_the_benchmark_json():
    d = json.loads((ROOT / "benchmarks" / "main_job.json").read_text(encoding="utf-8"))
    text = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    assert d["command"] == "pdtilc paper --out DIR --html"
    assert f"{d['wall_s']:.1f} s wall and {d['cpu_s']:.1f} s CPU" in text
