"""The faster forms of two hot loops compute the former expressions bit for bit."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import pdtilc_pin as p
from pdtilc_pin.laws.realisable import model_residual
from pdtilc_pin.laws.sampled_loop import loop_polynomial


def _polymul_form(g, a, d, mu_a, beta):
    """loop_polynomial as it was written with np.polymul / np.polyadd."""
    zm1 = np.array([1.0, -1.0])
    filt = np.array([1.0, beta - 1.0])
    first = np.polymul(np.polymul(np.polymul(zm1, zm1), filt), np.r_[1.0, np.zeros(d)])
    surface = np.array([1.0 + 0.5 * a, -1.0 + 0.5 * a])
    second = g * np.polymul(surface, filt)
    third = mu_a * np.polymul(zm1, np.polyadd(beta * zm1, a * filt))
    return np.asarray(np.polyadd(np.polyadd(first, second), third), dtype=float)


def test_loop_polynomial_is_the_polymul_form():
    rng = np.random.default_rng(7)
    for _ in range(500):
        g, a, mu_a, beta = rng.uniform(0, 3), rng.uniform(0, 2), rng.uniform(0, 1.5), rng.uniform(0.01, 1)
        d = int(rng.integers(0, 5))
        np.testing.assert_array_equal(loop_polynomial(g, a, d, mu_a, beta), _polymul_form(g, a, d, mu_a, beta))
    np.testing.assert_array_equal(loop_polynomial(0.0, 0.3, 0, 0.0, 1.0), _polymul_form(0.0, 0.3, 0, 0.0, 1.0))


def test_model_residual_batch_equals_the_per_sample_crba_form():
    robot = p.load_robot("two_link")
    result = p.run_ilc(
        robot,
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=0.4),
        p.PDTypeILC.paper(),
        trials=1,
        duration=0.5,
        seed=0,
    )
    trial = result.trials[0]
    data = robot.model.createData()
    got = model_residual(robot, trial, full=False, shift=1)
    dt = float(trial.t[1] - trial.t[0])
    idx = np.minimum(np.arange(len(trial.t)) + 1, len(trial.t) - 1)
    eddot = np.gradient(trial.edot, dt, axis=0)[idx]
    want = np.array(trial.u, dtype=float)
    for i, q in enumerate(trial.q[idx]):
        m = pin.crba(robot.model, data, q)
        want[i] -= (np.triu(m) + np.triu(m, 1).T) @ eddot[i]
    # the kernel's batch M(q_i)·x_i (kernel.mass_times_rows) sums in another order: equal to rounding
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("d", [0, 1, 2])
def test_batched_stability_scan_is_loop_stable_elementwise(d):
    """sampled_loop._stable_many (one eigvals call over the scan) decides as loop_stable (np.roots) g by g."""
    import itertools

    from pdtilc_pin.laws import sampled_loop as sl

    gs = np.linspace(0.0, 4.0, 401)[1:]
    for a, mu_a, beta in itertools.product([1e-3, 0.1, 0.9], [0.0, 0.5], [1.0, 0.2]):
        want = [sl.loop_stable(float(g), a, d, mu_a, beta) for g in gs]
        assert list(sl._stable_many(gs, a, d, mu_a, beta)) == want, (a, d, mu_a, beta)
