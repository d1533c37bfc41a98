"""The errors a trial raises when it fails, shared by the numpy and the compiled engine.

The compiled kernel reports how a trial ended as a status code; :data:`KERNEL_STATUS` says what
each means and :func:`status_error` turns it into the error (the one status → error map).
"""

from __future__ import annotations

from collections.abc import Callable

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


KERNEL_STATUS = {
    0: "finished",
    1: "diverged (the state left the bound or turned non-finite)",
    2: "M(q) − K singular (the algebraic loop of the ideal mode)",
    3: "the controller's torque turned non-finite (digital mode)",
}
"""The compiled kernel's status codes (trial_kernel.cpp) and what each means."""


def status_error(
    status: int, trial_index: int, t_fail: float, diverged: Callable[[], DivergenceError]
) -> DivergenceError:
    """The error of a kernel status other than 0; ``diverged`` builds the mode's own divergence message."""
    if status == 1:
        return diverged()
    if status == 2:
        return _singular(trial_index, t_fail, "")
    if status == 3:
        return DivergenceError(
            f"trial {trial_index}: the controller's torque turned non-finite at t = {t_fail:.6g} s",
            trial=trial_index,
            time=float(t_fail),
        )
    return DivergenceError(
        f"trial {trial_index}: compiled kernel failed with status {status}", trial=trial_index, time=0.0
    )
