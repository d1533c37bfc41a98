"""The Controller's safety for a robot: torque and rate limits, the deadline watchdog and hold, abort,
atomic save, and restore refusing a memory learned for something else."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap

import numpy as np
import pinocchio as pin
import pytest

import pdtilc_pin as p
from pdtilc_pin.controller import DEFAULT_HOLD_DAMPING, Controller
from pdtilc_pin.sim import DigitalSettings
from pdtilc_pin.sim.digital import draw_trial_noise, run_digital_trial
from pdtilc_pin.sim.plant import plant_robot

REF = p.SinusoidReference.paper()
SURFACE = p.PredefinedTimeSurface.paper(Ts=0.1)


def _law(robot, **kw):
    return p.LAWS["realisable"](robot, Ks=[60.0, 30.0], **kw)


def _ctrl(robot, **kw):
    return Controller(robot, REF, SURFACE, _law(robot), period=1e-3, duration=kw.pop("duration", 0.05), **kw)


class FakeClock:
    """A clock whose every reading advances by ``tick`` [s]: every step takes ``tick``."""

    def __init__(self, tick: float) -> None:
        self.now, self.tick = 0.0, tick

    def __call__(self) -> float:
        self.now += self.tick  # a step reads it at entry and at return
        return self.now


def _run(ctrl, plant, x0):
    settings = DigitalSettings(period=ctrl.period)
    return run_digital_trial(plant, ctrl, x0, settings, draw_trial_noise(settings, ctrl.samples, ctrl.n, 1))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"torque_limit": [10.0, -1.0]}, "torque_limit must be > 0"),
        ({"torque_limit": [10.0, 1.0, 3.0]}, "torque_limit must be a number or 2 numbers"),
        ({"torque_rate_limit": 0.0}, "torque_rate_limit must be > 0"),
        ({"torque_rate_limit": "fast"}, "torque_rate_limit must be a number or 2 numbers"),
        ({"hold_damping": [1.0, float("nan")]}, "hold_damping must be >= 0"),
        ({"deadline": -1e-3}, "deadline"),
        ({"max_overruns": 1.5}, "max_overruns must be an integer"),
        ({"interface": "velocity"}, "interface must be one of"),
    ],
)
def test_limits_and_watchdog_settings_are_validated(two_link, kw, match):
    with pytest.raises(p.PdtilcError, match=match):
        _ctrl(two_link, **kw)


def test_torque_and_rate_limits_hold_and_memory_is_the_applied_torque(two_link):
    """|u| ≤ limit, |u_i − u_(i−1)| ≤ rate·Tc, and the trial (the next memory's input) stores the applied u."""
    limit, rate = np.array([40.0, 8.0]), np.array([5000.0, 2000.0])
    ctrl = _ctrl(two_link, torque_limit=limit, torque_rate_limit=rate)
    x0 = np.concatenate([REF.position(0.0) + [0.05, -0.05], [0.0, 0.0]])
    record: dict[str, np.ndarray] = {}
    settings = DigitalSettings(period=ctrl.period)
    trial = run_digital_trial(
        two_link, ctrl, x0, settings, draw_trial_noise(settings, ctrl.samples, 2, 1), record=record
    )
    u = trial.u
    assert np.all(np.abs(u) <= limit + 1e-12)
    assert np.all(np.abs(np.diff(u, axis=0)) <= rate * ctrl.period * (1 + 1e-12))
    assert np.any(np.abs(np.diff(u, axis=0)) >= 0.999 * rate * ctrl.period)  # the rate limit was active
    np.testing.assert_array_equal(record["torque"][:-1], u[:-1])  # what the plant got is what is stored
    # start_trial(previous_command) rate-limits the very first step from the robot's present torque.
    ctrl.start_trial(previous_command=[0.0, 0.0])
    u0 = ctrl.step(0.0, x0[:2], x0[2:])
    assert np.all(np.abs(u0) <= rate * ctrl.period + 1e-12)


def test_watchdog_counts_overruns_then_aborts_and_holds(two_link):
    ctrl = _ctrl(two_link, deadline=1e-3, max_overruns=3, clock=FakeClock(2e-3), hold_damping=[2.0, 3.0])
    before = np.random.default_rng(1).normal(size=ctrl.memory.shape)
    ctrl.memory = before.copy()
    ctrl.trials = 7
    ctrl.start_trial()
    q, v = REF.position(0.0), np.array([0.1, -0.2])
    outs = [ctrl.step(i * ctrl.period, q, v) for i in range(6)]
    assert ctrl.overruns == 4 and ctrl.holding.startswith("4 steps overran the deadline 0.001 s")
    model = two_link.model
    hold = np.array(pin.computeGeneralizedGravity(model, model.createData(), q)) - np.array([2.0, 3.0]) * v
    for u in outs[3:]:  # the 4th overrun and after: the hold torque, at any t
        np.testing.assert_allclose(u, hold, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ctrl.step(123.0, q, v), hold, atol=1e-12)
    np.testing.assert_array_equal(ctrl.memory, before)
    with pytest.raises(p.ParameterError, match="aborted"):
        ctrl.end_trial()
    assert ctrl.trials == 7
    np.testing.assert_array_equal(ctrl.memory, before)
    ctrl.start_trial()  # a new trial clears the hold
    assert not ctrl.holding and ctrl.overruns == 0


def test_watchdog_only_counts_without_max_overruns(two_link):
    ctrl = _ctrl(two_link, duration=0.2, clock=FakeClock(2e-3))
    ctrl.start_trial()
    for i in range(ctrl.samples):
        ctrl.step(i * ctrl.period, REF.position(0.0), [0.0, 0.0])
    assert ctrl.overruns == ctrl.samples and not ctrl.holding
    np.testing.assert_allclose(ctrl.step_times, 2e-3)
    ctrl.end_trial()
    assert ctrl.trials == 1


def test_abort_trial_keeps_the_memory_and_holds(two_link):
    ctrl = _ctrl(two_link, duration=0.2)
    x0 = np.concatenate([REF.position(0.0), [0.0, 0.0]])
    trial = _run(ctrl, two_link, x0)
    ctrl.memory, ctrl.trials = ctrl.law.next_memory(ctrl.memory, trial), 1
    learned = ctrl.memory.copy()
    ctrl.start_trial()
    for i in range(10):
        ctrl.step(i * ctrl.period, x0[:2], x0[2:])
    ctrl.abort_trial()
    np.testing.assert_array_equal(ctrl.memory, learned)
    assert ctrl.trials == 1 and ctrl.holding == "aborted by the caller"
    g = np.array(pin.computeGeneralizedGravity(two_link.model, two_link.model.createData(), x0[:2]))
    np.testing.assert_allclose(ctrl.step(0.5, x0[:2], [1.0, 0.0]), g - [DEFAULT_HOLD_DAMPING, 0.0], atol=1e-12)


def test_save_is_atomic_a_kill_leaves_the_old_file(two_link, tmp_path):
    path = tmp_path / "memory.npz"
    ctrl = _ctrl(two_link)
    ctrl.memory[:] = 1.5
    ctrl.trials = 2
    ctrl.save(path)
    old = path.read_bytes()
    script = textwrap.dedent(
        f"""
        import numpy as np, pdtilc_pin as p
        from pdtilc_pin.controller import Controller
        robot = p.load_robot("two_link")
        law = p.LAWS["realisable"](robot, Ks=[60.0, 30.0])
        c = Controller(robot, p.SinusoidReference.paper(), p.PredefinedTimeSurface.paper(Ts=0.1), law,
                       period=1e-3, duration=0.05)
        c.memory[:] = 9.0
        c.save({str(path)!r})
        """
    )
    env = {**os.environ, "PDTILC_TEST_FAULT": "controller-save"}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr[-2000:]  # SIGKILL half-way through the write
    assert path.read_bytes() == old
    fresh = _ctrl(two_link)
    fresh.restore(path)
    assert fresh.trials == 2 and np.all(fresh.memory == 1.5)
    ctrl.memory[:] = 2.5
    ctrl.save(path)  # and an uninterrupted save replaces it, leaving no temporary file
    fresh.restore(path)
    assert np.all(fresh.memory == 2.5)
    left = sorted(x.name for x in tmp_path.iterdir())
    assert left[-1] == "memory.npz" and all(n.startswith(".memory.npz.tmp-") for n in left[:-1]), left
    assert f".memory.npz.tmp-{os.getpid()}" not in left  # only the killed writer's partial file, beside


def test_restore_refuses_a_memory_learned_for_something_else(two_link, tmp_path):
    path = tmp_path / "m.npz"
    ctrl = _ctrl(two_link)
    ctrl.memory[:] = 1.0
    ctrl.save(path)
    heavier = dataclasses.replace(plant_robot(two_link, mass_scale=1.2), name=two_link.name)
    others = {
        "reference": Controller(
            two_link,
            p.SinusoidReference(amplitude=[0.2, 0.2], omega=[3.0, 3.0]),
            SURFACE,
            _law(two_link),
            period=1e-3,
            duration=0.05,
        ),
        "surface": Controller(
            two_link, REF, p.PredefinedTimeSurface.paper(Ts=0.2), _law(two_link), period=1e-3, duration=0.05
        ),
        "law": Controller(
            two_link, REF, SURFACE, p.LAWS["realisable"](two_link, Ks=[61.0, 30.0]), period=1e-3, duration=0.05
        ),
        "arm": Controller(heavier, REF, SURFACE, _law(heavier), period=1e-3, duration=0.05),
    }
    for key, other in others.items():
        with pytest.raises(p.ParameterError, match=f"learned for another {key}"):
            other.restore(path)
        assert np.all(other.memory == 0.0) and other.trials == 0
    ctrl.memory[3, 1] = np.nan
    ctrl.save(path)
    with pytest.raises(p.ResultFormatError, match=r"1 non-finite values \(first at sample 3, joint 1: nan\)"):
        _ctrl(two_link).restore(path)
    path.write_bytes(b"")
    with pytest.raises(p.ResultFormatError, match="not a saved controller memory"):
        _ctrl(two_link).restore(path)
