"""Per-trial metrics against hand-computed arrays: torque steps, total variation, peaks."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.metrics import TrialMetrics, torque_steps, trial_metrics


def _trial(t: np.ndarray, u: np.ndarray, e: np.ndarray) -> p.Trial:
    zeros = np.zeros_like(u)
    return p.Trial(
        t=t,
        q=e.copy(),
        v=zeros,
        qdd=zeros,
        u=u,
        e=e,
        edot=zeros,
        s=zeros,
        sdot=zeros,
        rho=np.full(len(t), 0.5),
        x0=np.zeros(2 * u.shape[1]),
        s0=np.zeros(u.shape[1]),
    )


T = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
U = np.array([[-50.0, 0.0], [10.0, -1.0], [10.0, 1.0], [7.0, 1.0], [8.0, -2.0], [8.5, -2.0]])
E = np.array([[1.0, -2.0], [0.5, 0.1], [0.0, 0.0], [1e-3, -1e-3], [-2e-3, 0.0], [0.0, 4e-3]])


def test_torque_steps_by_hand():
    # From t = 2 s: joint 1 steps |7 − 10|, |8 − 7|, |8.5 − 8| = 3, 1, 0.5; joint 2: 0, 3, 0.
    step, variation = torque_steps(T, U, 2.0)
    np.testing.assert_allclose(step, [3.0, 3.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(variation, [4.5, 3.0], rtol=0, atol=1e-15)
    # From t = 0 the first step (|10 − (−50)| = 60) counts.
    step0, variation0 = torque_steps(T, U, 0.0)
    np.testing.assert_allclose(step0, [60.0, 3.0])
    np.testing.assert_allclose(variation0, [60.0 + 0.0 + 3.0 + 1.0 + 0.5, 1.0 + 2.0 + 0.0 + 3.0 + 0.0])
    # Fewer than two samples after the start: no step to measure.
    assert np.all(np.isnan(torque_steps(T, U, 5.0)[0])) and np.all(np.isnan(torque_steps(T, U, 9.0)[1]))


def test_trial_metrics_by_hand():
    surface = p.PredefinedTimeSurface(Ts=3.0)
    m = trial_metrics(_trial(T, U, E), surface, transient_s=2.0, settle_tol=1.5e-3)
    assert m.peak_torque == [50.0, 2.0]  # over the whole trial, t = 0 included
    assert m.peak_torque_after_transient == [10.0, 2.0]
    assert m.max_torque_step_after_transient == [3.0, 3.0]
    assert m.torque_variation_after_transient == [4.5, 3.0]
    np.testing.assert_allclose(m.mae_after_ts, [(1e-3 + 2e-3 + 0.0) / 3, (1e-3 + 0.0 + 4e-3) / 3])
    np.testing.assert_allclose(m.max_error_after_ts, [2e-3, 4e-3])
    assert m.settling_time[0] == 5.0 and math.isinf(m.settling_time[1])
    assert m.rho_max == 0.5


def test_metrics_round_trip_and_older_saves():
    m = trial_metrics(_trial(T, U, E), p.PredefinedTimeSurface(Ts=3.0), transient_s=2.0)
    assert TrialMetrics.from_dict(m.to_dict()) == m
    # A save from before the torque-smoothness metrics loads, with NaN for them.
    old = {k: v for k, v in m.to_dict().items() if not k.endswith("_after_transient") or k.startswith("peak")}
    loaded = TrialMetrics.from_dict(old)
    assert loaded.peak_torque == m.peak_torque
    assert all(math.isnan(x) for x in loaded.max_torque_step_after_transient + loaded.torque_variation_after_transient)
    with pytest.raises(p.ResultFormatError, match="trial metrics have keys"):
        TrialMetrics.from_dict({**m.to_dict(), "bogus": 1.0})
