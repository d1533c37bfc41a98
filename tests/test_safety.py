"""Safe saves, resumable runs and bad inputs answered with the project's errors (in-process; kills: test_faults)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin import storage
from pdtilc_pin.app.cli import main
from pdtilc_pin.resources import shipped_urdf
from pdtilc_pin.results import ILCResult
from saved_runs import as_format_1

TWO_LINK_XML = shipped_urdf("two_link").read_text()


def _run(trials: int = 2, duration: float = 0.2, **kw: object) -> ILCResult:
    return p.run_ilc(
        p.load_robot("two_link"),
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=0.1),
        p.PDTypeILC.paper(),
        trials=trials,
        duration=duration,
        seed=0,
        **kw,
    )


@pytest.fixture(scope="module")
def result() -> ILCResult:
    return _run()


def _same(a: ILCResult, b: ILCResult) -> bool:
    return (
        len(a) == len(b)
        and all(
            np.array_equal(getattr(x, name), getattr(y, name), equal_nan=True)
            for x, y in zip(a.trials, b.trials)
            for name in p.Trial.ARRAYS
        )
        and [m.to_dict() for m in a.metrics] == [m.to_dict() for m in b.metrics]
    )


# -- ILCResult.load refuses every corrupt or inconsistent file ---------------------------------------------------


def _corrupt_npz_truncated(folder):
    data = (folder / "trials.npz").read_bytes()
    (folder / "trials.npz").write_bytes(data[: len(data) // 2])


def _rewrite_array(name, value_fn):
    def corrupt(folder):
        as_format_1(folder)
        with np.load(folder / "trials.npz") as npz:
            arrays = {k: npz[k] for k in npz.files}
        arrays[name] = value_fn(arrays[name])
        np.savez(folder / "trials.npz", **arrays)

    return corrupt


def _edit_json(fn):
    def corrupt(folder):
        doc = json.loads((folder / "metrics.json").read_text())
        (folder / "metrics.json").write_text(json.dumps(fn(doc)))

    return corrupt


def _drop_trial2(folder):
    as_format_1(folder)
    with np.load(folder / "trials.npz") as npz:
        arrays = {k: npz[k] for k in npz.files if not k.startswith("trial2_")}
    np.savez(folder / "trials.npz", **arrays)


def _write_npy(path):
    with path.open("wb") as fh:
        np.save(fh, np.zeros(3))


def _set_nan_q(a):
    a = a.copy()
    a[3, 1] = np.nan
    return a


CORRUPTIONS = {
    "truncated-npz": (_corrupt_npz_truncated, r"trials\.npz is not a readable \.npz archive"),
    "empty-npz": (lambda f: (f / "trials.npz").write_bytes(b""), r"trials\.npz is not a readable \.npz archive"),
    "text-npz": (lambda f: (f / "trials.npz").write_text("hello"), r"trials\.npz is not a readable \.npz archive"),
    "npy-not-npz": (lambda f: _write_npy(f / "trials.npz"), r"single \.npy array"),
    "missing-npz": (lambda f: (f / "trials.npz").unlink(), r"trials\.npz is missing"),
    "metrics-list": (lambda f: (f / "metrics.json").write_text("[1, 2]"), r"must hold a JSON object.*got a list"),
    "metrics-not-json": (lambda f: (f / "metrics.json").write_text("{"), r"metrics\.json is not valid JSON"),
    "metrics-no-trials": (
        _edit_json(lambda d: {k: v for k, v in d.items() if k != "trials"}),
        r"lacks the field 'trials'",
    ),
    "metrics-no-meta": (_edit_json(lambda d: {k: v for k, v in d.items() if k != "meta"}), r"lacks the field 'meta'"),
    "metrics-lacks-a-metric": (
        _edit_json(
            lambda d: {**d, "trials": [{k: v for k, v in t.items() if k != "rms_surface"} for t in d["trials"]]}
        ),
        r"trial 1's metrics lack \['rms_surface'\]",
    ),
    "metric-is-text": (
        _edit_json(lambda d: {**d, "trials": [{**t, "peak_torque": ["a", "b"]} for t in d["trials"]]}),
        r"trial 1's peak_torque holds 'a'; a number is expected",
    ),
    "metric-wrong-length": (
        _edit_json(lambda d: {**d, "trials": [{**t, "mae_after_ts": [0.1]} for t in d["trials"]]}),
        r"trial 1's mae_after_ts must be a list of 2 numbers",
    ),
    "no-joint-names": (
        _edit_json(lambda d: {**d, "meta": {**d["meta"], "joint_names": 5}}),
        r"meta\.joint_names must be a non-empty list",
    ),
    "bad-surface": (
        _edit_json(lambda d: {**d, "meta": {**d["meta"], "surface": {**d["meta"]["surface"], "lam": 3.0}}}),
        r"meta\.surface is not a valid surface",
    ),
    "trial-count-mismatch-json": (
        _edit_json(lambda d: {**d, "trials": d["trials"][:1]}),
        r"holds trials 1\.\.2 \(2\) but .*metrics\.json lists 1 trial",
    ),
    "trial-count-mismatch-npz": (_drop_trial2, r"holds trials 1\.\.1 \(1\) but .*metrics\.json lists 2 trial"),
    "wrong-shape": (_rewrite_array("trial1_q", lambda a: a[:, :1]), r"'trial1_q' has shape \(201, 1\); \(201, 2\)"),
    "wrong-length": (_rewrite_array("trial2_u", lambda a: a[:-5]), r"'trial2_u' has shape \(196, 2\)"),
    "nan-in-q": (_rewrite_array("trial1_q", _set_nan_q), r"'trial1_q' has a non-finite value at index \[3, 1\]"),
    "int-dtype": (_rewrite_array("trial1_t", lambda a: a.astype(np.int64)), r"'trial1_t' has dtype int64"),
}


@pytest.mark.parametrize("kind", list(CORRUPTIONS))
def test_load_refuses_corrupt_results_naming_file_and_problem(result, tmp_path, kind):
    folder = result.save(tmp_path / "run")
    corrupt, message = CORRUPTIONS[kind]
    corrupt(folder)
    with pytest.raises(p.ResultFormatError, match=message):
        ILCResult.load(folder)


def test_load_keeps_nan_where_the_format_allows_it(result, tmp_path):
    # ρ may be NaN (a law without ρ) and a settling time inf: both load.
    folder = result.save(tmp_path / "run")
    _rewrite_array("trial1_rho", lambda a: np.full_like(a, np.nan))(folder)
    loaded = ILCResult.load(folder)
    assert np.all(np.isnan(loaded.trials[0].rho))


def test_view_answers_a_corrupt_result_with_exit_2(result, tmp_path, capsys):
    folder = result.save(tmp_path / "run")
    _corrupt_npz_truncated(folder)
    assert main(["view", str(folder), "--html", str(tmp_path / "x.html")]) == 2
    assert "trials.npz is not a readable .npz archive" in capsys.readouterr().err


# -- atomic saves -------------------------------------------------------------------------------------------------


def test_a_failed_save_leaves_the_previous_result_whole_and_no_temporaries(result, tmp_path, monkeypatch):
    folder = result.save(tmp_path / "run")
    before = {n: (folder / n).read_bytes() for n in ("trials.npz", "metrics.json")}

    def half_then_fail(fh, **arrays):
        fh.write(b"PK\x03\x04 half an archive")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", half_then_fail)
    with pytest.raises(p.OutputFolderError, match="No space left on device"):
        _run(trials=1).save(folder)
    assert {n: (folder / n).read_bytes() for n in before} == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run"]


def test_save_replaces_a_run_folder_whole(result, tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "stale.txt").write_text("from an older version")
    result.save(folder)
    assert sorted(x.name for x in folder.iterdir()) == ["metrics.json", "trials.npz"]
    assert _same(ILCResult.load(folder), result)


def test_an_interrupted_folder_swap_is_undone(result, tmp_path):
    folder = result.save(tmp_path / "run")
    aside = tmp_path / ".run.old-999999"
    os.replace(folder, aside)  # what a kill between the two renames leaves
    assert storage.recover_folder(folder)
    assert _same(ILCResult.load(folder), result)


def test_checkpoint_layout_round_trips_and_ignores_unlisted_trials(result, tmp_path):
    cp = tmp_path / "checkpoint"
    ILCResult(trials=result.trials[:1], metrics=result.metrics[:1], meta=result.meta).save_trials_from(cp)
    result.save_trials_from(cp, first=2)
    assert _same(ILCResult.load(cp), result)
    # A trial file written just before a kill but not yet named in metrics.json does not count.
    ILCResult(trials=result.trials[:1], metrics=result.metrics[:1], meta=result.meta).save_trials_from(cp, first=2)
    assert len(ILCResult.load(cp)) == 1


# -- the folder lock ----------------------------------------------------------------------------------------------


def test_a_locked_folder_refuses_naming_the_holder(tmp_path):
    with storage.FolderLock(tmp_path, "pdtilc run first.toml"):
        with pytest.raises(p.FolderLockedError, match=rf"pid {os.getpid()} on host .*'pdtilc run first.toml'") as info:
            storage.FolderLock(tmp_path, "pdtilc run second.toml").acquire()
        assert info.value.holder["pid"] == os.getpid()
    assert not (tmp_path / storage.LOCK_NAME).exists()
    storage.FolderLock(tmp_path).acquire().release()  # free again


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    code = (
        "import os, sys; from pdtilc_pin import storage; "
        f"storage.FolderLock({str(tmp_path)!r}, 'pdtilc run killed').acquire(); os._exit(0)"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    assert "killed" in (tmp_path / storage.LOCK_NAME).read_text()  # the file is left behind
    lock = storage.FolderLock(tmp_path, "pdtilc run next").acquire()
    assert lock.took_over is not None and lock.took_over["command"] == "pdtilc run killed"
    lock.release()


# -- memory -------------------------------------------------------------------------------------------------------


def test_memory_estimate_is_the_closed_form():
    trials, steps, n = 7, 1000, 3
    kept = trials * (steps + 1) * (8 * n + 2)
    scratch = (2 * steps + 1) * (5 * n + 1) + (steps + 1) * 2 * n * n
    assert storage.run_memory_bytes(trials, steps, n) == 8 * (kept + scratch)


@pytest.mark.parametrize(("trials", "dt"), [(10**9, 1e-3), (5, 1e-12)], ids=["trials-1e9", "dt-1e-12"])
def test_a_run_too_big_for_memory_is_refused_before_allocating(trials, dt):
    with pytest.raises(p.MemoryLimitError, match=r"needs about [\d.]+ [TPG]iB .* above the limit of") as info:
        _run(trials=trials, duration=10.0 if dt < 1e-6 else 0.2, dt=dt)
    assert info.value.needed > info.value.limit


def test_config_refuses_a_run_too_big_for_memory(tmp_path, capsys):
    config = tmp_path / "big.toml"
    config.write_text('[robot]\nsource = "two_link"\n[run]\ntrials = 1000000000\nduration = 10.0\n')
    assert main(["run", str(config), "--out", str(tmp_path / "out")]) == 2
    need = storage.run_memory_bytes(10**9, 10000, 1)
    assert f"needs about {need / 2**40:.3g} TiB (1000000000 trials × 10001 samples" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before the folder, the robot or any trial


# -- disturbances -------------------------------------------------------------------------------------------------


def test_a_disturbance_that_raises_in_trial_2_keeps_trial_1():
    calls = {"trial": 1}

    def disturbance(t, q, v):
        if calls["trial"] == 2 and t >= 0.05:
            raise RuntimeError("sensor unplugged")
        return np.zeros(2)

    with pytest.raises(
        p.DisturbanceError, match=r"trial 2: .* raised RuntimeError at t = 0\.05 s: sensor unplugged"
    ) as info:
        _run(trials=3, disturbance=disturbance, progress=lambda k, total, r: calls.update(trial=k + 1))
    assert info.value.trial == 2 and info.value.time == pytest.approx(0.05)
    assert len(info.value.partial) == 1 and np.all(np.isfinite(info.value.partial.trials[0].q))


@pytest.mark.parametrize("state", [False, True], ids=["d(t)", "d(t,q,v)"])
def test_a_non_finite_disturbance_is_reported_as_such(state):
    def bad(t):
        return np.array([0.0, np.inf if t > 0.1 else 0.0])

    disturbance = (lambda t, q, v: bad(t)) if state else bad
    with pytest.raises(p.DisturbanceError, match=r"trial 1: .* non-finite torques \[0\.0, inf\] at t = 0\.1005 s"):
        _run(trials=1, disturbance=disturbance)


# -- robots -------------------------------------------------------------------------------------------------------


def test_nan_gravity_is_refused_at_load():
    with pytest.raises(p.ParameterError, match=r"gravity must be 3 finite numbers .*nan"):
        p.load_robot("two_link", gravity=[0.0, 0.0, float("nan")])


def test_a_mimic_joint_is_refused_by_name_unless_locked():
    xml = TWO_LINK_XML.replace(
        '<joint name="joint2" type="revolute">',
        '<joint name="joint2" type="revolute"><mimic joint="joint1" multiplier="2"/>',
    )
    with pytest.raises(p.UnsupportedJointError, match=r"joint 'joint2' mimics joint 'joint1' \(multiplier 2"):
        p.load_robot(xml)
    assert p.load_robot(xml, locked_joints=["joint2"]).joint_names == ["joint1"]


def test_a_link_without_inertia_is_refused_by_name():
    start = TWO_LINK_XML.index("<inertial>", TWO_LINK_XML.index('<link name="link2">'))
    end = TWO_LINK_XML.index("</inertial>", start) + len("</inertial>")
    xml = TWO_LINK_XML[:start] + TWO_LINK_XML[end:]
    with pytest.raises(
        p.MissingInertiaError,
        match=r"joint 'joint2' moves no mass .*without <inertial> or with zero mass: \['base_link', 'link2', 'tool'\]",
    ):
        p.load_robot(xml)


def test_links_whose_inertias_leave_m_singular_are_refused():
    # link1 without <inertial>, link2 a massless rotor: both joints see the same inertia, M is rank 1.
    start = TWO_LINK_XML.index("<inertial>", TWO_LINK_XML.index('<link name="link1">'))
    end = TWO_LINK_XML.index("</inertial>", start) + len("</inertial>")
    xml = (TWO_LINK_XML[:start] + TWO_LINK_XML[end:]).replace('<mass value="5.0"/>', '<mass value="0.0"/>')
    with pytest.raises(
        p.MissingInertiaError, match=r"M\(q\) is singular at the neutral configuration .*'link1', 'link2'"
    ):
        p.load_robot(xml)


# -- strings where numbers belong ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call",
    [
        lambda: p.PredefinedTimeSurface(Ts="8"),
        lambda: _run(trials="5"),
        lambda: _run(duration="0.2"),
        lambda: _run(dt="0.001"),
        lambda: p.PDTypeILC(["1500", "800"], [1500, 400]),
        lambda: p.PDTypeILC([1500, 800], "abc"),
    ],
    ids=["Ts", "trials", "duration", "dt", "H1-strings", "H2-string"],
)
def test_strings_where_numbers_belong_are_parameter_errors(call):
    with pytest.raises(p.ParameterError, match=r"must (be|hold) (a number|a finite number|numbers only|an integer)"):
        call()


# -- resume (core) ------------------------------------------------------------------------------------------------


def test_resume_continues_bit_identically(tmp_path):
    full = _run(trials=3)
    first = _run(trials=1)
    first.save_trials_from(tmp_path / "cp")
    resumed = _run(trials=3, resume=ILCResult.load(tmp_path / "cp"))
    assert _same(resumed, full)


def test_resume_refuses_another_run(result):
    with pytest.raises(p.ResumeError, match=r"the saved run has duration = 0\.2, this run has 0\.3"):
        _run(trials=3, duration=0.3, resume=result)
    with pytest.raises(p.ResumeError, match="trial 1 of the saved run started from another initial state"):
        p.run_ilc(
            p.load_robot("two_link"),
            p.SinusoidReference.paper(),
            p.PredefinedTimeSurface.paper(Ts=0.1),
            p.PDTypeILC.paper(),
            trials=3,
            duration=0.2,
            seed=1,
            resume=result,
        )


def test_resume_accepts_a_plain_function_disturbance_saved_by_another_process(tmp_path):
    def d(t):
        return np.array([0.5 * np.sin(t), 0.0])

    full = _run(trials=2, disturbance=d)
    saved = _run(trials=1, disturbance=d)
    saved.meta["disturbance"] = "<function d at 0x7f0000000000>"  # as another process described it
    assert _same(_run(trials=2, disturbance=d, resume=saved), full)
