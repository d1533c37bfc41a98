"""PNG figures of a learning run, shaped like the paper's Figures 3–11 (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ..results import ILCResult  # noqa: E402

__all__ = ["plot_control", "plot_error_log", "plot_mae", "plot_settling", "plot_tracking", "write_figures"]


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


def plot_tracking(result: ILCResult, trials: Sequence[int], path: Path, title: str) -> Path:
    """Each joint against its reference, one row per trial (paper Figs. 3–7, 10)."""
    trials = [k for k in trials if 1 <= k <= len(result)]
    n = result.trials[0].q.shape[1]
    cols = min(n, 4)
    rows_per_trial = int(np.ceil(n / cols))
    fig, axes = plt.subplots(
        len(trials) * rows_per_trial,
        cols,
        figsize=(4.2 * cols, 2.3 * len(trials) * rows_per_trial),
        squeeze=False,
        sharex=True,
    )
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_mae(
    results: Mapping[str, ILCResult],
    path: Path,
    threshold: float | None = None,
    threshold_label: str | None = None,
) -> Path:
    """Mean |e| after Ts against trial, log scale, per joint and run (paper Figs. 8, 11).

    Runs are told apart by colour, line style and filled/hollow markers, and drawn a little
    apart along the trial axis, so that a run lying on another (Case 1 and Case 2 often do)
    stays visible; the title says when two runs coincide.
    """
    fig, ax = plt.subplots(figsize=(7, 4.2))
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
    """Applied torque at trial k (paper Fig. 9), with optional bounds ±limits[j] per joint (in the legend)."""
    trial = result.trials[k - 1]
    fig, ax = plt.subplots(figsize=(7, 4.2))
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_settling(result: ILCResult, path: Path, title: str) -> Path:
    """Measured settling time against that of the exact surface dynamics S ≡ 0 (same e(0), ė(0)), per trial, joint."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_error_log(result: ILCResult, trials: Sequence[int], path: Path, title: str) -> Path:
    """Worst joint's |e(t)| against t, log scale, one line per trial: convergence before Ts."""
    trials = [k for k in trials if 1 <= k <= len(result)]
    fig, ax = plt.subplots(figsize=(7, 4.2))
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
