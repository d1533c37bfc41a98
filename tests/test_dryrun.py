"""``pdtilc dryrun``: the controller in wall-clock time against the simulated robot, in two threads."""

from __future__ import annotations

import json
import time

import numpy as np

import pdtilc_pin as p
from pdtilc_pin.app.cli import main
from pdtilc_pin.app.dryrun import HISTOGRAM_EDGES_US, run_trial_wallclock
from pdtilc_pin.controller import Controller
from pdtilc_pin.sim import DigitalSettings
from pdtilc_pin.sim.digital import draw_trial_noise, run_digital_trial

REF = p.SinusoidReference.paper()
SURFACE = p.PredefinedTimeSurface.paper(Ts=0.2)


def _ctrl(robot, period, duration):
    law = p.LAWS["realisable"](robot, Ks=[60.0, 30.0])
    return Controller(robot, REF, SURFACE, law, period=period, duration=duration, cutoff=5.0)


def test_without_misses_the_dry_run_is_the_digital_trial(two_link):
    """At a 20 ms period nothing is late: the wall-clock trial equals the simulated one, noise and all."""
    settings = DigitalSettings(period=0.02, noise_q=1e-4, noise_v=1e-4, seed=3)
    x0 = np.concatenate([REF.position(0.0) + 0.01, [0.0, 0.0]])
    a = _ctrl(two_link, 0.02, 0.4)
    fig, (trial, _) = run_trial_wallclock(a, two_link, x0, settings, 1)
    b = _ctrl(two_link, 0.02, 0.4)
    twin = run_digital_trial(two_link, b, x0, settings, draw_trial_noise(settings, b.samples, 2, 1))
    assert fig["deadline_misses"] == 0, fig
    np.testing.assert_allclose(trial.u, twin.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(trial.e, twin.e, rtol=0, atol=1e-12)
    assert sum(h["count"] for h in fig["histogram"]) == a.samples
    assert len(fig["histogram"]) == len(HISTOGRAM_EDGES_US) - 1


def test_a_late_controller_is_counted_and_the_plant_holds(two_link):
    """Step 3 takes 35 ms at Tc = 10 ms: u_3, u_4, u_5 reach the plant after their ticks (3 misses)."""
    settings = DigitalSettings(period=0.01)
    ctrl = _ctrl(two_link, 0.01, 0.2)

    def slow(c, t, q, v):
        if abs(t - 0.03) < 1e-9:
            time.sleep(0.035)
        return c.step(t, q, v)

    x0 = np.concatenate([REF.position(0.0), [0.0, 0.0]])
    fig, (trial, _) = run_trial_wallclock(ctrl, two_link, x0, settings, 1, step=slow)
    assert 3 <= fig["deadline_misses"] <= 5, fig  # ≥ 3 by construction; slack for a loaded machine
    assert fig["latency_max_us"] > 30e3
    assert trial.u.shape == (21, 2)


def test_dryrun_command_writes_its_figures(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        '[robot]\nsource = "two_link"\n[controller]\nmode = "digital"\nperiod = 0.005\n'
        '[law]\ntype = "realisable"\n[sensors]\nnoise_q = 1e-4\n[run]\ntrials = 2\nduration = 0.3\n',
        encoding="utf-8",
    )
    out = tmp_path / "out"
    assert main(["dryrun", str(cfg), "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "deadline misses:" in text and "step time histogram" in text
    data = json.loads((out / "dryrun.json").read_text(encoding="utf-8"))
    assert [t["trial"] for t in data["trials"]] == [1, 2]
    assert all(t["steps"] == 61 and 0 <= t["deadline_misses"] <= 61 for t in data["trials"])
    assert data["setup"]["interface"] == "torque" and (out / "DRYRUN.md").is_file()
    assert main(["run", str(cfg), "--out", str(out)]) == 2  # the folder belongs to `pdtilc dryrun`


def test_robot_page_quotes_the_measured_dry_run():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    data = json.loads((root / "benchmarks" / "dryrun_ur5.json").read_text(encoding="utf-8"))
    page = " ".join((root / "docs" / "robot.md").read_text(encoding="utf-8").split())
    trials = data["trials"]
    misses = [t["deadline_misses"] for t in trials]
    steps = sum(t["steps"] for t in trials)
    assert f"{sum(misses)} deadline misses in {steps} steps ({', '.join(map(str, misses))} per trial" in page
    p50 = sorted(round(t["step_p50_us"]) for t in trials)
    assert f"step p50 {p50[0]}–{p50[-1]} µs" in page
    ends = sorted(round(t["end_trial_ms"]) for t in trials)
    assert f"`end_trial` {ends[0]}–{ends[-1]} ms" in page
