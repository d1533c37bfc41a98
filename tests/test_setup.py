"""TrialSetup: one object for what a trial needs; the step decided in one place."""

from __future__ import annotations

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.sim import DigitalSettings, PlantSettings, TimeGrid, TrialSetup, run_trial, simulate_trial, trial_step


def _args():
    return p.SinusoidReference.paper(), p.PredefinedTimeSurface(Ts=0.5)


def test_the_step_is_the_period_in_digital_mode_else_dt(two_link):
    digital = DigitalSettings(period=2e-3)
    assert trial_step(1e-3, None) == 1e-3 and trial_step(1e-3, digital) == 2e-3
    ideal = TrialSetup.build(two_link, *_args(), duration=1.0, dt=5e-4)
    sampled = TrialSetup.build(two_link, *_args(), duration=1.0, dt=5e-4, digital=digital)
    assert (ideal.grid.dt, ideal.mode) == (5e-4, "ideal") and (sampled.grid.dt, sampled.mode) == (2e-3, "digital")


def test_run_trial_is_simulate_trial(two_link):
    law = p.PDTypeILC.paper()
    x0 = np.array([0.2, -0.1, 0.0, 0.3])
    setup = TrialSetup(two_link, *_args(), TimeGrid(1.0, 1e-3), engine="python")
    a = run_trial(setup, law, x0, None)
    b = simulate_trial(two_link, *_args(), law, x0, None, TimeGrid(1.0, 1e-3), engine="python")
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.u, b.u)


def test_a_setup_refuses_a_plant_it_cannot_use(two_link, ur5):
    grid = TimeGrid(1.0, 1e-3)
    heavier = PlantSettings(payload=1.0).build(two_link)
    with pytest.raises(p.ParameterError, match="digital mode only"):
        TrialSetup(two_link, *_args(), grid, plant=heavier)
    with pytest.raises(p.ShapeError, match="the plant has 6 joints; the controller's model has 2"):
        TrialSetup(two_link, *_args(), grid, digital=DigitalSettings(), plant=ur5)
    with pytest.raises(p.ParameterError, match="must equal the period"):
        TrialSetup(two_link, *_args(), TimeGrid(1.0, 5e-4), digital=DigitalSettings())
    assert TrialSetup(two_link, *_args(), grid, plant=two_link).plant is None  # the robot itself: no other plant
