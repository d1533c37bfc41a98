"""The errors a trial raises when it fails, shared by the numpy and the compiled engine."""

from __future__ import annotations

import numpy as np

from ..exceptions import DivergenceError


def _singular(trial_index: int, t_fail: float, detail: str) -> DivergenceError:
    return DivergenceError(
        f"trial {trial_index}: M(q) − K is singular (K the law's acceleration gain) at t = {t_fail:.6g} s{detail}",
        trial=trial_index,
        time=float(t_fail),
    )


def _divergence(trial_index: int, t_fail: float, q: np.ndarray, v: np.ndarray, bound: float) -> DivergenceError:
    return DivergenceError(
        f"trial {trial_index} diverged at t = {t_fail:.6g} s: max |q| = {np.abs(q).max():.3g} rad, "
        f"max |q̇| = {np.abs(v).max():.3g} rad/s (bound {bound:g}; non-finite counts too)",
        trial=trial_index,
        time=float(t_fail),
    )
