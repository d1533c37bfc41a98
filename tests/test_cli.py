"""The pdtilc console script: paper (short), robots, and error reporting."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

import pdtilc_pin as p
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
        main(
            ["paper", "--case", "1", "--trials", "2", "--duration", "9", "--out", str(tmp_path), "--no-sensitivity"]
            + ["--html"]
        )
        == 0
    )
    printed = capsys.readouterr()
    out = printed.out
    assert "Case 1 (λ = 0.5, T = 9 s)" in out and "mean|e| ≥ Ts" in out and "worst / mean over the 2 joints" in out
    assert not (tmp_path / "case2").exists()
    # The paths printed are the final ones, never the hidden staging folder the outputs are written in first.
    assert f"wrote {tmp_path / 'trials.html'}\n" in printed.err and "staging" not in printed.err + out
    # Each section's progress lines come under a heading.
    assert "\n== Against classic ILC and computed torque" in printed.err
    assert "\n== The paper's claims, measured\n" in out
    wide = [line for line in out.splitlines() if len(line) > 100 and not line.startswith("wrote ")]
    assert not wide, wide  # tables and claims fit 100 columns (docs/conventions.md)


def test_bad_lambda_is_a_clean_error(capsys, tmp_path):
    out = tmp_path / "never"
    assert main(["paper", "--lam", "1.0", "--trials", "1", "--duration", "9", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert "pdtilc: error:" in captured.err and "0 < λ < 1, got 1.0" in captured.err
    # Refused before anything runs: no case header, no output folder.
    assert captured.out == "" and captured.err.startswith("pdtilc: error:") and not out.exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--trials", "0"], "--trials must be an integer >= 1, got 0"),
        (["--seed", "-1"], "--seed must be a non-negative integer, got -1"),
        (["--dt", "0.003", "--duration", "10"], "must be a whole number of steps"),
    ],
)
def test_paper_arguments_are_checked_first(capsys, tmp_path, args, message):
    assert main(["paper", *args, "--out", str(tmp_path / "never")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and message in captured.err and not (tmp_path / "never").exists()


def test_version_is_the_package_version(capsys):
    from pdtilc_pin import __version__

    assert main(["--version"]) == 0 and capsys.readouterr().out.strip() == f"pdtilc {__version__}"
    with pytest.raises(SystemExit) as exit_:  # the parser's own --version (after other options) says the same
        main(["--version", "paper"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"pdtilc {__version__}"


def test_version_loads_neither_numpy_nor_pinocchio():
    """`pdtilc --version` is quick because it imports no numerical library (pdtilc_pin imports lazily)."""
    code = (
        "import sys; from pdtilc_pin.app.cli import main; assert main(['--version']) == 0; "
        "heavy = sorted({'numpy', 'pinocchio', 'matplotlib', 'yourdfpy'} & set(sys.modules)); "
        "assert not heavy, heavy"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr


def test_help_is_plain_text_and_every_option_explains_itself():
    from pdtilc_pin.app.cli import build_parser

    parser = build_parser()
    assert "``" not in parser.format_help() and ":mod:" not in parser.format_help()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in subparsers.choices.items():
        for action in sub._actions:
            if action.dest != "help":
                assert action.help, f"pdtilc {name} {action.option_strings or action.dest} has no help"


def test_shipped_config_writes_into_results_of_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "paper_case2", "--trials", "1", "--duration", "9"]) == 0
    assert (tmp_path / "results" / "run" / "paper_case2" / "run" / "metrics.json").is_file()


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
    assert "gains derived from M(q)" in text and "max ρ((I − B·H2)⁻¹) over every sample of every trial = 0.02" in text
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


def test_list_options_take_commas_or_spaces():
    """`--laws a,b` and `--laws a b` (and a mix) mean the same to every command (docs/conventions.md)."""
    from pdtilc_pin.app.cli import _laws, _trials, build_parser

    for command in ("compare", "robustness"):
        for given in (["pd,paper"], ["pd", "paper"], ["pd,", "paper"]):
            args = build_parser().parse_args([command, "paper", "--laws", *given])
            assert _laws(args.laws) == ["pd", "paper"], (command, given)
        assert _laws(build_parser().parse_args([command, "paper"]).laws) == []  # not given: every law
    with pytest.raises(p.ConfigError, match="'nope' is not a registered law"):
        _laws(["pd", "nope"])
    args = build_parser().parse_args(["compare", "paper", "--laws", "pd", "--laws", "paper,arimoto"])  # repeated
    assert _laws(args.laws) == ["pd", "paper", "arimoto"]
    for given in (["1,10"], ["1", "10"], ["1", "--trial", "10"]):
        assert _trials(build_parser().parse_args(["view", "results", "--trial", *given]).trial) == [1, 10], given
    assert _trials(build_parser().parse_args(["view", "results"]).trial) is None
    with pytest.raises(p.ParameterError, match="--trial takes trial numbers"):
        _trials(["1,x"])


def test_default_output_folders_follow_one_pattern(tmp_path, monkeypatch):
    """results/<command>/<config> under the working folder, for every command (docs/conventions.md)."""
    from pdtilc_pin.app.cli import _load_run_config, build_parser

    monkeypatch.chdir(tmp_path)
    for command in ("run", "compare", "dryrun"):
        config = _load_run_config(build_parser().parse_args([command, "paper"]))
        assert config.output_dir(command) == Path("results") / command / "paper"
    assert build_parser().parse_args(["paper"]).out == "results/paper"
    # The examples write under the working folder, never into the repository they were read from.
    examples = Path(__file__).resolve().parents[1] / "examples"
    for toml in sorted(examples.glob("*.toml")):
        assert _load_run_config(build_parser().parse_args(["run", str(toml)])).output_dir() == Path(
            "results", "run", toml.stem
        ), toml.name


def test_terminal_output_fits_100_columns(tmp_path, capsys):
    """A 7-joint arm's run, a comparison and a robustness table print at most 100 characters a line."""
    from pdtilc_pin.app.robustness import RobustnessRow, robustness_console

    panda = Path(__file__).resolve().parents[1] / "examples" / "panda.toml"
    assert main(["run", str(panda), "--trials", "1", "--duration", "5", "--out", str(tmp_path / "panda")]) == 0
    out = capsys.readouterr().out
    assert "worst / mean over the 7 joints" in out
    assert (
        main(
            ["compare", "paper", "--laws", "pd,paper", "--trials", "1", "--duration", "9"]
            + ["--out", str(tmp_path / "c")]
        )
        == 0
    )
    out += capsys.readouterr().out
    rows = [
        RobustnessRow("MuJoCo + friction 1 N·m + damping 0.5", "realisable", True, None, 1.66e-5, 2, 164.3,
                      label="realisable (feedforward = 0)", rho_plant=0.5505),
        RobustnessRow("MuJoCo + friction 1 N·m + damping 0.5", "paper", False, 1, float("nan"), None, float("nan"),
                      label="paper (paper's gains)"),
    ]  # fmt: skip
    table = robustness_console(rows)
    assert "diverged (trial 1)" in table and "1.66e-05" in table and "0.5505" in table
    wide = [
        line for line in (out + table).splitlines() if len(line) > 100 and not line.startswith("wrote ")
    ]  # paths: as long as they are
    assert not wide, wide
