"""Summary of a sweep folder: a table per point and figures against the swept parameters.

Per run (one seed of one point), from its rows, with e_k = max over joints of the mean
|e| over [Ts, T] at trial k [rad] and the sweep's :class:`~pdtilc_pin.app.sweep.SuccessRule`:

- final error: e_K at the run's last trial K (runs that did not diverge);
- trials to tolerance: the first k with e_k < ``tolerance`` (none if never);
- peak torque: max |u| over the run's trials and joints [N·m]; the same after the transient
  (t ≥ ``transient_s`` of the metrics, 2 s by default);
- success: the run did not diverge and e_k < ``threshold`` for every trial k ≥ ``from_trial``
  (the last trial alone if the run has fewer trials).

Per point, over its seeds: the success rate (diverged runs count as failures), the median and
the worst final error, the median trials to tolerance over the runs that reached it, the median peak torque.
Written into the folder: ``SUMMARY.md``, ``summary.json`` (points and runs) and PNG figures —
lines against one axis, heatmaps for two, one line figure per axis (the others pooled) for more.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ..exceptions import SweepError  # noqa: E402
from .sweep import SuccessRule, read_manifest, success_rule  # noqa: E402
from .sweep_store import MANIFEST, read_table  # noqa: E402

__all__ = ["aggregate_points", "run_outcomes", "summary_markdown", "write_summary"]


def run_outcomes(folder: str | os.PathLike[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The manifest and one record per stored run: params, seed, status, final error, trials to tol, success."""
    manifest = read_manifest(Path(folder) / MANIFEST, require=("axes", "success"))
    rule = success_rule(manifest["success"])
    axes = list(manifest["axes"])
    table = read_table(folder)
    names = ["point", "run", "seed", "status", "trial", "diverged_trial", "mae_after_ts_max", "peak_torque_max",
             "peak_torque_after_transient_max", "transient_s", *axes]  # fmt: skip
    cols = table.select(names).to_pydict()
    by_run: dict[str, dict[str, Any]] = {}
    for i, key in enumerate(cols["run"]):
        rec = by_run.setdefault(
            key,
            {
                "point": cols["point"][i],
                "run": key,
                "seed": cols["seed"][i],
                "params": {a: cols[a][i] for a in axes},
                "status": cols["status"][i],
                "diverged_trial": cols["diverged_trial"][i],
                "errors": {},
                "peak_torque": None,
                "peak_torque_late": None,
            },
        )
        if cols["mae_after_ts_max"][i] is not None:
            rec["errors"][int(cols["trial"][i])] = float(cols["mae_after_ts_max"][i])
        if cols["peak_torque_max"][i] is not None:
            rec["peak_torque"] = max(rec["peak_torque"] or 0.0, float(cols["peak_torque_max"][i]))
        late = cols["peak_torque_after_transient_max"][i]
        if late is not None and math.isfinite(late):
            rec["peak_torque_late"] = max(rec["peak_torque_late"] or 0.0, float(late))
            manifest.setdefault("transient_s", cols["transient_s"][i])
    records = [_judge(rec, rule) for rec in by_run.values()]
    records.sort(key=lambda r: (r["point"], r["seed"]))
    return manifest, records


def _judge(rec: dict[str, Any], rule: SuccessRule) -> dict[str, Any]:
    errors: dict[int, float] = rec.pop("errors")
    diverged_at = rec.pop("diverged_trial")
    trials = sorted(errors)
    ok = rec["status"] == "ok" and bool(trials)
    last = trials[-1] if trials else None
    judged = [k for k in trials if k >= rule.from_trial] or ([last] if ok and last is not None else [])
    reached = [k for k in trials if errors[k] < rule.tolerance]
    below = sum(errors[k] < rule.threshold for k in judged)
    rec["final_error"] = errors[last] if ok and last is not None else None
    rec["trials_to_tol"] = reached[0] if reached else None
    rec["success"] = bool(ok and below == len(judged))
    # Initial states judged (one per trial from from_trial on; a diverging trial counts, as a failure).
    rec["judged_trials"] = len(judged) + int(diverged_at is not None and diverged_at >= rule.from_trial)
    rec["judged_below"] = int(below)
    return rec


