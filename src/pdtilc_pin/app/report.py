"""Tables of per-trial metrics (console and Markdown) and the REPORT.md writer."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..laws import MODEL_USES, LearningLaw, PDTypeILC
from ..metrics import TrialMetrics
from ..results import ILCResult
from ..surface import DEFAULT_STEP_GAIN, PredefinedTimeSurface

__all__ = [
    "MODEL_USE_TEXT",
    "Claim",
    "bandwidth_text",
    "console_table",
    "definitions",
    "format_gain",
    "law_label",
    "markdown_table",
    "model_use_text",
    "settling_verdict",
    "write_report",
]

MODEL_USE_TEXT = dict(zip(MODEL_USES, ("none", "in the gains", "in the update", "feedforward"), strict=True))
"""How the compare and robustness tables write a law's ``model_use`` (one of :data:`MODEL_USES`)."""


def model_use_text(law: LearningLaw) -> str:
    """The law's use of the model as the tables write it: none, in the gains, in the update, feedforward."""
    return MODEL_USE_TEXT[law.model_use]


def feedback_bandwidth(law: LearningLaw) -> float | None:
    """The law's in-trial feedback bandwidth [rad/s], None without in-trial feedback."""
    value = law.feedback_bandwidth
    return None if value is None else float(value)


def bandwidth_text(value: float | None) -> str:
    """A bandwidth [rad/s] cell: 3 significant digits, "—" for no in-trial feedback."""
    return "—" if value is None else f"{value:.3g}"


def law_label(name: str, law: LearningLaw | None) -> str:
    """The law's row label: its registry name, "(paper's gains)" when it is the paper's law with Table 2's gains."""
    if isinstance(law, PDTypeILC) and law.n == 2:
        paper = PDTypeILC.paper()
        if np.array_equal(law.H1, paper.H1) and np.array_equal(law.H2, paper.H2):
            return f"{name} (paper's gains)"
    return name


@dataclass(frozen=True)
class Claim:
    """One claim of the paper beside what a run measured.

    Attributes:
        claim: the paper's words (short).
        criterion: how it was checked here.
        measured: what this run measured.
        met: True, False, or None when the run cannot decide it.

    """

    claim: str
    criterion: str
    measured: str
    met: bool | None

    @property
    def verdict(self) -> str:
        """'met', 'NOT met' or 'not checked'."""
        return {True: "met", False: "NOT met", None: "not checked"}[self.met]


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "never" if x > 0 else str(x)
    return f"{x:.2e}" if (abs(x) < 1e-2 or abs(x) >= 1e4) and x != 0 else f"{x:.3g}"


def _rows(result: ILCResult) -> tuple[list[str], list[list[str]]]:
    n = result.mae_after_ts.shape[1]
    head = ["trial"]
    head += [f"mean|e| after Ts j{j + 1} [rad]" for j in range(n)]
    head += ["max|e| after Ts [rad]", "settling [s] (on S ≡ 0)", "peak |u| after transient [N·m]", "max ρ"]
    head += ["peak |u| [N·m]", "max step |Δu| after transient [N·m]", "TV(u) after transient [N·m]"]
    rows = []
    for k, m in enumerate(result.metrics, start=1):
        settle = ", ".join(
            f"{s:.2f} ({b:.2f})" if math.isfinite(s) else f"never ({b:.2f})"
            for s, b in zip(m.settling_time, m.settling_bound)
        )
        rows.append(
            [str(k)]
            + [_fmt(x) for x in m.mae_after_ts]
            + [
                _fmt(max(m.max_error_after_ts)),
                settle,
                ", ".join(f"{x:.1f}" for x in m.peak_torque_after_transient),
                f"{m.rho_max:.4f}",
            ]
            + _torque_cells(m)
        )
    return head, rows


def _torque_cells(m: TrialMetrics) -> list[str]:
    """Cells: whole-trial peak |u| per joint (t = 0 in); largest step, total variation of u after the transient."""

    def worst(values: list[float]) -> str:
        return _fmt(max(values)) if values and not any(math.isnan(x) for x in values) else "n/a"

    return [
        ", ".join(f"{x:.1f}" for x in m.peak_torque),
        worst(m.max_torque_step_after_transient),
        worst(m.torque_variation_after_transient),
    ]


def _cell(text: str) -> str:
    """Escape a Markdown table cell (|e| would otherwise split the cell)."""
    return text.replace("|", "\\|")


