"""Sweeps: axis expansion, hashing, the Parquet store, Dask (local, external, killed workers and drivers), summary."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pdtilc_pin.app.cli import main
from pdtilc_pin.app.sweep import expand_axis, load_sweep, parse_sweep, run_hash
from pdtilc_pin.app.sweep_run import _task, execute_run
from pdtilc_pin.app.sweep_store import SweepStore, read_table
from pdtilc_pin.app.sweep_summary import aggregate_points, run_outcomes, summary_markdown, write_summary
from pdtilc_pin.exceptions import ConfigError, PdtilcWarning, SweepError

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"

# Short two_link runs: 2 trials of 1 s (0.5 s with the slow numpy engine), the paper's gains.
BASE = """
[base.robot]
source = "two_link"
[base.reference]
preset = "paper"
[base.gains]
H1 = [1500.0, 800.0]
H2 = [1500.0, 400.0]
[base.run]
trials = 2
duration = {duration}
engine = "{engine}"
[base.surface]
Ts = {Ts}
[base.initial_state]
mode = "paper"
"""


def base_doc(**run) -> dict:
    return {
        "robot": {"source": "two_link"},
        "reference": {"preset": "paper"},
        "gains": {"H1": [1500.0, 800.0], "H2": [1500.0, 400.0]},
        "run": {"trials": 2, "duration": 1.0, **run},
        "surface": {"Ts": 0.5},
        "initial_state": {"mode": "paper"},
    }


def write_spec(folder: Path, head: str, axes: str, *, engine: str = "compiled", duration: float = 1.0) -> Path:
    path = folder / "sweep.toml"
    path.write_text(head + BASE.format(duration=duration, engine=engine, Ts=duration / 2) + "[axes]\n" + axes)
    return path


def env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}


def stop(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    for proc in procs:
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def wait_for_files(folder: Path, n: int, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if folder.is_dir() and len(list(folder.glob("*.parquet"))) >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended (rc {proc.returncode}) before {n} runs were written")
        time.sleep(0.05)
    pytest.fail(f"fewer than {n} runs written in {timeout} s")


def assert_each_run_once(out: Path, spec) -> None:
    table = read_table(out).to_pydict()
    expected = {r.key for r in spec.runs}
    assert set(table["run"]) == expected  # none lost
    pairs = list(zip(table["run"], table["trial"]))
    assert len(pairs) == len(set(pairs))  # none twice
    for key in expected:  # every run complete: its 2 trials, or the rows of a divergence
        rows = [i for i, k in enumerate(table["run"]) if k == key]
        statuses = {table["status"][i] for i in rows}
        assert statuses in ({"ok"}, {"diverged"})
        if statuses == {"ok"}:
            assert sorted(table["trial"][i] for i in rows) == [1, 2]


# -- expansion, validation, hashing ---------------------------------------------------------


def test_grid_of_lists_with_seeds_sets_every_key_path():
    spec = parse_sweep(
        {
            "base": base_doc(seed=7),
            "seeds": 3,
            "axes": {"surface.lam": [0.3, 0.5], "surface.alpha": [10.0, 20.0, 30.0]},
        }
    )
    assert spec.points == 6 and len(spec.runs) == 18
    assert {(r.params["surface.lam"], r.params["surface.alpha"]) for r in spec.runs} == {
        (lam, m) for lam in (0.3, 0.5) for m in (10.0, 20.0, 30.0)
    }
    for run in spec.runs:
        assert run.doc["surface"]["lam"] == run.params["surface.lam"]
        assert run.doc["surface"]["alpha"] == run.params["surface.alpha"]
        assert run.doc["surface"]["Ts"] == 0.5  # the base is kept
    for point in {r.point for r in spec.runs}:
        assert sorted(r.seed for r in spec.runs if r.point == point) == [7, 8, 9]
    assert len({r.key for r in spec.runs}) == 18


def test_zip_pairs_axes_and_needs_equal_lengths():
    spec = parse_sweep(
        {"base": base_doc(), "combine": "zip", "axes": {"surface.lam": [0.3, 0.5], "surface.a": [1.0, 2.0]}}
    )
    assert [(r.params["surface.lam"], r.params["surface.a"]) for r in spec.runs] == [(0.3, 1.0), (0.5, 2.0)]
    with pytest.raises(ConfigError, match="equal length"):
        parse_sweep({"base": base_doc(), "combine": "zip", "axes": {"surface.lam": [0.3, 0.5], "surface.a": [1.0]}})


def test_random_axes_are_seeded_bounded_and_independent():
    u = expand_axis("surface.lam", {"uniform": [0.2, 0.8], "samples": 50})
    assert len(u) == 50 and all(0.2 <= x < 0.8 for x in u)
    assert u == expand_axis("surface.lam", {"uniform": [0.2, 0.8], "samples": 50})  # same file, same values
    assert u != expand_axis("surface.lam", {"uniform": [0.2, 0.8], "samples": 50, "seed": 1})
    assert u != expand_axis("surface.a", {"uniform": [0.2, 0.8], "samples": 50})  # axes do not share draws
    logs = expand_axis("run.dt", {"log_uniform": [1e-4, 1e-2], "samples": 200})
    assert all(1e-4 <= x < 1e-2 for x in logs)
    assert 0.3 < np.mean(np.log10(logs) < -3.0) < 0.7  # uniform in log10: half below the middle decade
    assert expand_axis("surface.Ts", {"linspace": [0.2, 0.4], "samples": 3}) == pytest.approx([0.2, 0.3, 0.4])
    # in a grid, a random axis gives its samples: 4 samples × 2 values
    spec = parse_sweep({"base": base_doc(), "axes": {"surface.lam": {"uniform": [0.2, 0.8], "samples": 4},
                                                      "surface.a": [1.0, 2.0]}})  # fmt: skip
    assert spec.points == 8


def test_every_axis_form_counts_with_samples_and_num_is_a_deprecated_alias():
    """One name for the count (docs/conventions.md): linspace's former ``num`` still works, with a warning."""
    with pytest.warns(PdtilcWarning, match=r"'num' is deprecated, write samples = 3"):
        values = expand_axis("surface.Ts", {"linspace": [0.2, 0.4], "num": 3})
    assert values == pytest.approx([0.2, 0.3, 0.4])
    with pytest.raises(ConfigError, match="give the count once, as samples"):
        expand_axis("surface.Ts", {"linspace": [0.2, 0.4], "num": 3, "samples": 3})
    with pytest.raises(ConfigError, match=r"valid keys are \['samples', 'seed', 'uniform'\]"):
        expand_axis("surface.Ts", {"uniform": [0.2, 0.4], "num": 3})


