"""Shared driver of the example scripts: load the TOML beside the script, run, write outputs."""

from __future__ import annotations

import argparse
from pathlib import Path

from pdtilc_pin.app.config import load_config
from pdtilc_pin.app.experiment import run_experiment, summary, write_outputs

HERE = Path(__file__).resolve().parent


def run_example(config_name: str, description: str, argv: list[str] | None, *, short: dict) -> int:
    """Run ``examples/<config_name>``; ``--short`` applies ``short`` (fewer/shorter trials, for CI)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--short", action="store_true", help="a quick run (used by CI)")
    parser.add_argument("--out", help="output folder (default: the config's output.dir)")
    parser.add_argument("--html", action="store_true", help="also write trials.html")
    args = parser.parse_args(argv)
    config = load_config(HERE / config_name)
    config = config.with_overrides(out=args.out, html=True if args.html else None, **(short if args.short else {}))
    exp, result = run_experiment(config, progress=True)
    write_outputs(exp, result, config.output_dir(), html=config.html)
    print(summary(exp, result))
    print(f"\nresults in {config.output_dir()}")
    return 0
