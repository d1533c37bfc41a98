"""Figures and report text say what they show: coinciding runs stay visible, lines are labelled."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.app import plots
from pdtilc_pin.app.report import definitions, format_gain, settling_verdict, write_report


@pytest.fixture(scope="module")
def short_run() -> p.ILCResult:
    return p.run_ilc(
        p.load_robot("two_link"),
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=1.0),
        p.PDTypeILC.paper(),
        trials=3,
        duration=2.0,
        seed=0,
    )


@pytest.fixture
def kept(monkeypatch):
    """The figures a plot function draws, kept open for inspection."""
    figures = []
    real = plots.save_figure

    def keep(fig, path):
        figures.append(fig)
        return real(fig, path)

    monkeypatch.setattr(plots, "save_figure", keep)
    return figures


def test_coinciding_runs_both_stay_visible(short_run, kept, tmp_path):
    plots.plot_mae({"Case 1": short_run, "Case 2": short_run}, tmp_path / "mae.png", 0.004)
    ax = kept[0].axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    one, two = lines["Case 1: joint1"], lines["Case 2: joint1"]
    np.testing.assert_array_equal(one.get_ydata(), two.get_ydata())
    # Same values, told apart: shifted along k, another line style, hollow markers.
    assert np.all(two.get_xdata() - one.get_xdata() > 0.05)
    assert one.get_linestyle() != two.get_linestyle() and two.get_markerfacecolor() == "none"
    assert "Case 1 and Case 2 coincide" in ax.get_title()


def test_runs_that_differ_are_not_said_to_coincide(short_run, kept, tmp_path):
    other = p.run_ilc(
        p.load_robot("two_link"),
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=1.0),
        p.PDTypeILC.paper(),
        trials=3,
        duration=2.0,
        seed=5,
    )
    plots.plot_mae({"a": short_run, "b": other}, tmp_path / "mae.png")
    assert "coincide" not in kept[0].axes[0].get_title()


def test_threshold_line_is_neutral_unless_named(short_run, kept, tmp_path):
    plots.plot_mae({"run": short_run}, tmp_path / "a.png", 0.004)
    plots.plot_mae({"run": short_run}, tmp_path / "b.png", 0.004, "paper's claim 0.004 rad")
    labels = [[line.get_label() for line in fig.axes[0].get_lines()] for fig in kept]
    assert "threshold (0.004 rad)" in labels[0] and not any("paper" in x for x in labels[0])
    assert "paper's claim 0.004 rad" in labels[1]


def test_control_limits_are_in_the_legend(short_run, kept, tmp_path):
    plots.plot_control(short_run, 3, tmp_path / "u.png", "run: control input at trial 3", (60.0, 30.0), "claim")
    ax = kept[0].axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "±60 N·m: claim, u1" in legend and "±30 N·m: claim, u2" in legend
    assert "axis clipped" not in ax.get_title()
    # When the first instants leave the chart, the title says by how much.
    u = short_run.trials[2].u
    if np.abs(u).max() > 1.15 * np.abs(u[short_run.trials[2].t >= plots.CONTROL_ZOOM_S]).max():
        assert f"|u| peaks at {np.abs(u).max():.0f} N·m" in ax.get_title()


def test_gains_print_rounded():
    assert format_gain([[1500.0, 0.0], [0.0, 400.0]]) == "diag(1500, 400)"
    assert format_gain(np.diag([1234.56789, 0.000123456])) == "diag(1235, 0.0001235)"
    assert format_gain([[2.0, 0.123456], [0.123456, 3.0]]) == "[[2, 0.1235], [0.1235, 3]]"


def test_report_defines_its_terms_once_and_rounds_gains(short_run, tmp_path):
    text = write_report(tmp_path / "R.md", "t", {"a": short_run, "b": short_run}).read_text()
    assert text.count("**settling**") == 1 and text.count("**after transient**") == 1
    assert "B = M⁻¹(q(t))" in definitions(short_run)
    assert "H1 = diag(1500, 800), H2 = diag(1500, 400)" in text
    assert "mean\\|e\\| after Ts j1 [rad]" in text


def _with_settling(result: p.ILCResult, settling: list[list[float]]) -> p.ILCResult:
    metrics = [replace(m, settling_time=row) for m, row in zip(result.metrics, settling)]
    return p.ILCResult(trials=result.trials, metrics=metrics, meta=result.meta)


def test_settling_verdict_against_ts(short_run):
    ts = short_run.surface.Ts  # 1 s
    met = settling_verdict(_with_settling(short_run, [[9.0, 9.0], [0.5, 0.9], [0.25, 0.75]]))
    assert met == "**met**: in trials 2–3 every joint settles before Ts = 1 s (latest 0.90 s)."
    late = settling_verdict(_with_settling(short_run, [[0.1, 0.1], [1.5, 0.9], [0.25, float("inf")]]))
    assert late.startswith(f"**NOT met**: in trials 2–3, 2 trial-joints settle after Ts = {ts:g} s or never")
    assert "trial 2 joint 1 1.5 s" in late and "trial 3 joint 2 never" in late
