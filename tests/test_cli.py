"""The pdtilc console script: paper (short), robots, and error reporting."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from pdtilc_pin.app.cli import main


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    code = main(["paper", "--trials", "3", "--duration", "10", "--out", str(out), "--html"])
    assert code == 0
    return out


def test_paper_writes_results_figures_and_report(paper_out):
    for name in (
        "case1/trials.npz",
        "case1/metrics.json",
        "case2/metrics.json",
        "REPORT.md",
        "mae_vs_trial.png",
        "case1_tracking.png",
        "case1_control_trial3.png",
        "case2_tracking_trial3.png",
        "case1_error_log.png",
        "trials.html",
    ):
        assert (paper_out / name).is_file(), name
    doc = json.loads((paper_out / "case1" / "metrics.json").read_text())
    assert len(doc["trials"]) == 3 and doc["trials"][0]["trial"] == 1
    assert {
        "mae_after_ts",
        "max_error_after_ts",
        "rms_surface",
        "settling_time",
        "settling_bound",
        "peak_torque",
        "peak_torque_after_transient",
        "max_torque_step_after_transient",
        "torque_variation_after_transient",
        "rho_max",
    } <= set(doc["trials"][0])


def test_report_sets_claims_beside_measurements(paper_out):
    report = (paper_out / "REPORT.md").read_text()
    assert "## The paper's claims against this run" in report
    assert "below 0.004 from trial 2" in report and "**met**" in report
    # The torque claim is physically impossible for this arm: the report must say so.
    assert "torque below 60 N·m" in report and "**NOT met**" in report
    assert "λ = 1/7, T = 10 s" in report and "T = 30 s (Table 2)" in report
    assert "![mae_vs_trial](mae_vs_trial.png)" in report
    assert "peak \\|u\\| [N·m]" in report and "max step \\|Δu\\| after transient" in report
    assert "tied to dt" in report  # the ε the run used


def test_paper_prints_the_table(capsys, tmp_path):
    assert (
        main(["paper", "--case", "1", "--trials", "2", "--duration", "9", "--out", str(tmp_path), "--no-sensitivity"])
        == 0
    )
    out = capsys.readouterr().out
    assert "Case 1 (λ = 0.5, T = 9 s)" in out and "mean|e| j1 [rad]" in out
    assert not (tmp_path / "case2").exists()


def test_bad_lambda_is_a_clean_error(capsys, tmp_path):
    assert main(["paper", "--lam", "1.0", "--trials", "1", "--duration", "9", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "pdtilc: error:" in err and "0 < λ < 1, got 1.0" in err


def test_duration_not_longer_than_ts(capsys, tmp_path):
    assert main(["paper", "--trials", "1", "--duration", "5", "--out", str(tmp_path)]) == 2
    assert "Ts = 8.0 s must be shorter than the trial duration 5.0 s" in capsys.readouterr().err


def test_robots_lists_arms_with_dof_and_mass():
    out = subprocess.run(
        [sys.executable, "-m", "pdtilc_pin.app.cli", "robots"], capture_output=True, text=True, check=True
    ).stdout
    lines = {line.split()[0]: line.split() for line in out.splitlines()[1:]}
    assert lines["two_link"][1:3] == ["2", "15.000"]
    assert lines["ur5"][1] == "6" and lines["panda"][1] == "7"


def test_run_with_a_config_naming_only_the_robot(tmp_path, capsys):
    config = tmp_path / "ur5.toml"
    config.write_text('[robot]\nsource = "ur5"\n')
    out = tmp_path / "out"
    assert main(["run", str(config), "--trials", "2", "--duration", "3", "--out", str(out), "--html"]) == 0
    text = capsys.readouterr().out
    assert "gains derived from M(q)" in text and "max ρ((I − M⁻¹·H2)⁻¹) = 0.02" in text
    assert (out / "REPORT.md").is_file() and (out / "mae_vs_trial.png").is_file()
    assert (out / "trials.html").stat().st_size > 1_000_000  # UR5 meshes embedded


def test_run_shipped_config_by_name(tmp_path):
    assert main(["run", "paper", "--trials", "1", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "run" / "trials.npz").is_file()


def test_run_missing_config_lists_shipped(tmp_path, capsys):
    assert main(["run", str(tmp_path / "none.toml")]) == 2
    assert "shipped configs are ['paper', 'paper_case2']" in capsys.readouterr().err


def test_divergence_keeps_finished_trials(tmp_path, capsys):
    """A run that diverges in trial 2 saves trial 1 and names trial and time."""
    config = tmp_path / "wild.toml"
    config.write_text(
        '[robot]\nsource = "two_link"\n[reference]\npreset = "paper"\n[surface]\nTs = 0.5\n'
        "[gains]\nH1 = [1500.0, 800.0]\nH2 = [1500.0, 400.0]\n"
        '[run]\ntrials = 2\nduration = 1.0\n[initial_state]\nmode = "explicit"\n'
        "states = [[0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 3.0e4]]\n"
    )
    assert main(["run", str(config), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "trial 2 diverged at t = " in err and "1 trial(s) finished before it are saved" in err
    from pdtilc_pin import ILCResult

    partial = ILCResult.load(tmp_path / "out" / "run_partial")
    assert len(partial) == 1