def test_a_sweep_files_output_dir_is_relative_to_the_file(tmp_path, monkeypatch):
    """Relative paths in a file are relative to its folder (docs/conventions.md), as a run config's are."""
    folder = tmp_path / "studies"
    folder.mkdir()
    (folder / "s.toml").write_text('base = "paper"\n[axes]\n"surface.lam" = [0.5]\n[output]\ndir = "out"\n')
    monkeypatch.chdir(tmp_path)
    assert Path(load_sweep(folder / "s.toml").out) == folder / "out"


def test_run_hash_is_stable_and_order_free():
    doc = base_doc(seed=0)
    reordered = {k: dict(reversed(list(v.items()))) for k, v in reversed(list(doc.items()))}
    assert run_hash(doc) == run_hash(reordered)
    assert run_hash(doc) == "db9065aa0255089443af"  # pinned: a change orphans every stored sweep folder
    changed = base_doc(seed=0)
    changed["surface"]["lam"] = 0.5000001
    assert run_hash(changed) != run_hash(doc)
    spec = parse_sweep({"base": base_doc(), "seeds": 2, "axes": {"surface.lam": [0.3]}})
    again = parse_sweep({"base": base_doc(), "seeds": 2, "axes": {"surface.lam": [0.3]}})
    assert [r.key for r in spec.runs] == [r.key for r in again.runs]
    assert spec.runs[0].point == spec.runs[1].point and spec.runs[0].key != spec.runs[1].key


@pytest.mark.parametrize(
    ("axes", "message"),
    [
        ({"surface.lamm": [0.3]}, r"surface\.lamm.*valid keys in \[surface\] are: Ts, lam"),
        ({"surfac.lam": [0.3]}, r"'surfac\.lam'.*unknown section \[surfac\]; valid sections are: robot"),
        ({"lam": [0.3]}, r"'lam' must be section\.key"),
        ({"surface.lam": [0.3, 1.5]}, r"sweep point \{'surface\.lam': 1\.5\}.*surface\.lam must lie in \(0\.0, 1\.0\)"),
        ({"surface.lam": {"uniform": [0.8, 0.2], "samples": 3}}, r"low < high"),
        ({"surface.lam": {"normal": [0.5, 0.1]}}, r"exactly one of values, uniform, log_uniform, linspace"),
    ],
    ids=["unknown-key", "unknown-section", "no-section", "bad-value", "bad-interval", "unknown-form"],
)
def test_bad_axes_fail_before_anything_runs(axes, message):
    with pytest.raises(ConfigError, match=message):
        parse_sweep({"base": base_doc(), "axes": axes})


