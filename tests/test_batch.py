"""Batched Monte Carlo gives exactly the runs it batches."""

from __future__ import annotations

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.batch import run_ilc_batch


def test_batch_equals_independent_runs():
    robot = p.load_robot("two_link")
    args = (p.SinusoidReference.paper(), p.PredefinedTimeSurface.paper(Ts=1.0), p.PDTypeILC.paper())
    batch = run_ilc_batch(robot, *args, seeds=[3, 4, 5], trials=2, duration=2.0, workers=2)
    assert len(batch) == 3
    for seed, result in zip([3, 4, 5], batch):
        alone = p.run_ilc(robot, *args, trials=2, duration=2.0, seed=seed)
        for a, b in zip(result.trials, alone.trials):
            np.testing.assert_array_equal(a.u, b.u)
        assert result.meta["seed"] == seed


def test_batch_needs_seeds():
    robot = p.load_robot("two_link")
    with pytest.raises(p.ParameterError, match="at least one run"):
        run_ilc_batch(
            robot,
            p.SinusoidReference.paper(),
            p.PredefinedTimeSurface.paper(Ts=1.0),
            p.PDTypeILC.paper(),
            seeds=[],
            trials=1,
            duration=2.0,
        )


def test_batch_runs_the_digital_mode_on_a_plant_with_initial_states_and_resume(two_link):
    from pdtilc_pin.laws import LawContext, law_from_params
    from pdtilc_pin.sim import DigitalSettings, PlantSettings

    law = law_from_params("realisable", {}, LawContext(two_link, np.array([[0.0, 1.0], [1.0, 0.0]]), dt=1e-3))
    args = (p.SinusoidReference.paper(), p.PredefinedTimeSurface(Ts=0.5), law)
    digital = DigitalSettings(noise_q=1e-5, seed=7)
    plant = PlantSettings(payload=0.5).build(two_link)
    states = [p.paper_initial_states(2, 2, 11, spread=1.0), None]
    common = dict(trials=2, duration=1.0, digital=digital, plant=plant)
    first = p.run_ilc(
        two_link, *args, trials=1, duration=1.0, digital=digital, plant=plant, initial_states=states[0][:1]
    )
    batch = run_ilc_batch(
        two_link, *args, seeds=[1, 2], initial_states=states, resume=[first, None], workers=2, **common
    )
    for seed, x0, result in zip([1, 2], states, batch):
        alone = p.run_ilc(two_link, *args, seed=seed, initial_states=x0, **common)
        assert result.meta["plant"] == "two_link (plant)" and len(result) == 2
        for a, b in zip(result.trials, alone.trials):
            np.testing.assert_array_equal(a.u, b.u)
    with pytest.raises(p.ParameterError, match="one entry per seed"):
        run_ilc_batch(two_link, *args, seeds=[1, 2], initial_states=[None], **common)