def aggregate_points(records: Sequence[Mapping[str, Any]], axes: Sequence[str]) -> list[dict[str, Any]]:
    """Per point (in the order of first appearance): runs, statuses, success rate, final error, trials to tol."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for rec in records:
        groups.setdefault(rec["point"], []).append(rec)
    points = []
    for point, recs in groups.items():
        finals = [r["final_error"] for r in recs if r["final_error"] is not None]
        reached = [r["trials_to_tol"] for r in recs if r["trials_to_tol"] is not None]
        torques = [r["peak_torque"] for r in recs if r["peak_torque"] is not None]
        late = [r["peak_torque_late"] for r in recs if r["peak_torque_late"] is not None]
        successes = sum(bool(r["success"]) for r in recs)
        points.append(
            {
                "point": point,
                "params": {a: recs[0]["params"][a] for a in axes},
                "runs": len(recs),
                "ok": sum(r["status"] == "ok" for r in recs),
                "diverged": sum(r["status"] == "diverged" for r in recs),
                "error": sum(r["status"] == "error" for r in recs),
                "successes": successes,
                "success_rate": successes / len(recs),
                "final_error_median": float(np.median(finals)) if finals else None,
                "final_error_max": float(np.max(finals)) if finals else None,
                "trials_to_tol_median": float(np.median(reached)) if reached else None,
                "reached_tol": len(reached),
                "judged_trials": sum(r["judged_trials"] for r in recs),
                "judged_below": sum(r["judged_below"] for r in recs),
                "peak_torque_median": float(np.median(torques)) if torques else None,
                "peak_torque_late_median": float(np.median(late)) if late else None,
            }
        )
    return _sorted(points, axes)


def _sorted(points: list[dict[str, Any]], axes: Sequence[str]) -> list[dict[str, Any]]:
    def key(p: Mapping[str, Any]) -> tuple[Any, ...]:
        return tuple((0, v, "") if isinstance(v, (int, float)) else (1, 0, str(v)) for v in p["params"].values())

    return sorted(points, key=key) if axes else points


def _cell(value: Any) -> str:
    """A parameter value as a Markdown cell (numbers with %g, '|' escaped)."""
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return text.replace("|", "\\|")


def _sci(x: float | None) -> str:
    return "–" if x is None else f"{x:.2e}"


def summary_markdown(points: Sequence[Mapping[str, Any]], axes: Sequence[str], rule: SuccessRule) -> str:
    """The per-point table (Markdown)."""
    head = [
        *[f"`{a}`" for a in axes],
        "runs",
        "success",
        f"trials ≥ {rule.from_trial} below {rule.threshold:g} rad",
        "diverged",
        "median final error [rad]",
        "worst final error [rad]",
        f"median trials to {rule.tolerance:g} rad (runs reaching it)",
        "median peak torque [N·m]",
        "… after the transient [N·m]",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in points:
        cells = [_cell(p["params"][a]) for a in axes]
        ttt = p["trials_to_tol_median"]
        cells += [
            str(p["runs"]),
            f"{100 * p['success_rate']:.1f} % ({p['successes']}/{p['runs']})",
            f"{100 * p['judged_below'] / max(1, p['judged_trials']):.1f} % ({p['judged_below']}/{p['judged_trials']})",
            str(p["diverged"]),
            _sci(p["final_error_median"]),
            _sci(p["final_error_max"]),
            ("–" if ttt is None else f"{ttt:g}") + f" ({p['reached_tol']}/{p['runs']})",
            "–" if p["peak_torque_median"] is None else f"{p['peak_torque_median']:.3g}",
            "–" if p["peak_torque_late_median"] is None else f"{p['peak_torque_late_median']:.3g}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def success_sentence(rule: SuccessRule) -> str:
    """The definition of success, in words."""
    return (
        f"A run succeeds if it does not diverge and, on every trial from trial {rule.from_trial} on, "
        f"the mean |e| over [Ts, T] of every joint is below {rule.threshold:g} rad. Each trial starts from its "
        f"own initial state, so the trials from trial {rule.from_trial} on are also counted one by one (a "
        "diverging trial counts as above)."
    )


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "_", name).strip("_")


def _positions(values: Sequence[Any]) -> tuple[np.ndarray, list[str] | None]:
    """Positions on the x axis: the values if numeric, else 0..n-1 with the values as labels."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=float), None
    return np.arange(len(values), dtype=float), [str(v) for v in values]