def test_bad_sweep_keys_and_base():
    with pytest.raises(ConfigError, match="unknown sweep key 'axis'; valid keys are: base"):
        parse_sweep({"base": base_doc(), "axis": {}})
    with pytest.raises(ConfigError, match="seeds must be an integer >= 1"):
        parse_sweep({"base": base_doc(), "seeds": 0})
    with pytest.raises(ConfigError, match="base config 'nope.toml' not found"):
        parse_sweep({"base": "nope.toml"})


def test_base_by_path_or_shipped_name_and_set(tmp_path):
    (tmp_path / "run.toml").write_text('[robot]\nsource = "two_link"\n[run]\ntrials = 3\n')
    path = tmp_path / "s.toml"
    path.write_text('base = "run.toml"\n[set]\n"run.duration" = 4.0\n[axes]\n"surface.lam" = [0.3]\n')
    spec = load_sweep(path)
    assert spec.runs[0].doc["run"] == {"trials": 3, "duration": 4.0, "seed": 0}
    shipped = parse_sweep({"base": "paper", "axes": {"surface.lam": [0.3]}})
    assert shipped.runs[0].doc["gains"]["H1"] == [1500.0, 800.0]


# -- one run, the store --------------------------------------------------------------------


def test_a_diverging_run_is_a_recorded_outcome():
    spec = parse_sweep({"base": base_doc(), "axes": {"initial_state.spread": [1e5]}})  # |q(0)| past the bound
    record = execute_run(_task(spec, spec.runs[0]))
    assert record.status == "diverged" and len(record.rows) == 1
    row = record.rows[0]
    assert row["status"] == "diverged" and row["trial"] == row["diverged_trial"] == 1
    assert 0.0 < row["diverged_time"] <= 1.0 and "diverged at t =" in row["message"]
    assert row["mae_after_ts"] is None and row["mae_after_ts_max"] is None


def test_store_writes_once_and_refuses_another_spec(tmp_path):
    spec = parse_sweep({"base": base_doc(), "seeds": 2, "axes": {"surface.lam": [0.3]},
                        "output": {"traces": True, "decimate": 50}})  # fmt: skip
    store = SweepStore(tmp_path, spec)
    store.open()
    run = spec.runs[0]
    record = execute_run(_task(spec, run))
    assert store.write(run.key, run.params, record.rows, record.traces)
    assert not store.write(run.key, run.params, record.rows, record.traces)  # a duplicate result
    assert store.done() == {run.key}
    rows = pq.read_table(store.path(run.key)).to_pylist()
    assert [r["trial"] for r in rows] == [1, 2] and rows[0]["surface.lam"] == 0.3
    assert rows[0]["mae_after_ts_max"] == pytest.approx(max(rows[0]["mae_after_ts"]), abs=0)
    assert rows[0]["mae_after_ts_mean"] == pytest.approx(np.mean(rows[0]["mae_after_ts"]), rel=1e-15)
    traces = np.load(tmp_path / "traces" / f"{run.key}.npz")
    assert traces["trial2_t"].shape == (21,) and traces["trial2_q"].shape == (21, 2)  # 1001 samples, every 50th
    SweepStore(tmp_path, spec).open()  # the same spec resumes
    other = parse_sweep({"base": base_doc(), "seeds": 3, "axes": {"surface.lam": [0.3]},
                         "output": {"traces": True, "decimate": 50}})  # fmt: skip
    with pytest.raises(SweepError, match=r"holds another sweep \(2 runs.*this spec has 3 runs.*differing in: seeds"):
        SweepStore(tmp_path, other).open()


# -- summary -------------------------------------------------------------------------------


def _stored(tmp_path: Path, doc: dict) -> tuple[Path, object]:
    spec = parse_sweep(doc)
    store = SweepStore(tmp_path, spec)
    store.open()
    for run in spec.runs:
        record = execute_run(_task(spec, run))
        store.write(run.key, run.params, record.rows)
    return tmp_path, spec


