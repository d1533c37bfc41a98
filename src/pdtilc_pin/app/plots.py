"""Figures of a learning run, shaped like the paper's Figures 3–11 (matplotlib).

One implementation for both users: each ``*_figure`` function builds a
:class:`matplotlib.figure.Figure` (no pyplot: nothing global is touched, the caller's backend
is left as it is), which :class:`~pdtilc_pin.results.ILCResult`'s ``plot_*`` methods return to a
Python user and the ``plot_*`` functions below write as PNG for the CLI (Agg, through the
figure's own canvas). Margins are fixed in inches (:func:`_margins`) instead of matplotlib's
tight layout, which drew every figure once more to measure it (measured with cProfile on
``pdtilc paper``: 1.7 s of the figures' 4.2 s); lines are drawn from at most
:data:`MAX_POINTS` samples.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..results import ILCResult

__all__ = [
    "control_figure",
    "error_log_figure",
    "mae_figure",
    "plot_control",
    "plot_error_log",
    "plot_mae",
    "plot_settling",
    "plot_tracking",
    "save_figure",
    "settling_figure",
    "tracking_figure",
    "write_figures",
]

DPI = 110
"""Resolution of the written PNGs [dots per inch]."""


MAX_POINTS = 4000
"""Lines are drawn from at most this many samples (every k-th): the same picture, far faster."""


def _thin(n_samples: int) -> slice:
    return slice(None, None, max(1, int(np.ceil(n_samples / MAX_POINTS))))


def _reference_on(result: ILCResult, k: int) -> np.ndarray:
    """q_d on trial k's grid: q − e (exact, no need to rebuild the reference)."""
    trial = result.trials[k - 1]
    return trial.q - trial.e


def _joint_label(result: ILCResult, j: int) -> str:
    names = result.meta.get("joint_names") or []
    return names[j] if j < len(names) else f"joint {j + 1}"


def _margins(fig: Figure, *, top: float = 0.45, left: float = 0.8, bottom: float = 0.55, right: float = 0.2) -> None:
    """Fixed margins [in] around the axes (room for the title, tick and axis labels)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1.0 - right / w, bottom=bottom / h, top=1.0 - top / h)


def _title_top(title: str) -> float:
    """The top margin [in] a title of this many lines needs."""
    return 0.25 + 0.22 * (title.count("\n") + 1)


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG at :data:`DPI` (Agg) and return the path."""
    fig.savefig(path, dpi=DPI)
    return path


