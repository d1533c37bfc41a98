"""The README's numbers come from a run, not from a keyboard: regenerate and compare."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from pdtilc_pin.app.paper import PaperSetup, run_paper_case
from pdtilc_pin.app.report import markdown_table

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def case1():
    return run_paper_case(1)  # the defaults of `pdtilc paper`: 10 trials, 20 s, λ = 0.5, seed 0


@pytest.fixture(scope="module")
def text() -> str:
    return README.read_text(encoding="utf-8")


def _readme_table(text: str) -> str:
    match = re.search(r"^\| trial \|.*?(?=\n\n)", text, flags=re.S | re.M)
    assert match, "README has no per-trial table"
    return match.group(0).strip()


def _bullets(text: str) -> str:
    start = text.index("- **Met:**")
    return text[start : text.index("## Any URDF arm")]


def test_readme_table_is_the_default_paper_run(case1, text):
    assert _readme_table(text) == markdown_table(case1).strip()


def test_readme_verdicts_quote_the_run(case1, text):
    """The figures in the Met / Not met bullets, each against the run, at the precision written."""
    bullets = " ".join(_bullets(text).split())
    mae = case1.mae_after_ts
    assert f"({mae[1].max():.1e} rad at trial 2".replace("e-0", "e-") in bullets
    assert f"at most {mae[2:].max():.1e} rad after)".replace("e-0", "e-") in bullets
    assert "by more than three orders of magnitude" in bullets and 1e3 < 0.004 / mae[1:].max() < 1e4
    assert f"ρ((I − M⁻¹·H2)⁻¹) ≤ {np.max(case1.rho_max):.4f}" in bullets
    setup = PaperSetup()
    t = np.linspace(0.0, 2 * np.pi / 3, 2001)
    qd, vd, ad = setup.reference.sample(t)
    g1 = np.abs([setup.robot.gravity_torque(q)[0] for q in qd])
    tau = np.abs([setup.robot.inverse_dynamics(q, v, a) for q, v, a in zip(qd, vd, ad)])
    assert f"needs {g1.min():.0f}–{g1.max():.0f} N·m" in bullets
    assert f"peaks at ≈ {tau[:, 0].max():.0f} N·m" in bullets
    peak = case1.peak_torque_after_transient[-1]
    assert f"the measured peak after {case1.metrics[-1].transient_s:g} s is ≈ {peak[0]:.0f} N·m" in bullets
    assert f"u2 ≈ {peak[1]:.1f} N·m" in bullets
    s_before = max(float(np.abs(tr.s[tr.t < case1.surface.Ts]).max()) for tr in case1.trials[1:])
    assert f"|S| up to ≈ {s_before:.1g} rad/s" in bullets
    late = float(np.max(case1.settling_time[1:] - case1.settling_bound[1:]))
    assert f"up to {late:.1f} s after the exact surface dynamics S ≡ 0 would" in bullets
    arrival = float(case1.surface.surface_settling_time(0.0, 1e12, 1e-12))
    assert f"from ė(0) = 1e12 rad/s S ≡ 0 reaches e = 0 at {arrival:.3f} s > Ts" in bullets


def _short(x: float) -> str:
    return f"{x:.1e}".replace("e-0", "e-")


def test_readme_states_theorem_3s_premise_measured_both_ways(case1, text):
    """Random x0 (the paper's) against trial 1's x0 repeated: max |S| over t ≥ 0.1 s in trials 2–10."""
    from pdtilc_pin.app.paper import identical_x0_run, surface_after

    bullets = " ".join(_bullets(text).split())
    rnd, same = surface_after(case1)[1:], surface_after(identical_x0_run(case1))[1:]
    assert f"with the paper's random x0 it stays {rnd.min():.2g}–{rnd.max():.2g} rad/s" in bullets
    assert f"it is {_short(same[0])} rad/s at trial 2 and at most {_short(same[1:].max())} rad/s after" in bullets
    assert same[1:].max() < rnd.min() / 10


def test_readme_comparison_table_is_pdtilc_compare_paper(text):
    from pdtilc_pin.app.compare import compare_laws, comparison_table
    from pdtilc_pin.app.config import load_config, shipped_configs
    from pdtilc_pin.laws import LAWS

    comparison = compare_laws(load_config(shipped_configs()["paper"]), list(LAWS), progress=False)
    table = comparison_table(comparison)
    assert table in text, table


def test_readme_states_the_two_commands(text):
    assert "pip install . && pdtilc paper --out results/" in text
    assert 'pip install -e ".[test,mujoco]" && python -m pytest' in text


def test_readme_explains_arimotos_former_slowness_with_the_measured_reason(text):
    """The figures of the arimoto bullet, from benchmarks/claims_study.json (`python benchmarks/claims_study.py`)."""
    import json

    study = json.loads((README.parent / "benchmarks" / "claims_study.json").read_text(encoding="utf-8"))
    a = study["arimoto_omega10"]
    worst = np.array(a["worst_mae_after_ts_random_x0"])
    ratios = a["ratio_of_successive_trials"]
    bullets = " ".join(text.split())
    assert f"it needed {int(np.argmax(worst < 1e-3)) + 1} trials to reach 1e-3 rad" in bullets
    assert f"agree with the random-x0 run to a relative {a['max_relative_difference']:.0e}" in bullets
    assert f"rises from {ratios[0]:.2f} to {ratios[-1]:.2f}" in bullets
    assert a["max_relative_difference"] < 1e-7  # the initial states are not the cause
    assert study["surface_settling_edot0_1e12"] == pytest.approx(8.117, abs=1e-3)