def markdown_table(result: ILCResult) -> str:
    """Per-trial metrics as a Markdown table."""
    head, rows = _rows(result)
    lines = ["| " + " | ".join(_cell(h) for h in head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


CONSOLE_WIDTH = 100
"""Terminal tables fit this many columns whatever the number of joints (per-joint figures go to the files)."""


def plain_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """An aligned plain-text table (first column left-aligned, the others right-aligned)."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)] if rows else [len(h) for h in head]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    lines = [fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in rows]
    return "\n".join(line.rstrip() for line in lines)


def console_table(result: ILCResult) -> str:
    """Per-trial metrics as an aligned plain-text table of at most :data:`CONSOLE_WIDTH` columns.

    Across the joints it shows the worst (and, for mean |e| after Ts, the mean) value, so a 7-joint
    arm prints as narrow a table as the paper's 2-joint one; REPORT.md and metrics.json keep every
    joint, the largest torque step and TV(u).
    """
    head = [
        ("trial", ""),
        ("mean|e| ≥ Ts", "worst [rad]"),
        ("mean|e| ≥ Ts", "mean [rad]"),
        ("max|e| ≥ Ts", "[rad]"),
        ("settled [s]", "latest (S≡0)"),
        ("peak|u| late", "worst [N·m]"),
        ("max ρ", ""),
        ("peak|u|", "worst [N·m]"),
    ]
    rows = []
    for k, m in enumerate(result.metrics, start=1):
        settle = [math.inf if not math.isfinite(x) else x for x in m.settling_time]
        j = max(range(len(settle)), key=lambda i: settle[i])
        latest = (
            f"{m.settling_time[j]:.2f} ({m.settling_bound[j]:.2f})"
            if math.isfinite(m.settling_time[j])
            else f"never ({m.settling_bound[j]:.2f})"
        )
        rows.append(
            [
                str(k),
                _fmt(max(m.mae_after_ts)),
                _fmt(float(np.mean(m.mae_after_ts))),
                _fmt(max(m.max_error_after_ts)),
                latest,
                f"{max(m.peak_torque_after_transient):.1f}",
                f"{m.rho_max:.4f}",
                f"{max(m.peak_torque):.1f}",
            ]
        )
    widths = [max(len(h1), len(h2), *(len(r[i]) for r in rows)) for i, (h1, h2) in enumerate(head)]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    lines = [fmt.format(*(h[0] for h in head)), fmt.format(*(h[1] for h in head))]
    lines += [fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in rows]
    n = result.mae_after_ts.shape[1]
    lines.append(
        f"worst / mean over the {n} joints; late: after the first {result.metrics[0].transient_s:g} s; "
        "every joint in REPORT.md"
    )
    return "\n".join(line.rstrip() for line in lines)


def _eps_text(meta: dict) -> str:
    """ε as given, or the step-tied value (c·a·(1−λ)·dt/γ)^(1/λ) when the surface left it open."""
    eps = meta["surface"]["eps"]
    if eps is not None:
        return f"{eps:g} rad"
    tied = PredefinedTimeSurface(**meta["surface"]).at_step(float(meta["dt"])).eps
    return f"{tied:.3g} rad (tied to dt: (c·a·(1−λ)·dt/γ)^(1/λ), γ = {DEFAULT_STEP_GAIN:g})"


def _setup_lines(result: ILCResult) -> list[str]:
    meta = result.meta
    s = meta["surface"]
    law = meta.get("law") or {}
    lines = [
        f"- robot: `{meta['robot']}` ({len(meta['joint_names'])} joints: {', '.join(meta['joint_names'])})",
        f"- surface: Ts = {s['Ts']} s, λ = {s['lam']:.6g}, a = {s['a']}, b = {s['b']}, α = {s['alpha']}, "
        f"tΔ = {s['t_delta'] if s['t_delta'] is not None else 'never (exponential kept)'}, ε = {_eps_text(meta)}",
        f"- trials: {len(result)}, duration T = {meta['duration']} s, fixed-step RK4 at dt = {meta['dt']} s",
        f"- initial states: {'seed ' + str(meta['seed']) if meta.get('seed') is not None else 'explicit'}",
        f"- disturbance: {meta.get('disturbance') or 'none'}",
    ]
    if "H1" in law:
        lines.append(f"- gains: H1 = {format_gain(law['H1'])}, H2 = {format_gain(law['H2'])}")
    return lines


def format_gain(matrix: object, digits: int = 4) -> str:
    """A gain matrix to ``digits`` significant digits: ``diag(…)`` when it is diagonal."""
    arr = np.atleast_2d(np.asarray(matrix, dtype=float))
    if arr.shape[0] == arr.shape[1] and np.count_nonzero(arr - np.diag(np.diag(arr))) == 0:
        return "diag(" + ", ".join(f"{x:.{digits}g}" for x in np.diag(arr)) + ")"
    return "[" + ", ".join("[" + ", ".join(f"{x:.{digits}g}" for x in row) + "]" for row in arr) + "]"


def definitions(result: ILCResult) -> str:
    """What the columns and ρ mean, stated once per report (Markdown bullet list)."""
    m = result.metrics[0]
    return "\n".join(
        [
            "- **after Ts**: over the samples t ∈ [Ts, T], Ts the predefined time of the surface.",
            f"- **settling**: the first time after which |e| ≤ {m.settle_tol:g} rad for the rest of the trial "
            '("never" if the trial ends above it), per joint; in brackets the same figure for the exact '
            "surface dynamics S ≡ 0, ė = −φ(e) + S0·exp(−α·t), integrated from that trial's e(0), ė(0): what the "
            "trial would show on the surface. It is not Theorem 2's t_s(e(0)) < Ts, which drops the S0 term, "
            "and it can exceed Ts when |S0| is large.",
            f"- **after transient**: over t ∈ [{m.transient_s:g} s, T]; the first {m.transient_s:g} s are left out.",
            "- **ρ**: ρ((I − B·H2)⁻¹) with B = M⁻¹(q(t)), the inverse mass matrix along the trial "
            "(the input matrix of the plant q̈ = M⁻¹·(u + d − h)); Theorem 3 needs ρ < 1 at every sample.",
        ]
    )


def settling_verdict(result: ILCResult) -> str:
    """Measured settling against Ts: from trial 2 on (trial 1 has no learnt memory), or trial 1 if alone."""
    ts = result.surface.Ts
    first = 2 if len(result) >= 2 else 1
    settle = result.settling_time[first - 1 :]
    late = [
        (first + k, j + 1, float(settle[k, j]))
        for k in range(settle.shape[0])
        for j in range(settle.shape[1])
        if not settle[k, j] <= ts
    ]
    scope = f"trials {first}–{len(result)}" if len(result) > first else f"trial {first}"
    if not late:
        return f"**met**: in {scope} every joint settles before Ts = {ts:g} s (latest {float(np.max(settle)):.2f} s)."
    shown = ", ".join(f"trial {k} joint {j} {_fmt(x)}{' s' if math.isfinite(x) else ''}" for k, j, x in late[:5])
    more = f" and {len(late) - 5} more" if len(late) > 5 else ""
    return f"**NOT met**: in {scope}, {len(late)} trial-joints settle after Ts = {ts:g} s or never: {shown}{more}."


def write_report(
    path: Path,
    title: str,
    results: Mapping[str, ILCResult],
    *,
    claims: Sequence[Claim] = (),
    sections: Sequence[tuple[str, str]] = (),
    figures: Sequence[Path] = (),
) -> Path:
    """Write REPORT.md: setup, per-trial tables, claims, extra sections, figures."""
    lines = [f"# {title}", ""]
    first = next(iter(results.values()), None)
    if first is not None and len(first) > 0:
        lines += ["Definitions used in the tables below:", "", definitions(first), ""]
    for label, result in results.items():
        lines += [f"## {label}", "", *_setup_lines(result), "", markdown_table(result), ""]
        last = result.mae_after_ts[-1]
        lines += [
            f"Trial {len(result)}: mean |e| after Ts = " + ", ".join(_fmt(x) for x in last) + " rad; "
            f"max ρ over all trials = {np.max(result.rho_max):.4f} (Theorem 3 needs < 1).",
            "",
        ]
    if claims:
        lines += [
            "## The paper's claims against this run",
            "",
            "| claim | criterion | measured | verdict |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {_cell(c.claim)} | {_cell(c.criterion)} | {_cell(c.measured)} | **{c.verdict}** |" for c in claims
        ]
        lines.append("")
    for heading, body in sections:
        lines += [f"## {heading}", "", body.rstrip(), ""]
    if figures:
        lines += ["## Figures", ""]
        lines += [f"![{f.stem}]({f.name})" for f in figures]
        lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