def tracking_figure(result: ILCResult, trials: Sequence[int] | None = None, title: str | None = None) -> Figure:
    """Each joint against its reference, one row per trial (paper Figs. 3–7, 10); default: the last trial.

    Per axes: the reference q_d = q − e (dashed, label "reference"), the joint q (label "joint"),
    both [rad] against t [s], and Ts (dotted).
    """
    trials = [len(result)] if trials is None else [k for k in trials if 1 <= k <= len(result)]
    if not trials:
        raise ValueError(f"no trial to draw: the run has trials 1..{len(result)}")
    title = title if title is not None else f"tracking at trial{'s' if len(trials) > 1 else ''} {trials}"
    n = result.trials[0].q.shape[1]
    cols = min(n, 4)
    rows_per_trial = int(np.ceil(n / cols))
    fig = Figure(figsize=(4.2 * cols, 2.3 * len(trials) * rows_per_trial))
    axes = fig.subplots(len(trials) * rows_per_trial, cols, squeeze=False, sharex=True)
    ts = result.surface.Ts
    for r, k in enumerate(trials):
        trial = result.trials[k - 1]
        qd = _reference_on(result, k)
        sl = _thin(len(trial.t))
        for j in range(rows_per_trial * cols):
            ax = axes[r * rows_per_trial + j // cols][j % cols]
            if j >= n:
                ax.axis("off")
                continue
            ax.plot(trial.t[sl], qd[sl, j], "k--", lw=1.2, label="reference")
            ax.plot(trial.t[sl], trial.q[sl, j], lw=1.0, label="joint")
            ax.axvline(ts, color="r", lw=0.8, ls=":", label="Ts")
            ax.set_title(f"trial {k}: {_joint_label(result, j)}", fontsize=9)
            ax.set_ylabel("q [rad]", fontsize=8)
            lo, hi = np.percentile(qd[:, j], [0, 100])
            pad = max(0.5, 0.5 * (hi - lo))
            ax.set_ylim(min(lo - pad, trial.q[:, j].min()), max(hi + pad, trial.q[:, j].max()))
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0][0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    _margins(fig, top=_title_top(title) + 0.1)
    fig.subplots_adjust(hspace=0.5, wspace=0.3)
    return fig


def plot_tracking(result: ILCResult, trials: Sequence[int], path: Path, title: str) -> Path:
    """:func:`tracking_figure` written to ``path`` (PNG)."""
    return save_figure(tracking_figure(result, trials, title), path)


def plot_mae(
    results: Mapping[str, ILCResult],
    path: Path,
    threshold: float | None = None,
    threshold_label: str | None = None,
) -> Path:
    """:func:`mae_figure` written to ``path`` (PNG)."""
    return save_figure(mae_figure(results, threshold, threshold_label), path)


def mae_figure(
    results: Mapping[str, ILCResult],
    threshold: float | None = None,
    threshold_label: str | None = None,
) -> Figure:
    """Mean |e| after Ts [rad] against trial, log scale, per joint and run (paper Figs. 8, 11).

    Runs are told apart by colour, line style and filled/hollow markers, and drawn a little
    apart along the trial axis, so that a run lying on another (Case 1 and Case 2 often do)
    stays visible; the title says when two runs coincide.
    """
    fig = Figure(figsize=(7, 4.2))
    ax = fig.subplots()
    markers = "os^vD<>ph"
    runs = list(results.items())
    width = 0.08 * (len(runs) - 1)
    for c, (label, result) in enumerate(runs):
        mae = result.mae_after_ts
        shift = -width / 2 + 0.08 * c if len(runs) > 1 else 0.0
        k = np.arange(1, len(result) + 1) + shift
        for j in range(mae.shape[1]):
            ax.semilogy(
                k,
                mae[:, j],
                marker=markers[j % len(markers)],
                color=f"C{c}",
                ls=["-", "--", ":", "-."][c % 4],
                lw=1.6 if c == 0 else 1.0,
                ms=7 if c == 0 else 5,
                mfc=f"C{c}" if c == 0 else "none",
                alpha=0.9,
                label=f"{label}: {_joint_label(result, j)}",
            )
    same = []
    for i, (a, ra) in enumerate(runs):
        for b, rb in runs[i + 1 :]:
            if ra.mae_after_ts.shape != rb.mae_after_ts.shape:
                continue
            close = np.all(np.isclose(ra.mae_after_ts, rb.mae_after_ts, rtol=0.05, atol=0.0), axis=1)
            start = next((k for k in range(len(close)) if close[k:].all()), None)
            if start is not None and len(close) - start >= 2:
                same.append(f"{a} and {b} coincide" + (f" from trial {start + 1} on" if start else ""))
    if threshold is not None:
        ax.axhline(threshold, color="r", lw=0.8, ls=":", label=threshold_label or f"threshold ({threshold:g} rad)")
    ax.set_xlabel("trial k")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("mean |e| over [Ts, T] [rad]")
    title = "Iterative convergence of the mean absolute error after Ts"
    if same:
        title += f"\n{'; '.join(same)} (within 5 %): drawn slightly apart along k"
    ax.set_title(title, fontsize=10 if same else None)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    _margins(fig, top=_title_top(title))
    return fig


CONTROL_ZOOM_S = 0.5
"""The control figure's y axis fits |u| after this time [s]; the first instants' spike may leave it."""


def plot_control(
    result: ILCResult,
    k: int,
    path: Path,
    title: str,
    limits: Sequence[float] | None = None,
    limits_label: str = "limit",
) -> Path:
    """:func:`control_figure` written to ``path`` (PNG)."""
    return save_figure(control_figure(result, k, title, limits, limits_label), path)


def control_figure(
    result: ILCResult,
    k: int | None = None,
    title: str | None = None,
    limits: Sequence[float] | None = None,
    limits_label: str = "limit",
) -> Figure:
    """Applied torque u [N·m] against t [s] at trial k (default the last; paper Fig. 9), one line per joint.

    Optional bounds ±limits[j] per joint (in the legend).
    """
    k = len(result) if k is None else k
    if not 1 <= k <= len(result):
        raise ValueError(f"trial {k!r} is not in the run (trials 1..{len(result)})")
    title = title if title is not None else f"control input at trial {k}"
    trial = result.trials[k - 1]
    fig = Figure(figsize=(7, 4.2))
    ax = fig.subplots()
    sl = _thin(len(trial.t))
    for j in range(trial.u.shape[1]):
        ax.plot(trial.t[sl], trial.u[sl, j], lw=1.0, label=f"u{j + 1} ({_joint_label(result, j)})")
        if limits is not None and j < len(limits):
            ax.axhline(limits[j], color=f"C{j}", lw=0.9, ls=":", label=f"±{limits[j]:g} N·m: {limits_label}, u{j + 1}")
            ax.axhline(-limits[j], color=f"C{j}", lw=0.9, ls=":")
    late = trial.t >= CONTROL_ZOOM_S
    peak = np.abs(trial.u[late]).max() if np.any(late) else np.abs(trial.u).max()
    ax.set_ylim(-1.15 * peak, 1.15 * peak)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("u [N·m]")
    subtitle = ""
    early = float(np.abs(trial.u).max())
    if early > 1.15 * peak:
        subtitle = (
            f"\ny axis fitted to t ≥ {CONTROL_ZOOM_S:g} s; before that |u| peaks at {early:.0f} N·m, off the chart"
        )
    ax.set_title(title + subtitle, fontsize=10 if subtitle else None)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _margins(fig, top=_title_top(title + subtitle))
    return fig


def plot_settling(result: ILCResult, path: Path, title: str) -> Path:
    """:func:`settling_figure` written to ``path`` (PNG)."""
    return save_figure(settling_figure(result, title), path)


def settling_figure(result: ILCResult, title: str = "settling, measured and on S ≡ 0") -> Figure:
    """Measured settling time against that of the exact surface dynamics S ≡ 0 (same e(0), ė(0)), per trial, joint."""
    fig = Figure(figsize=(7, 4.2))
    ax = fig.subplots()
    k = np.arange(1, len(result) + 1)
    measured, bound = result.settling_time, result.settling_bound
    for j in range(measured.shape[1]):
        shown = np.where(np.isfinite(measured[:, j]), measured[:, j], np.nan)
        ax.plot(k, shown, "o-", color=f"C{j}", label=f"measured, {_joint_label(result, j)}")
        ax.plot(k, bound[:, j], "x:", color=f"C{j}", label=f"on S ≡ 0, {_joint_label(result, j)}")
    ax.axhline(result.surface.Ts, color="r", lw=0.8, label="Ts")
    ax.set_xlabel("trial k")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("settling time [s]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    _margins(fig, top=_title_top(title))
    return fig


def plot_error_log(result: ILCResult, trials: Sequence[int], path: Path, title: str) -> Path:
    """:func:`error_log_figure` written to ``path`` (PNG)."""
    return save_figure(error_log_figure(result, trials, title), path)


def error_log_figure(
    result: ILCResult, trials: Sequence[int] | None = None, title: str = "|e(t)|, log scale"
) -> Figure:
    """Worst joint's |e(t)| [rad] against t [s], log scale, one line per trial (default all): convergence before Ts."""
    trials = list(range(1, len(result) + 1)) if trials is None else [k for k in trials if 1 <= k <= len(result)]
    fig = Figure(figsize=(7, 4.2))
    ax = fig.subplots()
    for c, k in enumerate(trials):
        trial = result.trials[k - 1]
        sl = _thin(len(trial.t))
        worst = np.abs(trial.e).max(axis=1)
        # |e| = 0 exactly has no logarithm: draw it at the double-precision floor.
        ax.semilogy(trial.t[sl], np.maximum(worst[sl], 1e-16), lw=0.9, color=f"C{c}", label=f"trial {k}")
    ax.axvline(result.surface.Ts, color="r", lw=0.8, ls=":", label="Ts")
    ax.axhline(result.metrics[0].settle_tol, color="k", lw=0.7, ls="--", label="settling tolerance")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max over joints |e(t)| [rad]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    _margins(fig, top=_title_top(title))
    return fig


def write_figures(
    out: Path,
    results: Mapping[str, ILCResult],
    *,
    mae_threshold: float | None = None,
    torque_limits: Sequence[float] | None = None,
    mae_threshold_label: str | None = None,
    torque_limits_label: str = "limit",
) -> list[Path]:
    """The standard figure set for a run (one entry in ``results`` per case).

    The labels name what the threshold and the limits are (e.g. "paper's claim"); without
    them the lines are labelled neutrally ("threshold", "limit").
    """
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for label, result in results.items():
        slug = label.lower().replace(" ", "")
        k_last = len(result)
        picks = sorted({1, 3, 5, 7, k_last} & set(range(1, k_last + 1)))
        paths.append(plot_tracking(result, picks, out / f"{slug}_tracking.png", f"{label}: tracking at trials {picks}"))
        paths.append(
            plot_tracking(result, [k_last], out / f"{slug}_tracking_trial{k_last}.png", f"{label}: trial {k_last}")
        )
        paths.append(
            plot_control(
                result,
                k_last,
                out / f"{slug}_control_trial{k_last}.png",
                f"{label}: control input at trial {k_last}",
                torque_limits,
                torque_limits_label,
            )
        )
        paths.append(plot_settling(result, out / f"{slug}_settling.png", f"{label}: settling, measured and on S ≡ 0"))
        paths.append(plot_error_log(result, picks, out / f"{slug}_error_log.png", f"{label}: |e(t)|, log scale"))
    paths.append(plot_mae(results, out / "mae_vs_trial.png", mae_threshold, mae_threshold_label))
    return paths
