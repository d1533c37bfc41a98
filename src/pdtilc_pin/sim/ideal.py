"""The ideal mode in numpy: the reference implementation of one trial (fixed-step RK4, exact algebraic loop).

At every integrator stage, with e = q − q_d and w = S0·exp(−α·t)::

    S      = ė + φ(e) − w,      R = −q̈_d + φ'(e)·ė + α·w      (Ṡ = q̈ + R)
    u0     = law.feedback(u_k(t), signals)                      (the law's feedback, u = u0 + K·q̈)
    (M(q) − K)·q̈ = u0 + d − h(q, q̇)          (the algebraic loop, solved exactly)
    u      = u0 + K·q̈

For the paper's law u0 = u_k + H1·S + H2·R and K = H2. The controller uses only measured
q, q̇, q̈; M and h belong to the true plant. A diagonal K is folded into the
articulated-body algorithm as the armature −diag(K) (the same O(n) solve as the compiled
kernel). u_k is stored on the sample grid and interpolated linearly inside a step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..disturbance import check_state_disturbance
from ..laws import LearningLaw, Signals
from ..robot import Robot
from ..surface import PredefinedTimeSurface
from ..trial import SIGNALS, TimeGrid
from .errors import _divergence, _singular


@dataclass(frozen=True)
class _StageInputs:
    """Everything known before the trial, on the half-step grid (2N + 1 rows)."""

    t: np.ndarray
    qd: np.ndarray
    vd: np.ndarray
    ad: np.ndarray
    decay: np.ndarray
    u_memory: np.ndarray
    disturbance: np.ndarray | None
    s0: np.ndarray


def _run_python(
    robot: Robot,
    surface: PredefinedTimeSurface,
    law: LearningLaw,
    inputs: _StageInputs,
    x0: np.ndarray,
    grid: TimeGrid,
    state_disturbance: Callable[..., object] | None,
    bound: float,
    trial_index: int,
) -> dict[str, np.ndarray]:
    """The reference implementation: the same RK4 loop, stage by stage in numpy."""
    n, steps, dt = robot.nv, grid.steps, grid.dt
    half, qd, vd, ad, decay, u_half, d_half, s0 = (
        inputs.t,
        inputs.qd,
        inputs.vd,
        inputs.ad,
        inputs.decay,
        inputs.u_memory,
        inputs.disturbance,
        inputs.s0,
    )
    model, data = robot.model, robot.data
    K = np.asarray(law.acceleration_gain, dtype=float)
    # A diagonal K: (M − K)·q̈ = τ − h is ABA with armature −diag(K), as in the kernel.
    solve_model = None
    if not np.any(K - np.diag(np.diag(K))):
        solve_model = model.copy()
        solve_model.armature = -np.diag(K).copy()
        solve_data = solve_model.createData()
    alpha = surface.alpha

    def stage(q: np.ndarray, v: np.ndarray, j: int) -> tuple[np.ndarray, ...]:
        e = q - qd[j]
        ed = v - vd[j]
        phi, dphi = surface.phi_dphi(e)
        w = s0 * decay[j]
        s = ed + phi - w
        rest = -ad[j] + dphi * ed + alpha * w
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        h = pin.nonLinearEffects(model, data, q, v).copy()
        sig = Signals(half[j], q, v, qd[j], vd[j], ad[j], e, ed, s, rest, m, h)
        u0 = np.asarray(law.feedback(u_half[j], sig), dtype=float)
        if state_disturbance is not None:
            dist = check_state_disturbance(state_disturbance(half[j], q, v), n, state_disturbance)
        else:
            assert d_half is not None  # sampled up front for a time-only disturbance
            dist = d_half[j]
        if solve_model is not None:
            qdd = pin.aba(solve_model, solve_data, q, v, u0 + dist, pin.Convention.WORLD).copy()
        else:
            qdd = np.linalg.solve(m - K, u0 + dist - h)
        return qdd, u0 + K @ qdd, e, ed, s, rest + qdd, m

    names = SIGNALS
    out: dict[str, np.ndarray] = {name: np.zeros((steps + 1, n)) for name in names}
    mass = np.zeros((steps + 1, n, n))
    q, v = x0[:n].copy(), x0[n:].copy()

    def guarded(q: np.ndarray, v: np.ndarray, j: int) -> tuple[np.ndarray, ...]:
        try:
            return stage(q, v, j)
        except np.linalg.LinAlgError as err:
            raise _singular(trial_index, float(half[j]), f" ({err})") from err

    for i in range(steps + 1):
        j = 2 * i
        a1, u, e, ed, s, sd, mass[i] = guarded(q, v, j)
        for name, value in zip(names, (q, v, a1, u, e, ed, s, sd)):
            out[name][i] = value
        if i == steps:
            break
        v2 = v + 0.5 * dt * a1
        a2 = guarded(q + 0.5 * dt * v, v2, j + 1)[0]
        v3 = v + 0.5 * dt * a2
        a3 = guarded(q + 0.5 * dt * v2, v3, j + 1)[0]
        v4 = v + dt * a3
        a4 = guarded(q + dt * v3, v4, j + 2)[0]
        q = q + dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))) or max(np.abs(q).max(), np.abs(v).max()) > bound:
            raise _divergence(trial_index, (i + 1) * dt, q, v, bound)
    out["mass"] = mass
    return out