def test_summary_line_figure_and_success_rate(tmp_path):
    out, spec = _stored(tmp_path, {"base": base_doc(), "seeds": 2, "axes": {"initial_state.spread": [10.0, 1e5]},
                                   "success": {"threshold": 1e-4, "from_trial": 2}})  # fmt: skip
    table, written = write_summary(out)
    assert (out / "sweep_initial_state_spread.png").stat().st_size > 10_000
    assert {p.name for p in written} == {"SUMMARY.md", "summary.json", "sweep_initial_state_spread.png"}
    doc = json.loads((out / "summary.json").read_text())
    by_dt = {p["params"]["initial_state.spread"]: p for p in doc["points"]}
    assert by_dt[1e5]["diverged"] == 2 and by_dt[1e5]["success_rate"] == 0.0
    rows = read_table(out).to_pydict()  # recompute the success rate of dt = 1 ms from the rows
    ok_runs = {k for k, dt in zip(rows["run"], rows["initial_state.spread"]) if dt == 10.0}
    succeeded = sum(
        all(e < 1e-4 for e, k, t in zip(rows["mae_after_ts_max"], rows["run"], rows["trial"]) if k == run and t >= 2)
        for run in ok_runs
    )
    assert by_dt[10.0]["success_rate"] == succeeded / 2
    assert "| 100000 | 2 | 0.0 % (0/2) |" in table


def test_summary_heatmap_for_two_axes(tmp_path):
    out, _ = _stored(tmp_path, {"base": base_doc(), "axes": {"surface.lam": [0.3, 0.5], "gains.H2": [[1500.0, 400.0]]}})
    _, written = write_summary(out)
    assert (out / "sweep_heatmap.png").stat().st_size > 10_000
    _, records = run_outcomes(out)
    points = aggregate_points(records, ["surface.lam", "gains.H2"])
    assert [p["params"]["gains.H2"] for p in points] == ["[1500.0, 400.0]"] * 2  # a list value is JSON text


# -- Dask: external scheduler, killed worker, killed driver -----------------------------------


