"""Runs under faults: SIGKILL during a trial and during a save, two runs into one folder, bad folders and flags.

Each test is one bullet of the fault report: the exact outcome on disk and on the console.
Kills are real (a ``pdtilc run`` subprocess gets SIGKILL); the kill inside the save is made
deterministic by the test-only hook ``PDTILC_TEST_FAULT`` (:func:`pdtilc_pin.storage.fault_point`).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin import storage
from pdtilc_pin.app.cli import main
from pdtilc_pin.app.config import load_config
from pdtilc_pin.app.experiment import run_experiment
from pdtilc_pin.app.visualize import load_results
from pdtilc_pin.results import ILCResult

SRC = Path(p.__file__).resolve().parents[1]
FAST = '[robot]\nsource = "two_link"\n[run]\ntrials = 2\nduration = 0.4\n'
# The Python engine makes a trial last long enough (≈ 0.5 s) to be killed in the middle of it.
SLOW = '[robot]\nsource = "two_link"\n[run]\ntrials = 3\nduration = 0.6\nengine = "python"\n'


def _config(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _spawn(args: list[str], fault: str | None = None) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    env.pop(storage.FAULT_ENV, None)
    if fault:
        env[storage.FAULT_ENV] = fault
    return subprocess.Popen(
        [sys.executable, "-m", "pdtilc_pin.app.cli", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _uninterrupted(config: Path, **overrides: object) -> ILCResult:
    return run_experiment(load_config(config).with_overrides(**overrides), progress=None)[1]


def _assert_same(a: ILCResult, b: ILCResult) -> None:
    assert len(a) == len(b)
    for x, y in zip(a.trials, b.trials):
        for name in p.Trial.ARRAYS:
            assert np.array_equal(getattr(x, name), getattr(y, name), equal_nan=True), name
    assert [m.to_dict() for m in a.metrics] == [m.to_dict() for m in b.metrics]


def _wait_for(predicate, proc: subprocess.Popen[str], timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert proc.poll() is None, f"the run ended before the test could act: {proc.communicate()}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def _checkpointed(out: Path) -> int:
    try:
        return len(ILCResult.load(out / "checkpoint"))
    except p.ResultFormatError:
        return 0


def test_sigkill_during_a_trial_keeps_every_finished_trial_and_resume_is_bit_identical(tmp_path, capsys):
    config, out = _config(tmp_path, SLOW), tmp_path / "out"
    proc = _spawn(["run", str(config), "--out", str(out)])
    _wait_for(lambda: _checkpointed(out) >= 1, proc)
    proc.send_signal(signal.SIGKILL)  # trial 2 of 3 is being simulated
    proc.wait(timeout=60)
    proc.communicate()
    kept = ILCResult.load(out / "checkpoint")
    assert 1 <= len(kept) < 3 and not (out / "run").exists()
    assert len(load_results(out / "checkpoint")["checkpoint"]) == len(kept)  # `pdtilc view OUT/checkpoint`
    # The checkpoint is refused for another config, naming what differs ...
    assert main(["run", str(config), "--out", str(out), "--resume", "--seed", "5"]) == 2
    assert "another configuration (seed: 0 → 5)" in capsys.readouterr().err
    # ... and continued bit-identically with the same one.
    assert main(["run", str(config), "--out", str(out), "--resume"]) == 0
    assert f"resuming from {out / 'checkpoint'}: {len(kept)} of 3 trials done" in capsys.readouterr().err
    _assert_same(ILCResult.load(out / "run"), _uninterrupted(config))
    assert not (out / "checkpoint").exists() and not (out / storage.LOCK_NAME).exists()


def test_sigkill_during_the_save_of_a_rerun_leaves_the_old_result_intact(tmp_path, capsys):
    config, out = _config(tmp_path, FAST), tmp_path / "out"
    assert main(["run", str(config), "--out", str(out)]) == 0
    old = {name: (out / "run" / name).read_bytes() for name in ("trials.npz", "metrics.json")}
    old_report = (out / "REPORT.md").read_bytes()

    proc = _spawn(["run", str(config), "--out", str(out), "--seed", "1"], fault="save-npz")
    proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert {name: (out / "run" / name).read_bytes() for name in old} == old
    assert (out / "REPORT.md").read_bytes() == old_report
    assert list(load_results(out)) == ["run"]  # what `pdtilc view` shows: the old complete run
    _assert_same(ILCResult.load(out / "run"), _uninterrupted(config))
    # Every trial of the rerun finished before the kill: --resume only writes its outputs.
    assert main(["run", str(config), "--out", str(out), "--seed", "1", "--resume"]) == 0
    assert "2 of 2 trials done" in capsys.readouterr().err
    _assert_same(ILCResult.load(out / "run"), _uninterrupted(config, seed=1))
    assert sorted(x.name for x in out.iterdir() if x.name.startswith(".")) == [".pdtilc-manifest.json"]


def test_a_second_run_into_a_folder_in_use_refuses_naming_the_holder(tmp_path, capsys):
    config, out = _config(tmp_path, SLOW.replace("trials = 3", "trials = 2")), tmp_path / "out"
    first = _spawn(["run", str(config), "--out", str(out)])
    _wait_for(lambda: (out / storage.LOCK_NAME).is_file() and "pid" in (out / storage.LOCK_NAME).read_text(), first)
    assert main(["run", str(config), "--out", str(out), "--seed", "7"]) == 2
    err = capsys.readouterr().err
    assert f"output folder {str(out)!r} is in use by another run: pid {first.pid} on host" in err
    assert "command 'pdtilc run " in err
    _, stderr = first.communicate(timeout=120)
    assert first.returncode == 0, stderr
    # Only the first run's outputs: its seed, its trials.
    _assert_same(ILCResult.load(out / "run"), _uninterrupted(config))


def test_a_rerun_leaves_nothing_of_the_previous_run_and_view_loads_only_it(tmp_path):
    config, out = _config(tmp_path, FAST), tmp_path / "out"
    assert main(["run", str(config), "--out", str(out)]) == 0
    assert (out / "two_link_control_trial2.png").is_file()
    # Files the manifest does not list are the user's, whatever their names: kept (issue 20, finding 2).
    ILCResult.load(out / "run").save(out / "run_partial")
    (out / "case1_tracking.png").write_bytes(b"a figure the user put there")
    (out / "notes.txt").write_text("the user's own file")
    assert main(["run", str(config), "--out", str(out), "--trials", "3"]) == 0
    names = {x.name for x in out.iterdir()}
    assert {"two_link_control_trial3.png", "notes.txt", "run_partial", "case1_tracking.png"} <= names
    assert not names & {"two_link_control_trial2.png", "two_link_tracking_trial2.png"}
    assert list(load_results(out)) == ["run"] and len(load_results(out)["run"]) == 3


def _unwritable(tmp_path: Path) -> Path:
    if os.geteuid() == 0:  # root writes anywhere chmod allows; sysfs refuses new files even to root
        return Path("/sys")
    folder = tmp_path / "readonly"
    folder.mkdir(mode=0o500)
    return folder


@pytest.mark.parametrize("kind", ["a-file", "not-creatable", "not-writable"])
def test_a_bad_output_folder_is_refused_before_any_trial(tmp_path, capsys, kind):
    config = _config(tmp_path, FAST)
    if kind == "a-file":
        out, message = tmp_path / "taken", "is a file"
        out.write_text("not a folder")
    elif kind == "not-creatable":
        out, message = (tmp_path / "taken" / "sub"), "is a file"
        (tmp_path / "taken").write_text("not a folder")
        if os.geteuid() == 0:
            out, message = Path("/sys/pdtilc-test-out"), "cannot be created"
    else:
        out, message = _unwritable(tmp_path), "is not writable"
    assert main(["run", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"pdtilc: error: output folder {str(out)!r}" in err and message in err
    assert "trial 1/" not in err  # nothing was computed


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--trials", "0", "--trials 0: run.trials must be >= 1, got 0"),
        ("--trials", "-5", "--trials -5: run.trials must be >= 1, got -5"),
        ("--duration", "nan", "--duration nan: run.duration must be a finite number, got float nan"),
        ("--duration", "inf", "--duration inf: run.duration must be a finite number, got float inf"),
        ("--seed", "-1", "--seed -1: run.seed must be a non-negative integer, got -1"),
    ],
)
def test_command_line_overrides_are_checked_like_config_keys(tmp_path, capsys, flag, value, message):
    config = _config(tmp_path, FAST)
    assert main(["run", str(config), "--out", str(tmp_path / "out"), flag, value]) == 2
    assert f"pdtilc: error: {message}" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_paper_into_a_folder_in_use_refuses_too(tmp_path, capsys):
    with storage.FolderLock(tmp_path, "pdtilc run held.toml"):
        assert main(["paper", "--trials", "1", "--duration", "9", "--no-sensitivity", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"pid {os.getpid()}" in err and "'pdtilc run held.toml'" in err and "== Case 1" not in err


@pytest.mark.parametrize(("flag", "value"), [("--trials", "0"), ("--seed", "-1")])
def test_paper_flags_are_checked_too(tmp_path, capsys, flag, value):
    assert main(["paper", flag, value, "--out", str(tmp_path / "out")]) == 2
    assert f"{flag} must be" in capsys.readouterr().err


def test_readme_says_what_an_interrupted_run_leaves_and_how_to_resume():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert "## What a run leaves on disk when interrupted, and how to resume" in text
    for phrase in ("OUT/checkpoint/", "pdtilc run CONFIG --resume", "bit-identical", "OUT/run_partial/"):
        assert phrase in text, phrase


def test_paper_keeps_the_trials_before_a_divergence_in_the_output_folder(tmp_path, capsys, monkeypatch):
    import pdtilc_pin.app.paper as paper  # the CLI imports run_paper_case from it when `paper` runs

    config = _config(tmp_path, FAST)
    finished = _uninterrupted(config, trials=1)

    def diverging_case(case, **kwargs):
        raise p.DivergenceError("trial 2 diverged at t = 0.3 s", trial=2, time=0.3, partial=finished)

    monkeypatch.setattr(paper, "run_paper_case", diverging_case)
    out = tmp_path / "out"
    assert main(["paper", "--case", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"the 1 trial(s) finished before it are saved in {out / 'case1_partial'}" in err
    _assert_same(ILCResult.load(out / "case1_partial"), finished)
    # No staging folder, no lock left; the manifest lists the partial result as pdtilc's.
    assert sorted(x.name for x in out.iterdir()) == [".pdtilc-manifest.json", "case1_partial"]
    assert json.loads((out / ".pdtilc-manifest.json").read_text())["outputs"] == ["case1_partial"]
