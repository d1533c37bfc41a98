"""ILCResult.plot_* and Comparison.plot_error: matplotlib Figures drawn from the result's own arrays."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

import pdtilc_pin as p
from pdtilc_pin.app.compare import compare_laws
from pdtilc_pin.app.config import load_config, shipped_configs


@pytest.fixture(scope="module")
def run() -> p.ILCResult:
    return p.run_ilc(
        p.load_robot("two_link"),
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=1.0),
        p.PDTypeILC.paper(),
        trials=3,
        duration=2.0,
        seed=0,
    )


def _line(ax, label):
    (line,) = [x for x in ax.get_lines() if x.get_label() == label]
    return line


def test_tracking_draws_each_joint_and_its_reference(run):
    fig = run.plot_tracking([1, 3])
    assert isinstance(fig, Figure) and len(fig.axes) == 2 * 2  # two trials × two joints
    trial = run.trials[2]
    ax = fig.axes[2 + 1]  # trial 3, joint 2
    step = max(1, int(np.ceil(len(trial.t) / 4000)))
    np.testing.assert_array_equal(_line(ax, "joint").get_xdata(), trial.t[::step])
    np.testing.assert_array_equal(_line(ax, "joint").get_ydata(), trial.q[::step, 1])
    np.testing.assert_array_equal(_line(ax, "reference").get_ydata(), (trial.q - trial.e)[::step, 1])
    assert run.plot_tracking().axes[0].get_title() == "trial 3: joint1"  # default: the last trial


def test_error_is_the_mae_per_joint_on_a_log_axis(run):
    fig = run.plot_error(threshold=0.004)
    (ax,) = fig.axes
    assert ax.get_yscale() == "log"
    for j, joint in enumerate(("joint1", "joint2")):
        line = _line(ax, f"run: {joint}")
        np.testing.assert_array_equal(line.get_xdata(), [1, 2, 3])
        np.testing.assert_array_equal(line.get_ydata(), run.mae_after_ts[:, j])
    assert "threshold (0.004 rad)" in [x.get_label() for x in ax.get_lines()]


def test_torque_is_u_of_the_trial(run):
    fig = run.plot_torque(2, limits=(60.0, 30.0))
    (ax,) = fig.axes
    trial = run.trials[1]
    line = _line(ax, "u1 (joint1)")
    np.testing.assert_array_equal(line.get_ydata(), trial.u[:, 0])
    np.testing.assert_array_equal(line.get_xdata(), trial.t)
    assert "control input at trial 2" in ax.get_title()
    with pytest.raises(ValueError, match="trial 4 is not in the run"):
        run.plot_torque(4)


def test_comparison_plot_has_one_line_per_law():
    config = load_config(shipped_configs()["paper"]).with_overrides(trials=2, duration=2.0, Ts=0.8)
    comparison = compare_laws(config, ["paper", "pd"], progress=False, ablations=False)
    (ax,) = comparison.plot_error().axes
    for o in comparison.outcomes:
        np.testing.assert_array_equal(_line(ax, o.label or o.law).get_ydata(), [max(r) for r in o.mae_after_ts])