def _nan(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _pooled(stat: Any, group: Sequence[Mapping[str, Any]], key: str) -> float:
    """A statistic over the points of a group that have the value (NaN if none has it)."""
    values = [p[key] for p in group if p[key] is not None]
    return float(stat(values)) if values else math.nan


def _line_figure(points: Sequence[Mapping[str, Any]], axis: str, path: Path, note: str = "") -> Path:
    values = list(dict.fromkeys(p["params"][axis] for p in points))
    x, labels = _positions(values)
    order = np.argsort(x) if labels is None else np.arange(len(x))
    groups = [[p for p in points if p["params"][axis] == v] for v in values]
    med = np.array([_pooled(np.median, g, "final_error_median") for g in groups])
    worst = np.array([_pooled(np.max, g, "final_error_max") for g in groups])
    ttt = np.array([_pooled(np.median, g, "trials_to_tol_median") for g in groups])
    rate = np.array([100 * sum(p["successes"] for p in g) / max(1, sum(p["runs"] for p in g)) for g in groups])
    fig, axs = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    axs[0].semilogy(x[order], med[order], "o-", label="median")
    axs[0].semilogy(x[order], worst[order], "v--", label="worst")
    axs[0].set_ylabel("final mean |e| after Ts [rad]")
    axs[0].legend()
    axs[1].plot(x[order], ttt[order], "o-")
    axs[1].set_ylabel("median trials to tolerance")
    axs[1].yaxis.set_major_locator(MaxNLocator(integer=True))
    axs[2].plot(x[order], rate[order], "o-")
    axs[2].set_ylim(-5, 105)
    axs[2].set_ylabel("success rate [%]")
    for ax in axs:
        ax.set_xlabel(axis)
        ax.grid(True, alpha=0.3)
        if labels is not None:
            ax.set_xticks(x, labels, rotation=30, ha="right")
    fig.suptitle(f"sweep over {axis}{note}")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _heatmaps(points: Sequence[Mapping[str, Any]], axes: Sequence[str], path: Path) -> Path:
    a, b = axes
    va = list(dict.fromkeys(p["params"][a] for p in points))
    vb = list(dict.fromkeys(p["params"][b] for p in points))
    grids = {name: np.full((len(vb), len(va)), np.nan) for name in ("err", "rate", "ttt")}
    for p in points:
        i, j = vb.index(p["params"][b]), va.index(p["params"][a])
        err = _nan(p["final_error_median"])
        grids["err"][i, j] = np.log10(err) if err > 0 else np.nan
        grids["rate"][i, j] = 100 * p["success_rate"]
        grids["ttt"][i, j] = _nan(p["trials_to_tol_median"])
    titles = {
        "err": "log10 median final error [rad]",
        "rate": "success rate [%]",
        "ttt": "median trials to tolerance",
    }
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.2), constrained_layout=True)
    for ax, (name, grid) in zip(axs, grids.items()):
        image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        fig.colorbar(image, ax=ax)
        for (i, j), value in np.ndenumerate(grid):
            text = "–" if math.isnan(value) else f"{value:.3g}"
            ax.text(j, i, text, ha="center", va="center", color="white", fontsize=8)
        ax.set_title(titles[name])
        ax.set_xticks(range(len(va)), [_cell(v) for v in va], rotation=30, ha="right")
        ax.set_yticks(range(len(vb)), [_cell(v) for v in vb])
        ax.set_xlabel(a)
        ax.set_ylabel(b)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _histogram(records: Sequence[Mapping[str, Any]], path: Path) -> Path:
    finals = [r["final_error"] for r in records if r["final_error"]]
    fig, ax = plt.subplots(figsize=(6, 3.8), constrained_layout=True)
    if finals:
        ax.hist(np.log10(finals), bins=30)
    ax.set_xlabel("log10 final mean |e| after Ts [rad]")
    ax.set_ylabel("runs")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figures(points: Sequence[Mapping[str, Any]], records: Sequence[Mapping[str, Any]],
                  axes: Sequence[str], folder: Path) -> list[Path]:  # fmt: skip
    """Lines for one axis, heatmaps for two (a full grid), pooled lines per axis otherwise."""
    if not axes:
        return [_histogram(records, folder / "sweep_final_error_hist.png")]
    if len(axes) == 1:
        return [_line_figure(points, axes[0], folder / f"sweep_{_safe(axes[0])}.png")]
    full = len(points) == len({p["params"][axes[0]] for p in points}) * len({p["params"][axes[1]] for p in points})
    if len(axes) == 2 and full:
        return [_heatmaps(points, axes, folder / "sweep_heatmap.png")]
    return [_line_figure(points, a, folder / f"sweep_{_safe(a)}.png", note=" (other axes pooled)") for a in axes]


