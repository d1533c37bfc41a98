"""The compiled controller step (engine="compiled") is the Python step: same commands, logs, memory, errors.

Two controllers of the same law (built twice from the registry) see the same measured q, q̇ — the
reference plus a deterministic offset and seeded noise of 1e-4 rad — for two trials of 0.3 s at
1 kHz (301 steps each, the second with the memory the first one learned). Their commands and their
trials (every signal, ρ, S0) agree to 1e-12 (relative, with a floor of 1e-12 absolute: the kernel
forms the model term as RNEA(q, q̇, ·) where Python forms M̂·(·) + ĥ), the memory they learn to
1e-12 of the trial's largest torque.
"""

from __future__ import annotations

import copy
import functools
import time

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin import kernel
from pdtilc_pin.controller import Controller, compiled_step_laws
from pdtilc_pin.exceptions import DivergenceError, ParameterError, ShapeError
from pdtilc_pin.laws import LAWS, LawContext, LearningLaw, law_from_params
from pdtilc_pin.laws.position import ReferenceUpdateILC
from pdtilc_pin.trial import SIGNALS

pytestmark = pytest.mark.skipif(
    not kernel.has_step(kernel.load_kernel() if kernel.kernel_status() == "compiled" else None),
    reason=f"the compiled step is not available ({kernel.kernel_status()})",
)

TC, DURATION, TOL = 1e-3, 0.3, 1e-12


def _reference(n: int) -> p.SinusoidReference:
    return p.SinusoidReference(amplitude=np.full(n, 0.3), omega=np.linspace(1.0, 2.0, n), offset=0.1)


def _surface() -> p.PredefinedTimeSurface:
    return p.PredefinedTimeSurface(Ts=0.2, alpha=20.0)


