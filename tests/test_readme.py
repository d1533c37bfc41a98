"""The README's numbers come from a run, not from a keyboard: regenerate and compare."""

from __future__ import annotations

import re
from pathlib import Path

from pdtilc_pin.app.paper import run_paper_case
from pdtilc_pin.app.report import markdown_table

README = Path(__file__).resolve().parents[1] / "README.md"


def _readme_table() -> str:
    text = README.read_text(encoding="utf-8")
    match = re.search(r"^\| trial \|.*?(?=\n\n)", text, flags=re.S | re.M)
    assert match, "README has no per-trial table"
    return match.group(0).strip()


def test_readme_table_is_the_default_paper_run():
    result = run_paper_case(1)  # the defaults of `pdtilc paper`: 10 trials, 20 s, λ = 0.5, seed 0
    assert _readme_table() == markdown_table(result).strip()


def test_readme_comparison_table_is_pdtilc_compare_paper():
    from pdtilc_pin.app.compare import compare_laws, comparison_table
    from pdtilc_pin.app.config import load_config, shipped_configs
    from pdtilc_pin.laws import LAWS

    comparison = compare_laws(load_config(shipped_configs()["paper"]), list(LAWS), progress=False)
    table = comparison_table(comparison)
    text = README.read_text(encoding="utf-8")
    assert table in text, table


def test_readme_states_the_two_commands():
    text = README.read_text(encoding="utf-8")
    assert "pip install . && pdtilc paper --out results/" in text
    assert 'pip install -e ".[test]" && python -m pytest' in text
