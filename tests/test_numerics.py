"""The paper's experiment near e = 0 (docs/numerics.md): error floor, torque, monotone learning, sensitivity."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import pdtilc_pin as p
from pdtilc_pin import kernel
from pdtilc_pin.app.paper import LAMBDA_READINGS, PaperSetup, run_paper_case
from pdtilc_pin.references import sample_reference

requires_kernel = pytest.mark.skipif(kernel.kernel_status() != "compiled", reason=kernel.kernel_status())
TRIALS = 6


@pytest.fixture(scope="module", params=LAMBDA_READINGS, ids=["lam=1/7", "lam=0.5", "lam=0.7"])
def paper_run(request) -> p.ILCResult:
    return run_paper_case(1, trials=TRIALS, lam=request.param)


def _inverse_dynamics_peak(result: p.ILCResult) -> float:
    setup = PaperSetup()
    qd, vd, ad = sample_reference(setup.reference, result.trials[0].t, 2)
    data = setup.robot.model.createData()
    return max(float(np.abs(pin.rnea(setup.robot.model, data, q, v, a)).max()) for q, v, a in zip(qd, vd, ad))


@requires_kernel
def test_learning_is_monotone_from_trial_3(paper_run):
    """From trial 3, the worst joint's mean |e| after Ts never rises above twice the previous trial's."""
    worst = paper_run.mae_after_ts.max(axis=1)
    assert np.all(worst[2:] <= 2.0 * worst[1:-1]), worst


@requires_kernel
def test_torque_after_ts_is_smooth_and_bounded(paper_run):
    """After Ts: |u| ≤ 1.2× and every step |Δu| ≤ 1% of the inverse-dynamics peak along the reference."""
    tau = _inverse_dynamics_peak(paper_run)
    for trial in paper_run.trials:
        after = trial.t >= paper_run.surface.Ts
        assert np.abs(trial.u[after]).max() <= 1.2 * tau
        assert np.abs(np.diff(trial.u[after], axis=0)).max() <= 0.01 * tau


@requires_kernel
def test_paper_error_floor():
    """λ = 0.5 (the `pdtilc paper` default): the worst mean |e| after Ts is ≤ 1e-8 rad from trial 3."""
    result = run_paper_case(1, trials=4)
    assert result.mae_after_ts[2:].max() <= 1e-8


@requires_kernel
@pytest.mark.parametrize("lam", LAMBDA_READINGS, ids=["lam=1/7", "lam=0.5", "lam=0.7"])
def test_rounding_does_not_grow(lam):
    """Moving every initial state by 1e-13 moves u by at most 1e-6 N·m over 3 trials: no rounding-level chaos."""
    x0 = p.paper_initial_states(3, 2, seed=0)
    base, moved = (run_paper_case(1, trials=3, lam=lam, seed=None, initial_states=x) for x in (x0, x0 + 1e-13))
    for a, b in zip(base.trials, moved.trials):
        assert np.abs(a.u - b.u).max() <= 1e-6
        assert np.abs(a.q - b.q).max() <= 1e-9
