"""The digital mode's config sections: defaults, validation with key paths, and the engines agreeing."""

from __future__ import annotations

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin import kernel
from pdtilc_pin.app.config import parse_config
from pdtilc_pin.app.experiment import build_experiment
from pdtilc_pin.laws import LawContext, law_from_params
from pdtilc_pin.sim import DigitalSettings, TimeGrid, simulate_trial


def _cfg(**sections):
    doc = {"robot": {"source": "two_link"}}
    for name, table in sections.items():
        doc.setdefault(name, {}).update(table)
    return doc


def test_defaults_are_the_issues():
    c = parse_config(_cfg())
    assert (c.mode, c.period, c.noise_q, c.noise_v, c.encoder_counts, c.sensor_delay) == ("ideal", 1e-3, 0, 0, 0, 0)
    assert (c.acceleration, c.actuator_delay, c.payload, c.mass_scale, c.nonrepetitive) == ("difference", 0, 0, 1, 0)
    assert c.check_stability is True and build_experiment(c).digital is None
    exp = build_experiment(parse_config(_cfg(controller={"mode": "digital"}, plant={"payload": 2.0})))
    assert exp.digital is not None and exp.digital.torque_limit == tuple(exp.robot.effort_limits)  # URDF efforts
    assert exp.plant is not None and exp.plant.total_mass == pytest.approx(exp.robot.total_mass + 2.0)
    none = build_experiment(parse_config(_cfg(controller={"mode": "digital"}, actuators={"torque_limit": "none"})))
    assert none.digital is not None and none.digital.torque_limit is None


@pytest.mark.parametrize(
    "doc, message",
    [
        (_cfg(controller={"mode": "analog"}), "controller.mode must be one of 'ideal', 'digital'"),
        (_cfg(controller={"period": 0.0}), "controller.period must lie in (0.0, 0.1]"),
        (_cfg(controller={"mode": "digital", "period": 0.003}), "whole number of controller.period"),
        (_cfg(simulation={"substeps": 0}), "simulation.substeps must be >= 1"),
        (_cfg(sensors={"noise_q": -1e-3}), "sensors.noise_q must lie in [0.0, inf]"),
        (_cfg(sensors={"delay": 1.5}), "sensors.delay must be an integer"),
        (_cfg(sensors={"acceleration": "magic"}), "sensors.acceleration must be one of 'difference', 'filtered'"),
        (_cfg(sensors={"cutoff": 600.0}), "sensors.cutoff must lie in (0.0, 500.0)"),
        (_cfg(sensors={"lag": 1}), "unknown key sensors.lag"),
        (_cfg(actuators={"torque_limit": [1.0, -2.0]}), "actuators.torque_limit must be > 0"),
        (_cfg(plant={"mass_scale": 0.0}), "plant.mass_scale must lie in (0.0, inf]"),
        (_cfg(disturbance={"nonrepetitive": -1}), "disturbance.nonrepetitive must lie in [0.0, inf]"),
        (_cfg(law={"type": "realisable", "gamma": 2.5}), "gamma"),
    ],
)
def test_bad_digital_keys_are_named(doc, message):
    with pytest.raises(p.ConfigError, match=None) as info:
        parse_config(doc)
    assert message in str(info.value)


requires_digital_kernel = pytest.mark.skipif(
    kernel.kernel_status() != "compiled" or not hasattr(kernel.load_kernel().Kernel, "run_digital"),
    reason="the compiled kernel with the digital mode is not built",
)


@requires_digital_kernel
@pytest.mark.parametrize("name", ["two_link", "ur5"])
def test_compiled_digital_matches_the_controller(name):
    """With noise, quantisation, delays, saturation, payload and d_nr: the kernel computes what the Controller does."""
    robot = p.load_robot(name)
    n = robot.nv
    ref = p.SinusoidReference(amplitude=np.full(n, 0.3), omega=np.linspace(1.0, 2.0, n), offset=0.1)
    surface = p.PredefinedTimeSurface(Ts=0.2)
    law = law_from_params("realisable", {}, LawContext(robot, np.zeros((1, n)) + 0.1))
    limit = tuple(0.5 * np.array([robot.inverse_dynamics(ref.position(0.0), np.zeros(n), np.zeros(n))]).ravel() + 5.0)
    settings = DigitalSettings(
        noise_q=1e-4,
        noise_v=1e-4,
        encoder_counts=2**14,
        sensor_delay=1,
        actuator_delay=1,
        torque_limit=tuple(np.abs(limit)),
        nonrepetitive=1.0,
        acceleration="filtered",
    )
    plant = p.plant_robot(robot, payload=0.5)
    grid = TimeGrid(0.3, 1e-3)
    mem_c = mem_p = None
    x0 = np.concatenate([ref.position(0.0) + 0.05, np.zeros(n)])
    for k in (1, 2):
        kw = dict(digital=settings, plant=plant, trial_index=k, disturbance=lambda t: np.sin(t) * np.ones(n))
        tc = simulate_trial(robot, ref, surface, law, x0, mem_c, grid, engine="compiled", **kw)
        tp = simulate_trial(robot, ref, surface, law, x0, mem_p, grid, engine="python", **kw)
        for field in p.Trial.ARRAYS:
            a, b = getattr(tc, field), getattr(tp, field)
            scale = max(1.0, float(np.nanmax(np.abs(b))))
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale, err_msg=field)
        mem_c, mem_p = (
            law.next_memory(np.zeros_like(tc.u) if mem_c is None else mem_c, tc),
            law.next_memory(np.zeros_like(tp.u) if mem_p is None else mem_p, tp),
        )
