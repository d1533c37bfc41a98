"""Issue 20: nothing deleted that is not ours, nothing counted done that is broken (output folders, locks, sweeps).

One section per finding of the issue; each test fails on the code before the fix:

1. a manifest entry naming the folder, a parent or a path outside it is never removed;
2. a folder with foreign files and no manifest is refused, never cleaned (also through an ``--out`` link);
3. lock, temporary and checkpoint paths are never followed through a symbolic link;
4. a publication is one step: killed at any of its steps, readers see the old set or the new set;
5. a damaged Parquet file of a sweep is not a finished run;
6. every command that writes a folder locks it and publishes like ``run``;
10. a read-only output folder is refused before computing; a full disk is a clear error that says what is kept.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

import pdtilc_pin as p
from pdtilc_pin import storage
from pdtilc_pin.app.cli import main
from pdtilc_pin.app.rundir import MANIFEST, RunFolder, current_outputs
from pdtilc_pin.app.sweep import parse_sweep
from pdtilc_pin.app.sweep_run import _task, execute_run, run_sweep
from pdtilc_pin.app.sweep_store import SweepStore, read_table
from pdtilc_pin.results import ILCResult

SRC = Path(p.__file__).resolve().parents[1]
FAST = '[robot]\nsource = "two_link"\n[run]\ntrials = 2\nduration = 0.4\n'
SWEEP_BASE = {
    "robot": {"source": "two_link"},
    "reference": {"preset": "paper"},
    "gains": {"H1": [1500.0, 800.0], "H2": [1500.0, 400.0]},
    "run": {"trials": 2, "duration": 1.0},
    "surface": {"Ts": 0.5},
    "initial_state": {"mode": "paper"},
}


def _config(tmp_path: Path) -> Path:
    path = tmp_path / "exp.toml"
    path.write_text(FAST)
    return path


def _run_result(trials: int) -> ILCResult:
    return p.run_ilc(
        p.load_robot("two_link"),
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=0.1),
        p.PDTypeILC.paper(),
        trials=trials,
        duration=0.2,
        seed=0,
    )


def _unwritable(tmp_path: Path) -> Path:
    if os.geteuid() == 0:  # root writes anywhere chmod allows; sysfs refuses new files even to root
        return Path("/sys")
    folder = tmp_path / "readonly"
    folder.mkdir(mode=0o500)
    return folder


# -- 1. a manifest entry never removes the folder, a parent, or anything outside it -------------------------------


@pytest.mark.parametrize("kind", ["empty", "dot", "dotdot", "absolute", "parent-path", "link-out"])
def test_a_manifest_entry_outside_the_folder_is_never_removed(tmp_path, kind):
    config, out = _config(tmp_path), tmp_path / "out"
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "data.csv").write_text("the user's data")
    out.mkdir()
    name = {
        "empty": "",
        "dot": ".",
        "dotdot": "..",
        "absolute": str(precious),
        "parent-path": "../precious",
        "link-out": "link",
    }[kind]
    if kind == "link-out":
        (out / "link").symlink_to(precious, target_is_directory=True)
    (out / MANIFEST).write_text(json.dumps({"outputs": [name], "results": []}))
    assert main(["run", str(config), "--out", str(out)]) == 0
    assert (precious / "data.csv").read_text() == "the user's data"
    assert (out / "REPORT.md").is_file() and len(ILCResult.load(out / "run")) == 2
    assert not (out / "link").exists()  # a listed link is unlinked, its target untouched
    assert json.loads((out / MANIFEST).read_text())["outputs"].count("") == 0


def test_remove_entry_refuses_every_name_that_is_not_one_plain_entry(tmp_path):
    (tmp_path / "keep").mkdir()
    (tmp_path / "keep" / "f").write_text("x")
    for name in ("", ".", "..", "keep/f", str(tmp_path / "keep"), "../keep", ".hidden", "a\0b", None, 3):
        assert not storage.remove_entry(tmp_path / "keep", name)
    assert (tmp_path / "keep" / "f").read_text() == "x"
    assert storage.remove_entry(tmp_path / "keep", "f") and not (tmp_path / "keep" / "f").exists()


# -- 2. a folder with foreign files and no manifest is refused, never cleaned --------------------------------------


def _foreign_folder(folder: Path) -> dict[str, bytes]:
    (folder / "case1").mkdir(parents=True)
    (folder / "case1" / "data.csv").write_text("t,q\n0,1\n")
    (folder / "robot_tracking.png").write_bytes(b"\x89PNG the user's figure")
    (folder / "trials.html").write_text("<html>the user's page</html>")
    return {str(f.relative_to(folder)): f.read_bytes() for f in folder.rglob("*") if f.is_file()}


@pytest.mark.parametrize("through_link", [False, True], ids=["folder", "out-is-a-link"])
def test_a_folder_with_foreign_files_and_no_manifest_is_refused_not_cleaned(tmp_path, capsys, through_link):
    config, target = _config(tmp_path), tmp_path / "mine"
    before = _foreign_folder(target)
    out = target
    if through_link:
        out = tmp_path / "link"
        out.symlink_to(target, target_is_directory=True)
    assert main(["run", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"output folder {str(out)!r} holds files pdtilc did not list as its own" in err
    assert "case1/" in err and "robot_tracking.png" in err and "trial 1/" not in err
    assert {str(f.relative_to(target)): f.read_bytes() for f in target.rglob("*") if f.is_file()} == before
    assert sorted(x.name for x in target.iterdir()) == ["case1", "robot_tracking.png", "trials.html"]


def test_a_folder_holding_other_pdtilc_folders_is_claimed_and_they_are_kept(tmp_path):
    config, out = _config(tmp_path), tmp_path / "results"
    assert main(["run", str(config), "--out", str(out / "two_link")]) == 0  # a nested run folder
    before = (out / "two_link" / "REPORT.md").read_bytes()
    assert main(["run", str(config), "--out", str(out), "--trials", "1"]) == 0
    assert (out / "two_link" / "REPORT.md").read_bytes() == before
    assert json.loads((out / MANIFEST).read_text())["kind"] == "run"


def test_a_partial_result_is_listed_and_dropped_by_the_next_run(tmp_path, monkeypatch):
    import pdtilc_pin.app.experiment as experiment

    config, out = _config(tmp_path), tmp_path / "out"
    finished = _run_result(1)
    real = experiment.run_experiment

    def diverging(*args, **kwargs):
        raise p.DivergenceError("trial 2 diverged at t = 0.1 s", trial=2, time=0.1, partial=finished)

    monkeypatch.setattr(experiment, "run_experiment", diverging)
    assert main(["run", str(config), "--out", str(out)]) == 2
    assert json.loads((out / MANIFEST).read_text())["outputs"] == ["run_partial"]
    monkeypatch.setattr(experiment, "run_experiment", real)
    assert main(["run", str(config), "--out", str(out)]) == 0
    assert not (out / "run_partial").exists()


# -- 3. no symbolic link is followed where pdtilc writes -----------------------------------------------------------


def test_a_lock_file_that_is_a_link_is_refused_and_its_target_untouched(tmp_path, capsys):
    config, out = _config(tmp_path), tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (out / storage.LOCK_NAME).symlink_to(victim)
    assert main(["run", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"the lock file {str(out / storage.LOCK_NAME)!r} is a symbolic link" in err and "trial 1/" not in err
    assert victim.read_text() == "precious"


def test_a_lock_path_that_is_a_folder_is_a_clear_error(tmp_path):
    (tmp_path / storage.LOCK_NAME).mkdir()
    with pytest.raises(p.OutputFolderError, match=r"the lock file .*\.pdtilc\.lock' is a folder; .*remove it"):
        storage.FolderLock(tmp_path).acquire()


def test_the_sweep_lock_follows_no_link(tmp_path):
    spec = parse_sweep({"base": SWEEP_BASE, "axes": {"surface.lam": [0.3]}})
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "sweep"
    out.mkdir()
    (out / ".lock").symlink_to(victim)  # the sweep's lock file before the fix
    store = SweepStore(out, spec)
    with store.lock():
        store.open()
    assert victim.read_text() == "precious"
    (out / storage.LOCK_NAME).symlink_to(victim)
    with pytest.raises(p.OutputFolderError, match="is a symbolic link"), store.lock():
        pass
    assert victim.read_text() == "precious"


def test_a_temporary_name_planted_as_a_link_is_not_written_through(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    target = tmp_path / "out.json"
    storage.temp_sibling(target).symlink_to(victim)
    storage.atomic_write(target, "new")
    assert victim.read_text() == "precious"
    assert target.read_text() == "new" and not target.is_symlink()


def test_a_checkpoint_that_is_a_link_is_refused(tmp_path, capsys):
    config, out = _config(tmp_path), tmp_path / "out"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out.mkdir()
    (out / "checkpoint").symlink_to(elsewhere, target_is_directory=True)
    for extra in (["--resume"], []):
        assert main(["run", str(config), "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err
        assert f"{str(out / 'checkpoint')!r} is a symbolic link (pdtilc does not follow it)" in err
        assert list(elsewhere.iterdir()) == []


# -- 4. a publication is one step ----------------------------------------------------------------------------------

OLD = {"REPORT.md": "old report", "fig.png": "old figure", "old_only.png": "old"}
NEW = {"REPORT.md": "new report", "fig.png": "new figure", "new_only.png": "new"}


def _writer(files: dict[str, str], result: ILCResult):
    def write(staging: Path) -> None:
        result.save(staging / "run")
        for name, text in files.items():
            (staging / name).write_text(text)

    return write


def _set_seen_by_readers(out: Path) -> str:
    """'old' or 'new': the set the readers see, checked to be that set whole."""
    from pdtilc_pin.app.visualize import load_results

    located = current_outputs(out)
    assert located is not None
    runs = load_results(out)
    assert list(runs) == ["run"]  # never a staging, trash or .old copy
    which = "old" if len(runs["run"]) == 2 else "new"
    files = OLD if which == "old" else NEW
    assert set(located) == {"run", *files}
    for name, text in files.items():
        assert located[name].read_text() == text, (which, name)
    return which


def _disk_holds(out: Path, which: str) -> None:
    """After the next command's recovery: the folder itself is that set, nothing hidden left."""
    files = OLD if which == "old" else NEW
    assert sorted(x.name for x in out.iterdir()) == sorted([MANIFEST, "run", *files])
    for name, text in files.items():
        assert (out / name).read_text() == text
    assert len(ILCResult.load(out / "run")) == (2 if which == "old" else 3)