def start_cluster(tmp_path: Path, workers: int) -> tuple[str, list[subprocess.Popen]]:
    """`dask scheduler` and `dask worker` processes on 127.0.0.1; returns the address and the processes."""
    info = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen] = []
    try:
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                 "--scheduler-file", str(info)],
                env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while not info.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(workers):
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "dask", "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                     "--no-nanny", "--no-dashboard"],
                    env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                )
            )  # fmt: skip
        from dask.distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(workers, timeout=120)
        return address, procs
    except BaseException:
        stop(procs)
        raise


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two workers, shared by the three tests below (the second kills a worker)."""
    address, procs = start_cluster(tmp_path_factory.mktemp("cluster"), 2)
    try:
        yield address, procs
    finally:
        stop(procs)


@pytest.mark.slow
def test_external_scheduler_runs_the_sweep_and_resumes(tmp_path, capsys, cluster):
    address, _ = cluster
    spec_path = write_spec(tmp_path, "seeds = 2\n", '"initial_state.spread" = [10.0, 1e5]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(spec_path), "--out", str(out), "--scheduler", address, "--summary"]) == 0
    spec = load_sweep(spec_path)
    assert_each_run_once(out, spec)
    statuses = dict(zip(read_table(out)["run"].to_pylist(), read_table(out)["status"].to_pylist()))
    assert sorted(statuses.values()) == ["diverged", "diverged", "ok", "ok"]
    assert (out / "SUMMARY.md").is_file() and (out / "sweep_initial_state_spread.png").is_file()
    assert "4 written now (2 diverged, 2 ok)" in capsys.readouterr().out
    assert main(["sweep", str(spec_path), "--out", str(out), "--scheduler", address]) == 0
    assert "4 already in" in capsys.readouterr().out
    # A finished sweep leaves no lock file (nor any other empty file) in its folder.
    assert not [p.name for p in out.rglob("*") if "lock" in p.name or (p.is_file() and p.stat().st_size == 0)]


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_and_repeats_nothing(tmp_path, cluster):
    address, procs = cluster
    driver = None
    try:
        spec_path = write_spec(tmp_path, "seeds = 4\n", '"surface.lam" = [0.4, 0.6]\n', engine="python", duration=0.5)
        out = tmp_path / "out"
        driver = subprocess.Popen(
            [sys.executable, "-m", "pdtilc_pin.app.cli", "sweep", str(spec_path), "--out", str(out),
             "--scheduler", address],
            env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        wait_for_files(out / "points", 2, driver)
        victim = procs[1]
        victim.send_signal(signal.SIGKILL)
        assert victim.wait(timeout=10) == -signal.SIGKILL
        log, _ = driver.communicate(timeout=180)
        assert driver.returncode == 0, log
        assert "8 written now" in log and "0 failed" in log
        assert_each_run_once(out, load_sweep(spec_path))
    finally:
        if driver is not None:
            stop([driver])


@pytest.mark.slow
def test_a_stopped_or_killed_driver_resumes_without_losing_or_repeating(tmp_path, capsys, cluster):
    """SIGTERM (like Ctrl-C): the driver stops its local cluster and exits 130; SIGKILL of the driver and
    its cluster: nothing half-written; each rerun runs only what is missing; the last one (on the external
    cluster, in this process) completes the sweep."""
    import psutil

    spec_path = write_spec(tmp_path, "seeds = 6\n", '"surface.lam" = [0.4, 0.6]\n', engine="python", duration=0.5)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "pdtilc_pin.app.cli", "sweep", str(spec_path), "--out", str(out), "--workers", "1"]

    def launch() -> subprocess.Popen:
        return subprocess.Popen(command, env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                start_new_session=True)  # fmt: skip

    driver = launch()
    try:
        wait_for_files(out / "points", 2, driver)
        children = psutil.Process(driver.pid).children(recursive=True)
        assert children  # the local cluster's processes
        driver.send_signal(signal.SIGTERM)
        log, _ = driver.communicate(timeout=60)
        assert driver.returncode == 130, log
        assert "interrupted: the runs in flight are lost" in log
        _, alive = psutil.wait_procs(children, timeout=30)
        assert not alive  # the cluster went with the driver
        first = len(list((out / "points").glob("*.parquet")))

        driver = launch()
        wait_for_files(out / "points", first + 2, driver)
        os.killpg(driver.pid, signal.SIGKILL)  # the driver and its local cluster, at once
        driver.wait(timeout=10)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
    done_before = len(list((out / "points").glob("*.parquet")))
    assert first + 2 <= done_before < 12
    # The scheduler may also come from the file: [dask] is not part of the sweep's fingerprint.
    spec_path.write_text(spec_path.read_text().replace("[axes]", f'[dask]\nscheduler = "{cluster[0]}"\n[axes]'))
    assert main(["sweep", str(spec_path), "--out", str(out)]) == 0
    log = capsys.readouterr().out
    assert f"{done_before} already in" in log and f"{12 - done_before} written now" in log
    assert not list((out / "points").glob(".*"))  # no temporary file left behind
    assert_each_run_once(out, load_sweep(spec_path))


# -- the shipped sweep and the benchmark, as the README states them ---------------------------

README = ROOT / "README.md"
SHIPPED = ROOT / "examples" / "sweeps" / "initial_states.toml"
SHIPPED_SUMMARY = ROOT / "examples" / "sweeps" / "initial_states.summary.json"


def test_readme_table_is_the_shipped_sweep_summary():
    doc = json.loads(SHIPPED_SUMMARY.read_text())
    spec = load_sweep(SHIPPED)
    assert spec.points == 3 and spec.seeds == 50
    assert sorted(r["run"] for r in doc["runs"]) == sorted(r.key for r in spec.runs)  # all runs of this very spec
    points = aggregate_points(doc["runs"], doc["axes"])  # re-aggregated from the per-run records
    assert summary_markdown(points, doc["axes"], spec.success) in README.read_text()


@pytest.mark.parametrize("spread", [10.0, 40.0], ids=["x1", "x4"])
def test_shipped_sweep_records_reproduce(spread):
    spec = load_sweep(SHIPPED)
    run = next(r for r in spec.runs if r.params["initial_state.spread"] == spread)
    recorded = next(r for r in json.loads(SHIPPED_SUMMARY.read_text())["runs"] if r["run"] == run.key)
    rows = execute_run(_task(spec, run)).rows
    errors = [row["mae_after_ts_max"] for row in rows]
    assert len(errors) == 10 and recorded["status"] == "ok"
    assert errors[-1] == pytest.approx(recorded["final_error"], rel=1e-6)
    assert recorded["success"] == all(e < 0.004 for e in errors[1:])
    assert recorded["trials_to_tol"] == next(k for k, e in enumerate(errors, start=1) if e < 1e-3)
    assert max(row["peak_torque_max"] for row in rows) == pytest.approx(recorded["peak_torque"], rel=1e-6)


def test_readme_sweep_benchmark_is_the_measured_one():
    bench = json.loads((ROOT / "benchmarks" / "sweep_results.json").read_text())
    text = README.read_text()
    rate = bench["runs_per_s"]
    assert f"{rate['loop']:.2f} runs/s in a plain loop" in text
    assert f"{rate['sweep1']:.2f} runs/s as a sweep on 1 worker" in text
    assert f"{rate['sweep2']:.2f} runs/s on 2 workers" in text
    assert f"overhead with one worker {100 * bench['overhead_1_worker']:+.1f} %" in text
    assert f"speed-up with 2 workers {bench['speedup_2_workers']:.2f}×" in text
    assert f"load average {bench['load_average_before'][0]:.1f}" in text
