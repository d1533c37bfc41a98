"""The errors a trial raises when it fails, shared by the numpy and the compiled engine.

The messages are built in one place, :mod:`pdtilc_pin.kernel` (which also holds the one map from
the compiled kernel's status codes to these errors, ``kernel.STATUS``), so that a failed trial
reads the same whichever engine ran it.
"""

from __future__ import annotations

import numpy as np

from .. import kernel
from ..exceptions import DivergenceError


def _singular(trial_index: int, t_fail: float, detail: str) -> DivergenceError:
    return kernel.singular_error(trial_index, t_fail, detail)


def _divergence(trial_index: int, t_fail: float, q: np.ndarray, v: np.ndarray, bound: float) -> DivergenceError:
    return kernel.divergence_error(trial_index, t_fail, q, v, bound)