def _publish_in_child(out: Path, write, fault: str) -> int:
    """Publish in a forked child killed at ``fault``; returns its wait status."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 1
        try:
            os.environ[storage.FAULT_ENV] = fault
            with RunFolder(out, "test publish") as folder:
                folder.publish(write, results=["run"])
            code = 0
        finally:
            os._exit(code)
    return os.waitpid(pid, 0)[1]


def test_a_kill_at_every_publish_step_leaves_the_old_set_or_the_new_set(tmp_path):
    old, new = _writer(OLD, _run_result(2)), _writer(NEW, _run_result(3))
    seen = []
    for step in range(1, 40):
        out = tmp_path / f"step{step}"
        with RunFolder(out, "first") as folder:
            folder.publish(old, results=["run"])
        status = _publish_in_child(out, new, f"publish-step-{step}")
        if os.WIFEXITED(status):
            assert os.WEXITSTATUS(status) == 0
            _disk_holds(out, "new")
            break
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
        which = _set_seen_by_readers(out)
        seen.append(which)
        with RunFolder(out, "next command"):  # what any next command into the folder does first
            pass
        _disk_holds(out, which)
        assert _set_seen_by_readers(out) == which
        with RunFolder(out, "rerun") as folder:  # and the rerun publishes the new set
            folder.publish(new, results=["run"])
        _disk_holds(out, "new")
    else:
        pytest.fail("the publication never completed")
    assert len(seen) >= 10 and seen[0] == "old" and seen[-1] == "new"
    assert seen == sorted(seen, key=["old", "new"].index)  # old until the commit, new from then on


def test_a_real_run_killed_after_the_commit_shows_the_new_run_and_the_next_run_completes_it(tmp_path, capsys):
    from pdtilc_pin.app.visualize import load_results

    config, out = _config(tmp_path), tmp_path / "out"
    assert main(["run", str(config), "--out", str(out)]) == 0
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    env[storage.FAULT_ENV] = "publish-step-4"  # committed, REPORT.md moved, the rest not yet
    proc = subprocess.run(
        [sys.executable, "-m", "pdtilc_pin.app.cli", "run", str(config), "--out", str(out), "--trials", "3"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert len(load_results(out)["run"]) == 3  # the new set, whole, though run/ is still in staging
    assert any(x.name.startswith(".outputs.staging-") for x in out.iterdir())
    assert main(["run", str(config), "--out", str(out), "--trials", "3", "--resume"]) == 2  # completed first
    assert "nothing to resume" in capsys.readouterr().err
    assert len(ILCResult.load(out / "run")) == 3
    assert sorted(x.name for x in out.iterdir() if x.name.startswith(".")) == [MANIFEST]


def test_readers_ignore_staging_trash_and_old_copies(tmp_path):
    from pdtilc_pin.app.visualize import load_results

    result = _run_result(2)
    result.save(tmp_path / "run")
    for hidden in (".outputs.staging-999999/run", ".run.old-999999", ".outputs.trash-999999/run"):
        _run_result(1).save(tmp_path / hidden)
    assert list(load_results(tmp_path)) == ["run"] and len(load_results(tmp_path)["run"]) == 2


# -- 5. a damaged Parquet file of a sweep is not a finished run ----------------------------------------------------


def _sweep_folder(tmp_path: Path):
    spec = parse_sweep({"base": SWEEP_BASE, "seeds": 2, "axes": {"surface.lam": [0.3]}})
    store = SweepStore(tmp_path / "sweep", spec)
    with store.lock():
        store.open()
        for run in spec.runs:
            store.write(run.key, run.params, execute_run(_task(spec, run)).rows)
    return spec, store


def test_a_truncated_run_file_is_not_done_and_is_written_again(tmp_path, capsys):
    spec, store = _sweep_folder(tmp_path)
    damaged = spec.runs[0]
    path = store.path(damaged.key)
    path.write_bytes(path.read_bytes()[:-40])  # the footer cut off
    assert store.done() == {spec.runs[1].key}
    assert "is not a readable Parquet file" in store.damaged[damaged.key]
    # --summary: a clear error naming the file, no ArrowInvalid traceback.
    assert main(["sweep", str(store.folder), "--summary"]) == 2
    err = capsys.readouterr().err
    assert f"pdtilc: error: 1 run file(s) of {store.folder} are damaged: {path} is not a readable" in err
    # The store writes it again (a plain duplicate is still refused).
    assert store.write(damaged.key, damaged.params, execute_run(_task(spec, damaged)).rows)
    assert not store.write(damaged.key, damaged.params, [])
    assert store.done() == {r.key for r in spec.runs} and len(read_table(store.folder)) == 4


@pytest.mark.parametrize("damage", ["other-columns", "no-rows", "rows-of-another-run"])
def test_a_run_file_with_wrong_contents_is_not_done(tmp_path, damage):
    spec, store = _sweep_folder(tmp_path)
    first, second = (store.path(r.key) for r in spec.runs)
    table = pq.read_table(first)
    if damage == "other-columns":
        pq.write_table(table.drop(["status"]), first)
    elif damage == "no-rows":
        pq.write_table(table.slice(0, 0), first)
    else:
        first.write_bytes(second.read_bytes())
    assert store.done() == {spec.runs[1].key} and list(store.damaged) == [spec.runs[0].key]


def test_a_sweep_rerun_redoes_a_damaged_run_and_names_it(tmp_path, capsys):
    spec, store = _sweep_folder(tmp_path)
    path = store.path(spec.runs[0].key)
    path.write_bytes(b"PAR1 not a whole file")
    outcome = run_sweep(spec, store.folder, workers=1, progress=False)
    assert outcome.resumed == 1 and outcome.written == 1 and outcome.complete
    assert list(outcome.damaged) == [spec.runs[0].key]
    assert len(read_table(store.folder)) == 4


# -- 6. every command that writes a folder locks it and publishes like run ----------------------------------------


def test_compare_into_a_run_folder_is_refused_before_computing(tmp_path, capsys):
    config, out = _config(tmp_path), tmp_path / "out"
    assert main(["run", str(config), "--out", str(out)]) == 0
    report = (out / "REPORT.md").read_bytes()
    capsys.readouterr()
    assert main(["compare", str(config), "--laws", "paper,pd", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"output folder {str(out)!r} holds the outputs of `pdtilc run`" in err and "trial 1/" not in err
    assert (out / "REPORT.md").read_bytes() == report


def test_compare_publishes_into_its_own_folder_and_keeps_foreign_files(tmp_path):
    config, out = _config(tmp_path), tmp_path / "cmp"
    short = ["--trials", "1", "--duration", "2.5"]  # compare's torque figures start after a 2 s transient
    assert main(["compare", str(config), "--laws", "paper,pd", "--out", str(out), *short]) == 0
    (out / "notes.txt").write_text("mine")
    assert main(["compare", str(config), "--laws", "pd", "--out", str(out), *short]) == 0
    doc = json.loads((out / MANIFEST).read_text())
    assert doc["kind"] == "compare" and "REPORT.md" in doc["outputs"] and "notes.txt" not in doc["outputs"]
    assert (out / "notes.txt").read_text() == "mine"
    assert [o["law"] for o in json.loads((out / "compare.json").read_text())["laws"]] == ["pd"]
    assert sorted(x.name for x in out.iterdir() if x.name.startswith(".")) == [MANIFEST]


@pytest.mark.parametrize("command", ["compare", "robustness", "sweep", "sweep-summary", "view-html"])
def test_every_writing_command_refuses_a_locked_folder_before_computing(tmp_path, capsys, command):
    config, out = _config(tmp_path), tmp_path / "out"
    if command in ("sweep", "sweep-summary"):
        spec, store = _sweep_folder(tmp_path)
        out = store.folder
    spec_file = tmp_path / "sweep.toml"
    spec_file.write_text('base = "paper"\n[set]\n"run.trials" = 1\n[axes]\n"surface.lam" = [0.3]\n')
    results = tmp_path / "saved"
    _run_result(1).save(results / "run")
    argv = {
        "compare": ["compare", str(config), "--laws", "pd", "--out", str(out)],
        "robustness": ["robustness", str(config), "--laws", "pd", "--trials", "1", "--out", str(out)],
        "sweep": ["sweep", str(spec_file), "--out", str(out)],
        "sweep-summary": ["sweep", str(out), "--summary"],
        "view-html": ["view", str(results), "--html", str(out / "trials.html")],
    }[command]
    out.mkdir(exist_ok=True)
    with storage.FolderLock(out, "pdtilc run held.toml"):
        assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"is in use by another run: pid {os.getpid()}" in err and "'pdtilc run held.toml'" in err
    assert "trial 1/" not in err and "sweep [" not in err and "wrote" not in err
    assert not (out / "trials.html").exists() and not (out / "SUMMARY.md").exists()


# -- 10. read-only folders and full disks --------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["compare", "robustness", "sweep", "view-html"])
def test_a_read_only_output_folder_is_refused_before_computing(tmp_path, capsys, command):
    config, out = _config(tmp_path), _unwritable(tmp_path)
    spec_file = tmp_path / "sweep.toml"
    spec_file.write_text('base = "paper"\n[set]\n"run.trials" = 1\n[axes]\n"surface.lam" = [0.3]\n')
    results = tmp_path / "saved"
    _run_result(1).save(results / "run")
    argv = {
        "compare": ["compare", str(config), "--laws", "pd", "--out", str(out)],
        "robustness": ["robustness", str(config), "--laws", "pd", "--trials", "1", "--out", str(out)],
        "sweep": ["sweep", str(spec_file), "--out", str(out)],
        "view-html": ["view", str(results), "--html", str(out / "trials.html")],
    }[command]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"pdtilc: error: output folder {str(out)!r} is not writable" in err
    assert "trial 1/" not in err and "sweep [" not in err and "converged" not in err


def _full_disk(monkeypatch) -> None:
    from matplotlib.figure import Figure

    def savefig(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", savefig)


def test_a_full_disk_while_figures_are_written_keeps_the_trials_and_the_old_outputs(tmp_path, capsys, monkeypatch):
    config, out = _config(tmp_path), tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--trials", "1"]) == 0
    report = (out / "REPORT.md").read_bytes()
    capsys.readouterr()
    with monkeypatch.context() as patch:
        _full_disk(patch)
        assert main(["run", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and f"the previous outputs in {str(out)!r} are intact" in err
    assert f"the 2 finished trials are saved in {out / 'checkpoint'}" in err and "--resume" in err
    assert (out / "REPORT.md").read_bytes() == report and len(ILCResult.load(out / "run")) == 1
    assert len(ILCResult.load(out / "checkpoint")) == 2
    assert not [x for x in out.iterdir() if x.name.startswith(".outputs.")]
    assert main(["run", str(config), "--out", str(out), "--resume"]) == 0
    assert "2 of 2 trials done" in capsys.readouterr().err and len(ILCResult.load(out / "run")) == 2


def test_a_full_disk_while_a_sweep_summary_is_written_is_a_clear_error(tmp_path, capsys, monkeypatch):
    _, store = _sweep_folder(tmp_path)
    _full_disk(monkeypatch)
    assert main(["sweep", str(store.folder), "--summary"]) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and f"the runs in {store.folder / 'points'} are intact" in err
    assert len(read_table(store.folder)) == 4 and not (store.folder / "SUMMARY.md").exists()