def _measurements(ctrl: Controller, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """q, q̇ at the samples: the reference, an offset that decays and a wobble, noise 1e-4."""
    rng = np.random.default_rng(seed)
    t = ctrl.grid.times[:, None]
    j = np.arange(ctrl.n)[None, :]
    q = ctrl._qd + 0.02 * np.exp(-5.0 * t) * np.cos(j) + 0.005 * np.sin(7.0 * t + j)
    v = ctrl._vd - 0.1 * np.exp(-5.0 * t) * np.cos(j) + 0.035 * np.cos(7.0 * t + j)
    return q + 1e-4 * rng.standard_normal(q.shape), v + 1e-4 * rng.standard_normal(v.shape)


def _close(a: np.ndarray, b: np.ndarray, what: str, *, scale: float | None = None) -> None:
    """|a − b| ≤ 1e-12·max(1, |b|) entry by entry, or ≤ 1e-12·max(1, scale) when a scale is given."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    both_nan = np.isnan(a) & np.isnan(b)
    floor = np.maximum(1.0, np.abs(b)) if scale is None else max(1.0, scale)
    err = np.where(both_nan, 0.0, np.abs(a - b) / floor)
    assert err.max(initial=0.0) <= TOL, f"{what}: {err.max():.3g} > {TOL:g}"


def _pair(robot: p.Robot, make_law, **kw) -> tuple[Controller, Controller]:
    ref = _reference(robot.nv)
    made = [
        Controller(robot, ref, _surface(), make_law(), period=TC, duration=DURATION, engine=engine, **kw)
        for engine in ("python", "compiled")
    ]
    assert [c.engine for c in made] == ["python", "compiled"]
    return made[0], made[1]


def _compare_trials(py: Controller, cc: Controller, seed: int, trials: int = 2, previous=None) -> None:
    for k in range(trials):
        q, v = _measurements(py, seed + k)
        py.start_trial(previous)
        cc.start_trial(previous)
        for i in range(py.samples):
            t = i * TC
            _close(cc.step(t, q[i], v[i]), py.step(t, q[i], v[i]), f"trial {k + 1} step {i}")
        tp, tc = py.end_trial(), cc.end_trial()
        for name in (*SIGNALS, "rho", "s0", "x0"):
            _close(getattr(tc, name), getattr(tp, name), f"trial {k + 1} {name}")
        # The update differences the logged signals (u − RNEA(q, q̇, q̈), …): its error is relative to the
        # trial's torques, not to each (possibly small) entry of the memory.
        _close(cc.memory, py.memory, f"memory after trial {k + 1}", scale=float(np.abs(tp.u).max()))
        assert cc.overruns >= 0 and np.all(np.isfinite(cc.step_times))


@functools.cache
def _pristine(name: str, robot: p.Robot) -> LearningLaw:
    """The registry's law with its default (derived) gains, built once per arm: deriving them takes seconds."""
    ref = _reference(robot.nv)
    return law_from_params(name, {}, LawContext(robot, np.vstack([ref.position(0.0), ref.position(0.0) + 0.02])))


def _registry_law(name: str, robot: p.Robot):
    return lambda: copy.deepcopy(_pristine(name, robot))


@pytest.mark.parametrize("acceleration", ["difference", "filtered"])
@pytest.mark.parametrize("arm", ["two_link", "ur5"])
@pytest.mark.parametrize("name", list(LAWS))
def test_compiled_step_equals_the_python_step_for_every_law(name, arm, acceleration, request):
    robot = request.getfixturevalue(arm)
    py, cc = _pair(robot, _registry_law(name, robot), acceleration=acceleration)
    # Watchdog off in both (max_overruns None); the deadline only counts.
    _compare_trials(py, cc, seed=11)


@pytest.mark.parametrize("name", ["paper", "ct_ilc", "realisable"])
def test_compiled_step_equals_the_python_step_with_torque_and_rate_limits(name, two_link):
    # Limits of about a tenth of the unlimited torque: both clip at most steps.
    py, cc = _pair(two_link, _registry_law(name, two_link), torque_limit=[20.0, 5.0], torque_rate_limit=2000.0)
    _compare_trials(py, cc, seed=3, previous=np.array([1.0, -1.0]))
    assert np.any(np.abs(py.memory) >= 5.0 - 1e-9)  # the limit was reached (the memory is the applied torque)


@pytest.mark.parametrize("acceleration", ["difference", "filtered"])
@pytest.mark.parametrize("arm", ["two_link", "ur5"])
def test_compiled_step_equals_the_python_step_on_the_position_interface(arm, acceleration, request):
    robot = request.getfixturevalue(arm)
    py, cc = _pair(robot, lambda: ReferenceUpdateILC(robot.nv, _surface(), TC), acceleration=acceleration)
    assert cc.interface == "position"
    _compare_trials(py, cc, seed=5)


@pytest.mark.parametrize("interface", ["torque", "position"])
def test_abort_then_hold_is_the_same_in_both_engines(interface, ur5):
    n = ur5.nv
    make = (lambda: ReferenceUpdateILC(n, _surface(), TC)) if interface == "position" else _registry_law("paper", ur5)
    kw = {} if interface == "position" else {"torque_limit": 50.0, "torque_rate_limit": 5000.0}
    py, cc = _pair(ur5, make, **kw)
    _compare_trials(py, cc, seed=1, trials=1)  # a memory to keep
    kept = py.memory.copy()
    q, v = _measurements(py, 9)
    for c in (py, cc):
        c.start_trial()
    for i in range(120):
        if i == 100:
            py.abort_trial("test")
            cc.abort_trial("test")
        # The hold ignores t; it ramps from the last torque at the rate limit (torque), or holds q (position).
        _close(cc.step(i * TC, q[i], v[i]), py.step(i * TC, q[i], v[i]), f"step {i}")
    assert py.holding == cc.holding == "test"
    with pytest.raises(ParameterError, match="aborted"):
        cc.finish_trial()
    _close(cc.memory, kept, "memory kept")
    assert cc.trials == py.trials == 1
    cc.start_trial()  # a new trial ends the hold
    assert cc.holding == "" and cc.step(0.0, q[0], v[0]).shape == (n,)


def test_the_compiled_watchdog_counts_overruns_then_aborts_and_holds(two_link):
    # A deadline no step meets: every step overruns; the third is past max_overruns = 2 and holds.
    law = _registry_law("paper", two_link)
    py, cc = _pair(two_link, law, deadline=1e-12, max_overruns=2)
    q, v = _measurements(py, 2)
    out = {}
    for c in (py, cc):
        c.start_trial()
        out[c.engine] = [c.step(i * TC, q[i], v[i]) for i in range(6)]
        assert c.overruns == 3 and "3 steps overran the deadline" in c.holding
        assert np.all(c.step_times[:3] > 0) and np.all(np.isnan(c.step_times[3:]))
    for i, (a, b) in enumerate(zip(out["compiled"], out["python"])):
        _close(a, b, f"step {i}")


def test_a_fake_clock_drives_the_compiled_watchdog_too(two_link):
    ticks = iter(np.arange(0.0, 100.0, 0.0015))  # every step takes 1.5 ms by this clock: all overrun
    ctrl = Controller(
        two_link,
        _reference(2),
        _surface(),
        _registry_law("paper", two_link)(),
        period=TC,
        duration=DURATION,
        max_overruns=1,
        clock=lambda: float(next(ticks)),
        engine="compiled",
    )
    q, v = _measurements(ctrl, 0)
    ctrl.start_trial()
    ctrl.step(0.0, q[0], v[0])
    assert ctrl.overruns == 1 and not ctrl.holding and ctrl.step_times[0] == pytest.approx(1.5e-3)
    ctrl.step(TC, q[1], v[1])
    assert ctrl.overruns == 2 and "max_overruns = 1" in ctrl.holding


def test_compiled_step_converts_and_refuses_inputs_as_python_does(two_link):
    py, cc = _pair(two_link, _registry_law("pd", two_link))
    q, v = _measurements(py, 4)
    for c in (py, cc):
        with pytest.raises(ParameterError, match=r"call start_trial\(\) before step\(\)"):
            c.step(0.0, q[0], v[0])
        c.start_trial()
    # an int t, lists, float32 and a column: converted
    _close(cc.step(0, list(q[0]), tuple(v[0])), py.step(0, list(q[0]), tuple(v[0])), "step 0")
    _close(
        cc.step(TC, q[1].astype(np.float32), v[1][:, None]),
        py.step(TC, q[1].astype(np.float32), v[1][:, None]),
        "step 1",
    )
    for c in (py, cc):
        with pytest.raises(ShapeError, match="q_measured"):
            c.step(2 * TC, "abc", v[2])
        with pytest.raises(ShapeError, match="v_measured"):
            c.step(2 * TC, q[2], v[2][:1])
        with pytest.raises(ParameterError, match=r"step 2 is at t = 0.002 s"):
            c.step(3 * TC, q[2], v[2])
        with pytest.raises(ParameterError, match="t \\[s\\] must be a number"):
            c.step("0.002", q[2], v[2])
        with pytest.raises(DivergenceError, match="turned non-finite at t = 0.002"):
            c.step(2 * TC, np.full(2, np.nan), v[2])
    for i in range(2, py.samples):
        _close(cc.step(i * TC, q[i], v[i]), py.step(i * TC, q[i], v[i]), f"step {i}")
    for c in (py, cc):
        with pytest.raises(ParameterError, match="it is over"):
            c.step(py.samples * TC, q[0], v[0])
    tc, tp = cc.end_trial(), py.end_trial()
    for name in SIGNALS:
        _close(getattr(tc, name), getattr(tp, name), name)


class _OwnFeedback(LearningLaw):
    """A law whose feedback is its own Python (not the generic form): the compiled step cannot run it."""

    name = ""

    def feedback(self, memory, sig):
        return memory - 10.0 * sig.e

    def update(self, memory, trial):
        return memory


def test_compiled_refuses_a_law_it_cannot_run_and_auto_falls_back(two_link):
    law = _OwnFeedback(2)
    with pytest.raises(ParameterError, match=r"cannot run law '_OwnFeedback'.*runs: paper, .*reference_ilc"):
        Controller(two_link, _reference(2), _surface(), law, period=TC, duration=DURATION, engine="compiled")
    assert Controller(two_link, _reference(2), _surface(), law, period=TC, duration=DURATION).engine == "python"
    with pytest.raises(ParameterError, match="engine must be one of"):
        Controller(two_link, _reference(2), _surface(), law, period=TC, duration=DURATION, engine="c++")
    assert set(compiled_step_laws()) == {*LAWS, "reference_ilc"}


def test_the_compiled_step_times_itself_on_the_default_clock(two_link):
    ctrl = Controller(
        two_link, _reference(2), _surface(), _registry_law("paper", two_link)(), period=TC, duration=DURATION
    )
    assert ctrl.engine == "compiled" and ctrl.clock is time.perf_counter
    q, v = _measurements(ctrl, 0)
    ctrl.start_trial()
    for i in range(ctrl.samples):
        ctrl.step(i * TC, q[i], v[i])
    # A step's own time is positive and below a second (not a timing goal: benchmarks/bench_controller.py).
    assert np.all(ctrl.step_times > 0) and np.all(ctrl.step_times < 1.0)


def test_robot_page_step_table_is_the_benchmark_json():
    """docs/robot.md's step table quotes benchmarks/controller.json (``python benchmarks/bench_controller.py``)."""
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    data = json.loads((root / "benchmarks" / "controller.json").read_text(encoding="utf-8"))
    page = (root / "docs" / "robot.md").read_text(encoding="utf-8")
    for name, cells in data["step"]["ur5"].items():
        c = cells["compiled"]
        assert f"| `{name}` | {c['step_p50_us']:.2f} / {c['step_p99_us']:.2f} / {c['step_max_us']:.0f} |" in page, name
        ms = 1e3 * data["laws"][name]["end_trial_median_s"]
        assert f"| {ms:.1f} |" in page, name


def test_a_refused_start_keeps_the_trial_and_a_failed_kernel_start_unbinds_it():
    """start_trial checks before it changes anything; a Step.start that fails leaves the stepper stopped, never
    pointing into the arrays of the trial it was replacing (they may be freed)."""
    import gc

    robot = p.load_robot("two_link")
    ref = p.SinusoidReference(amplitude=np.full(2, 0.3), omega=np.array([1.0, 2.0]), offset=0.1)
    ctrl = Controller(robot, ref, p.PredefinedTimeSurface(Ts=0.2, alpha=20.0), p.PDTypeILC.paper(), period=1e-3,
                      duration=0.5, engine="compiled")  # fmt: skip
    ctrl.start_trial()
    q, v = ctrl._qd[0].copy(), ctrl._vd[0].copy()
    ctrl.step(0.0, q, v)
    good = ctrl.memory
    ctrl.memory = np.zeros((ctrl.samples + 1, 2))
    with pytest.raises(ShapeError, match="memory must have shape"):
        ctrl.start_trial()
    with pytest.raises(ShapeError, match="previous_command"):
        ctrl.start_trial(previous_command=[1.0])
    ctrl.memory = good
    u1 = ctrl.step(1e-3, q, v)  # the trial goes on: its own log gets the command
    np.testing.assert_array_equal(ctrl._log["u"][1], u1)
    # The kernel's own check (a qd of another sample count) fails inside Step.start: the stepper is stopped.
    bad = np.zeros((ctrl.samples - 1, 2))
    with pytest.raises(ValueError, match="number of samples"):
        kernel.start_step(ctrl._lib, ctrl._stepper, ctrl.law, ctrl.surface, position=False,
                          inputs=(bad, bad, bad, np.zeros(ctrl.samples - 1), bad),
                          log={name: np.zeros((ctrl.samples, 2)) for name in SIGNALS}, signals=SIGNALS,
                          step_times=np.zeros(ctrl.samples), s0=np.zeros(2), previous=None)  # fmt: skip
    gc.collect()
    assert ctrl._stepper.step(2e-3, q, v) is None and kernel.STEP_STATUS[ctrl._stepper.status] == "not started"
