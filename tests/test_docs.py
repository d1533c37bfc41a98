"""The repository stands alone and its prose states what the code does (numbers checked, links resolve)."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
PAGES = [
    "README.md",
    "CONTRIBUTING.md",
    "CHANGELOG.md",
    *sorted(str(p.relative_to(ROOT)) for p in ROOT.glob("docs/*.md")),
]


def _tracked_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
        return [ROOT / line for line in out.splitlines() if line]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (an sdist): every file
        return [p for p in ROOT.rglob("*") if p.is_file() and ".git" not in p.parts]


def test_nothing_refers_outside_the_repository():
    needles = ["DESIGN" + ".md", "STYLE" + ".md", "../" + "shared"]
    offenders = []
    for path in _tracked_files():
        if path.suffix in {".png", ".npz", ".so", ".stl", ".dae"} or not path.is_file():
            continue
        text = path.read_text(encoding="utf-8", errors="ignore")
        offenders += [f"{path.relative_to(ROOT)}: {n}" for n in needles if n in text]
    assert not offenders, offenders


@pytest.mark.parametrize("page", PAGES)
def test_relative_links_resolve(page):
    text = (ROOT / page).read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        assert (ROOT / page).parent.joinpath(target).exists(), f"{page} links to a missing {target}"


def test_docs_exist_and_changelog_has_an_unreleased_section():
    for name in ("mathematics.md", "paper.md", "architecture.md"):
        assert (ROOT / "docs" / name).stat().st_size > 2000, name
    assert "## [Unreleased]" in (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")


def test_license_matches_pyproject():
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert 'license = { text = "BSD-3-Clause" }' in pyproject
    license_text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert license_text.startswith("BSD 3-Clause License") and "the pdtilc_pin developers" in license_text
    assert "Neither the name of the copyright holder" in license_text  # clause 3


def _bench():
    spec = importlib.util.spec_from_file_location("bench_speed", ROOT / "benchmarks" / "bench_speed.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_speed_section_is_generated_from_results_json():
    bench = _bench()
    report = json.loads((ROOT / "benchmarks" / "results.json").read_text(encoding="utf-8"))
    block = bench.readme_block(report)
    assert block in README, "README's speed block is stale: python benchmarks/bench_speed.py --readme-only"
    assert README.count(bench.BEGIN) == 1 and README.count(bench.END) == 1


def test_speed_block_never_prints_nan():
    bench = _bench()
    report = json.loads((ROOT / "benchmarks" / "results.json").read_text(encoding="utf-8"))
    report["paper"]["cli_wall_s"] = None  # what --quick leaves unmeasured
    block = bench.readme_block(report)
    assert "nan" not in block.lower() and "s wall" not in block


def test_readme_gain_margin_is_what_the_code_does():
    import inspect

    from pdtilc_pin.laws import PDTypeILC
    from pdtilc_pin.laws.paper import default_gains

    margin = PDTypeILC.DEFAULT_MARGIN
    assert inspect.signature(default_gains).parameters["margin"].default == margin
    text = " ".join(README.split())
    assert f"at least 2·margin = {2 * margin:g} (`[gains] margin`, default {margin:g})" in text
    assert f"ρ((I − M⁻¹·H2)⁻¹) ≤ 1/{2 * margin - 1:g} ≈ {1 / (2 * margin - 1):.4f}" in text
    math_doc = " ".join((ROOT / "docs" / "mathematics.md").read_text(encoding="utf-8").split())
    assert f"= 1/{2 * margin - 1:g} ≈ {1 / (2 * margin - 1):.4f} for margin = {margin:g}" in math_doc


@pytest.mark.slow
def test_readme_rho_measured_on_panda():
    """The README quotes the largest ρ of `pdtilc run examples/panda.toml`: run it and compare."""
    import numpy as np

    from pdtilc_pin.app.config import load_config
    from pdtilc_pin.app.experiment import run_experiment

    _, result = run_experiment(load_config(ROOT / "examples" / "panda.toml"), progress=None)
    rho = float(np.max(result.rho_max))
    text = " ".join(README.split())
    assert f"the largest ρ of `pdtilc run examples/panda.toml` is {rho:.4f}" in text
    assert rho < 1.0


def _size_mb(text: str, pattern: str) -> float:
    match = re.search(pattern, " ".join(text.split()))
    assert match, pattern
    return float(match.group(1))


@pytest.mark.slow
def test_readme_html_sizes(tmp_path):
    """The page sizes the README quotes, within 10 %: the paper's 20 trials, and Panda's meshes."""
    from pdtilc_pin.app.config import parse_config
    from pdtilc_pin.app.experiment import run_experiment
    from pdtilc_pin.app.paper import run_paper_case
    from pdtilc_pin.app.visualize import export_html

    case = run_paper_case(1)  # Case 2 has the same frames and labels of the same length
    paper_page = export_html({"Case 1": case, "Case 2": case}, tmp_path / "paper.html").stat().st_size / 1e6
    claimed = _size_mb(README, r"the 20 trials of `pdtilc paper --html` make ≈ ([0-9.]+) MB")
    assert paper_page == pytest.approx(claimed, rel=0.1)
    config = parse_config({"robot": {"source": "panda"}, "run": {"trials": 1, "duration": 1.0}, "surface": {"Ts": 0.5}})
    exp, result = run_experiment(config, progress=None)
    panda_page = export_html(result, tmp_path / "panda.html", robot=exp.robot).stat().st_size / 1e6
    assert panda_page == pytest.approx(_size_mb(README, r"Panda's alone make ≈ ([0-9.]+) MB"), rel=0.1)


@pytest.mark.parametrize("page", PAGES)
def test_cited_tests_exist(page):
    """A page that says "checked by tests/x.py::test_y" names a test that exists."""
    text = (ROOT / page).read_text(encoding="utf-8")
    for path, name in re.findall(r"(tests/[a-z_]+\.py)::([a-z_0-9]+)", text):
        assert (ROOT / path).is_file(), f"{page} cites a missing {path}"
        assert re.search(rf"^def {name}\(", (ROOT / path).read_text(encoding="utf-8"), flags=re.M), (
            f"{page} cites {path}::{name}, which does not exist"
        )
    for name in re.findall(r"`(test_[a-z_0-9]+)`", text):  # a bare test name: in some test file
        assert any(
            re.search(rf"^def {name}\(", p.read_text(encoding="utf-8"), flags=re.M)
            for p in (ROOT / "tests").glob("*.py")
        ), f"{page} cites {name}, which no test file defines"