def write_summary(folder: str | os.PathLike[str]) -> tuple[str, list[Path]]:
    """Write SUMMARY.md, summary.json and the figures into the sweep folder; return the table and files.

    The folder is checked and locked before anything is read, and the summary is published whole
    (:meth:`~pdtilc_pin.app.rundir.RunFolder.publish`): a failed write leaves the previous summary.
    """
    from .rundir import RunFolder

    folder = Path(folder)
    if not (folder / MANIFEST).is_file():
        raise SweepError(f"{str(folder)!r} is not a sweep folder (no {MANIFEST}); give the --out folder of a sweep")
    with RunFolder(folder, "pdtilc sweep --summary", kind="sweep") as held:
        manifest, records = run_outcomes(folder)
        rule = SuccessRule(**manifest["success"])
        axes = list(manifest["axes"])
        points = aggregate_points(records, axes)
        table = summary_markdown(points, axes, rule)

        def write(staging: Path) -> None:
            figures = write_figures(points, records, axes, staging)
            missing = manifest["runs"] - len(records)
            text = "\n".join(
                [
                    "# Sweep summary",
                    "",
                    f"{len(records)} of {manifest['runs']} runs stored ({manifest['points']} points × "
                    f"{manifest['seeds']} seeds){f'; {missing} not run yet' if missing else ''}. "
                    f"{success_sentence(rule)} Final error: max over joints of the mean |e| after Ts at the last "
                    "trial, over the runs that did not diverge. Peak torque: max |u| over the run's trials and "
                    f"joints, median over its seeds; after the transient: over t ≥ {manifest.get('transient_s')} s.",
                    "",
                    table,
                    "",
                    *[f"![{p.stem}]({p.name})" for p in figures],
                    "",
                ]
            )
            (staging / "SUMMARY.md").write_text(text, encoding="utf-8")
            doc = {
                "success": manifest["success"],
                "transient_s": manifest.get("transient_s"),
                "axes": axes,
                "points": points,
                "runs": records,
            }
            (staging / "summary.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")

        kept = f"the runs in {folder / 'points'} are intact"
        written = held.publish(write, results=[], kept=kept)
    first = [folder / "SUMMARY.md", folder / "summary.json"]
    return table, [*first, *(p for p in written if p not in first)]
