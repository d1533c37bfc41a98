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
