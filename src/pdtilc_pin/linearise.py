"""The sampled closed loop of a finished trial, linearised: x_{i+1} ≈ A_i·x_i + B_i·u_i (+ B'_i·u_{i+1}).

A model-based learning law (:mod:`pdtilc_pin.laws.model_based`) needs how a change δu of the
memory changes the next trial. Along trial k (states x_i = (q_i, q̇_i) at the samples t_i = i·h,
memory u_i) the controller's model moves, at every RK4 stage, by::

    τ(t)  = u(t) + Gp·(q − q_d(t)) + Gd·(q̇ − q̇_d(t)) (+ d(t))        (memory + the law's PD feedback)
    q̈     = ABA(q, q̇, τ) = M(q)⁻¹·(τ − h(q, q̇))
    f(x)  = (q̇, q̈),   ∂f/∂x = [[0, I], [∂q̈/∂q + M⁻¹·Gp, ∂q̈/∂q̇ + M⁻¹·Gd]],   ∂f/∂u = [[0], [M⁻¹]]

with ∂q̈/∂q, ∂q̈/∂q̇ and M⁻¹ from ``pinocchio.computeABADerivatives`` (its M⁻¹ is mirrored from the
upper triangle). The step is the one the trial was simulated with:

- **ideal** (:func:`linearise_ideal`): one RK4 step of h = dt, the memory interpolated linearly
  (u_i at the first stage, (u_i + u_{i+1})/2 at the two middle ones, u_{i+1} at the last), so
  δx_{i+1} = A_i·δx_i + B_i·δu_i + B'_i·δu_{i+1};
- **digital** (:func:`linearise_digital`): the torque τ_i = u_i + Gp·e_i + Gd·ė_i held over the period
  Tc (ZOH, the feedback on the sampled state), the plant's ``substeps`` RK4 steps of Tc/substeps, so
  δx_{i+1} = A_i·δx_i + B_i·δu_i (B' = 0).

Through one RK4 step with stage slopes k_1..k_4 at the stage states x_1 = x, x_2 = x + h/2·k_1,
x_3 = x + h/2·k_2, x_4 = x + h·k_3 the chain rule gives, with F_j = ∂f/∂x and E_j = ∂f/∂u at stage j::

    δk_1 = F_1·δx + E_1·δu_1,   δk_2 = F_2·(δx + h/2·δk_1) + E_2·δu_2,
    δk_3 = F_3·(δx + h/2·δk_2) + E_3·δu_3,   δk_4 = F_4·(δx + h·δk_3) + E_4·δu_4,
    δx⁺  = δx + h/6·(δk_1 + 2·δk_2 + 2·δk_3 + δk_4)

(δu_j the stage's input). Cost: 4 (ideal) or 4·substeps (digital) ∂ABA per sample, memory
O(N·n²). The stage states are replayed from the trial's recorded samples, with the disturbance the
caller gives (a law does not know d(t): zero). ``tests/test_model_based.py`` checks A, B against
central differences of the simulated step to 1e-6 relative.

Two implementations of the same algebra: the compiled kernel's (``_kernel/linearise.cpp``, through
:func:`pdtilc_pin.kernel.linearise_digital` / :func:`~pdtilc_pin.kernel.linearise_ideal`), used by default
(``engine = "auto"``; the kernel module registers itself with :func:`set_compiled_backend`, since it sits
above this module in the layers), and this module's numpy reference (``engine = "python"``, or when the kernel is
missing); the test checks that they agree to 1e-10. :class:`LiftedSystem`'s forward and adjoint passes
run in the kernel as well when it is there (:func:`pdtilc_pin.kernel.lifted_pass`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from .exceptions import LinearisationError, ParameterError, PdtilcError
from .robot import Robot

__all__ = [
    "LINEARISE_ENGINES",
    "LiftedSystem",
    "Linearisation",
    "LinearisationError",
    "linearise_digital",
    "linearise_ideal",
    "set_compiled_backend",
]

LINEARISE_ENGINES = ("auto", "compiled", "python")
"""``auto``: the compiled kernel when it is there, else numpy; ``compiled``: the kernel or an error;
``python``: the numpy reference."""


@dataclass(frozen=True, eq=False)
class Linearisation:
    """δx_{i+1} = A[i]·δx_i + B[i]·δu_i + B1[i]·δu_{i+1}, i = 0..N−1 (x = (q, q̇), 2n; u: n).

    Attributes:
        A: (N, 2n, 2n); B: (N, 2n, n); B1: (N, 2n, n) in ideal mode (the interpolated memory), None in
        digital mode (ZOH); step: h [s].

    """

    A: np.ndarray
    B: np.ndarray
    B1: np.ndarray | None
    step: float

    @property
    def steps(self) -> int:
        """N, the number of steps (samples − 1)."""
        return int(self.A.shape[0])

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.B.shape[2])


class _Stage:
    """f(x) and its Jacobians at one RK4 stage of the controller's model with PD feedback, for a batch of states."""

    def __init__(self, robot: Robot, Gp: np.ndarray, Gd: np.ndarray) -> None:
        self.model, self.data = robot.model, robot.model.createData()
        self.Gp, self.Gd, self.n = Gp, Gd, robot.nv

    def __call__(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q̈ (B×n), F = ∂f/∂x (B×2n×2n), M⁻¹ (B×n×n)) at the rows (q, q̇) under the total torques τ."""
        n, rows = self.n, len(q)
        acc = np.empty((rows, n))
        daq = np.empty((rows, n, n))
        dav = np.empty((rows, n, n))
        minv = np.empty((rows, n, n))
        model, data = self.model, self.data
        for r in range(rows):
            a_q, a_v, m_inv = pin.computeABADerivatives(model, data, q[r], v[r], tau[r])
            daq[r], dav[r], minv[r], acc[r] = a_q, a_v, m_inv, data.ddq
        upper = np.triu(np.ones((n, n), dtype=bool))
        minv = np.where(upper, minv, np.swapaxes(minv, 1, 2))  # mirror the upper triangle
        F = np.zeros((rows, 2 * n, 2 * n))
        F[:, :n, n:] = np.eye(n)
        F[:, n:, :n] = daq + minv @ self.Gp
        F[:, n:, n:] = dav + minv @ self.Gd
        return acc, F, minv


def _rk4_jacobians(
    stage: _Stage,
    q: np.ndarray,
    v: np.ndarray,
    h: float,
    torque: Callable[[int, np.ndarray, np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
    """One RK4 step of every row: (q⁺, v⁺, Φ = ∂x⁺/∂x, [∂x⁺/∂u at each stage]); ``torque(j, q, q̇)``: stage j's τ.

    The rows are independent (each step starts from a recorded sample), so the algebra is batched.
    """
    n, rows = stage.n, len(q)
    a1, F1, m1 = stage(q, v, torque(0, q, v))
    q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
    a2, F2, m2 = stage(q2, v2, torque(1, q2, v2))
    q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
    a3, F3, m3 = stage(q3, v3, torque(2, q3, v3))
    q4, v4 = q + h * v3, v + h * a3
    a4, F4, m4 = stage(q4, v4, torque(3, q4, v4))
    qn = q + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    vn = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    eye = np.eye(2 * n)
    # Sensitivities of the slopes to δx, and to a stage input δu_j (E_j = [0; M⁻¹_j]).
    K1 = F1
    K2 = F2 @ (eye + 0.5 * h * K1)
    K3 = F3 @ (eye + 0.5 * h * K2)
    K4 = F4 @ (eye + h * K3)
    phi = eye + h / 6.0 * (K1 + 2.0 * K2 + 2.0 * K3 + K4)
    zeros = np.zeros((rows, n, n))
    E = [np.concatenate([zeros, m], axis=1) for m in (m1, m2, m3, m4)]
    # δu at stage j enters k_j, and reaches the later slopes through x_{j+1} = x + c·h·k_j.
    c2 = 0.5 * h * F2
    c3 = 0.5 * h * F3
    c4 = h * F4
    d2_1 = c2 @ E[0]
    d3_1 = c3 @ d2_1
    g1 = h / 6.0 * (E[0] + 2.0 * d2_1 + 2.0 * d3_1 + c4 @ d3_1)
    d3_2 = c3 @ E[1]
    g2 = h / 6.0 * (2.0 * E[1] + 2.0 * d3_2 + c4 @ d3_2)
    g3 = h / 6.0 * (2.0 * E[2] + c4 @ E[2])
    g4 = h / 6.0 * E[3]
    return qn, vn, phi, [g1, g2, g3, g4]


_BACKEND: list[Any] = []
"""The compiled backend: :mod:`pdtilc_pin.kernel` registers itself here when it is imported (it sits above
this module in the layers, so this module never imports it); empty: numpy only."""


def set_compiled_backend(backend: Any) -> None:
    """Use ``backend`` (:mod:`pdtilc_pin.kernel`) for ``engine = "auto"`` / ``"compiled"``.

    It provides ``lineariser``, ``linearise_digital``, ``linearise_ideal``, ``lifted_pass`` and ``kernel_status``.
    """
    _BACKEND[:] = [backend]


def _kernel() -> Any | None:
    return _BACKEND[0] if _BACKEND else None


def _compiled(robot: Robot, engine: str) -> Any | None:
    """(the backend, its Lineariser for ``robot``) for ``engine``, or None: run numpy."""
    if engine not in LINEARISE_ENGINES:
        raise ParameterError(f"linearisation engine must be one of {LINEARISE_ENGINES}, got {engine!r}")
    backend = _kernel()
    if engine == "python":
        return None
    lib = None if backend is None else backend.lineariser(robot.model)
    if lib is None and engine == "compiled":
        why = "the compiled kernel is not imported" if backend is None else backend.kernel_status()
        raise ParameterError(f"engine='compiled' cannot linearise: {why} (or the kernel is older)")
    return None if lib is None else (backend, lib)


def _raise_bad(i: int) -> None:
    if i >= 0:
        raise LinearisationError(
            f"the linearisation turned non-finite at sample {i} (step {i} → {i + 1}); the trial's states or "
            "torques there are not finite or M(q) is singular",
            sample=i,
        )


def _check(*arrays: np.ndarray) -> None:
    bad = np.zeros(len(arrays[0]), dtype=bool)
    for arr in arrays:
        bad |= ~np.all(np.isfinite(arr.reshape(len(arr), -1)), axis=1)
    if np.any(bad):
        _raise_bad(int(np.argmax(bad)))


def _pd(Gp: np.ndarray, Gd: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    Gp, Gd = np.asarray(Gp, dtype=float), np.asarray(Gd, dtype=float)
    if Gp.shape != (n, n) or Gd.shape != (n, n):
        raise PdtilcError(f"feedback gains must be {n}×{n}, got {Gp.shape} and {Gd.shape}")
    return Gp, Gd


def linearise_ideal(
    robot: Robot,
    q: np.ndarray,
    v: np.ndarray,
    memory: np.ndarray,
    qd_half: np.ndarray,
    vd_half: np.ndarray,
    Gp: np.ndarray,
    Gd: np.ndarray,
    dt: float,
    disturbance_half: np.ndarray | None = None,
    *,
    engine: str = "auto",
) -> Linearisation:
    """The ideal mode's step (RK4 at ``dt``, memory interpolated) along samples q, v (N+1 × n).

    ``qd_half``, ``vd_half``: the reference on the half-step grid (2N + 1 rows); ``memory``: u_i
    (N+1 × n) [N·m]; feedback τ = u + Gp·(q − q_d) + Gd·(q̇ − q̇_d) (+ d on the half grid);
    ``engine``: :data:`LINEARISE_ENGINES`.

    Raises:
        LinearisationError: A_i or B_i turned non-finite (naming the sample).

    """
    n, N = robot.nv, len(q) - 1
    Gp, Gd = _pd(Gp, Gd, n)
    compiled = _compiled(robot, engine)
    if compiled is not None:
        backend, lib = compiled
        A, B, B1, bad = backend.linearise_ideal(lib, q, v, memory, qd_half, vd_half, Gp, Gd, dt, disturbance_half)
        _raise_bad(bad)
        return Linearisation(A, B, B1, float(dt))
    stage = _Stage(robot, Gp, Gd)
    d = np.zeros((2 * N + 1, n)) if disturbance_half is None else np.asarray(disturbance_half, dtype=float)
    memory = np.asarray(memory, dtype=float)
    mid = 0.5 * (memory[:-1] + memory[1:])
    inputs = (memory[:-1], mid, mid, memory[1:])
    rows = (slice(0, 2 * N, 2), slice(1, 2 * N, 2), slice(1, 2 * N, 2), slice(2, 2 * N + 1, 2))

    def fb(js: int, qs: np.ndarray, vs: np.ndarray) -> np.ndarray:
        r = rows[js]
        return inputs[js] + (qs - qd_half[r]) @ Gp.T + (vs - vd_half[r]) @ Gd.T + d[r]

    _, _, A, g = _rk4_jacobians(stage, np.asarray(q, dtype=float)[:-1], np.asarray(v, dtype=float)[:-1], dt, fb)
    B = g[0] + 0.5 * (g[1] + g[2])
    B1 = g[3] + 0.5 * (g[1] + g[2])
    _check(A, B, B1)
    return Linearisation(A, B, B1, float(dt))


def linearise_digital(
    robot: Robot,
    q: np.ndarray,
    v: np.ndarray,
    torque: np.ndarray,
    Gp: np.ndarray,
    Gd: np.ndarray,
    period: float,
    substeps: int,
    disturbance_stages: np.ndarray | None = None,
    *,
    saturated: np.ndarray | None = None,
    engine: str = "auto",
) -> Linearisation:
    """The digital mode's period (ZOH τ_i, ``substeps`` RK4 steps) along the sampled q, v (N+1 × n).

    ``torque``: the held τ_i [N·m] (the trial's applied u); the feedback on the sampled state enters A
    as B·[Gp, Gd]. ``disturbance_stages``: d at the plant's stage times (2·N·substeps + 1 rows), or None;
    ``saturated``: (N+1 × n) bool, True where the command was clipped to the torque limit: there
    δτ_ij = 0, so B_i's column j and its feedback path B_i[:, j]·[Gp, Gd]_j leave (as the trial ran);
    ``engine``: :data:`LINEARISE_ENGINES`. ``Gp`` may also be per sample, (N+1) × n × n (a feedback on
    the surface S = ė + φ(e) − w: Gp_i = −K_s·diag(φ'(e_i))), then A_i = Φ_i + B_i·[Gp_i, Gd].

    Raises:
        LinearisationError: A_i or B_i turned non-finite (naming the sample).

    """
    n, N = robot.nv, len(q) - 1
    per_sample = np.ndim(Gp) == 3
    if per_sample:
        rows_p = np.asarray(Gp, dtype=float)
        if rows_p.shape != (N + 1, n, n):
            raise PdtilcError(f"per-sample Gp must be {(N + 1, n, n)}, got {rows_p.shape}")
        Gp = np.zeros((n, n))
    Gp, Gd = _pd(Gp, Gd, n)
    compiled = _compiled(robot, engine)
    if compiled is not None:
        backend, lib = compiled
        A, B, bad = backend.linearise_digital(lib, q, v, torque, Gp, Gd, period, substeps, disturbance_stages)
        _raise_bad(bad)
        lin = Linearisation(A, B, None, float(period))
    else:
        lin = _digital_numpy(robot, q, v, torque, Gp, Gd, period, substeps, disturbance_stages)
    G = np.broadcast_to(np.concatenate([Gp, Gd], axis=1), (N, n, 2 * n)).copy()
    if per_sample:
        G[:, :, :n] = rows_p[:-1]
        A = lin.A.copy()
        A[:, :, :n] += lin.B @ rows_p[:-1]
        lin = Linearisation(A, lin.B, None, lin.step)
        _check(lin.A)
    return _clip(lin, saturated, G)


def _clip(lin: Linearisation, saturated: np.ndarray | None, G: np.ndarray) -> Linearisation:
    """Remove the saturated inputs: A_i −= B_i[:, j]·G_i[j] and B_i[:, j] = 0 where ``saturated[i, j]``.

    ``G``: the feedback [Gp_i, Gd] per step (N × n × 2n).
    """
    if saturated is None:
        return lin
    mask = np.asarray(saturated, dtype=bool)[: lin.steps]
    if not np.any(mask):
        return lin
    A, B = lin.A.copy(), lin.B.copy()
    rows = np.flatnonzero(mask.any(axis=1))
    Bs = B[rows] * mask[rows][:, None, :]  # the columns that leave
    A[rows] -= Bs @ G[rows]
    B[rows] -= Bs
    return Linearisation(A, B, None, lin.step)


def _digital_numpy(
    robot: Robot,
    q: np.ndarray,
    v: np.ndarray,
    torque: np.ndarray,
    Gp: np.ndarray,
    Gd: np.ndarray,
    period: float,
    substeps: int,
    disturbance_stages: np.ndarray | None,
) -> Linearisation:
    """The numpy reference of :func:`linearise_digital` (without saturation)."""
    n, N = robot.nv, len(q) - 1
    stage = _Stage(robot, Gp * 0.0, Gd * 0.0)  # inside the period τ is held: no feedback at the stages
    sub, h = int(substeps), period / substeps
    d = np.zeros((2 * N * sub + 1, n)) if disturbance_stages is None else np.asarray(disturbance_stages, dtype=float)
    held = np.asarray(torque, dtype=float)[:-1]
    qs, vs = np.asarray(q, dtype=float)[:-1], np.asarray(v, dtype=float)[:-1]
    phi = np.broadcast_to(np.eye(2 * n), (N, 2 * n, 2 * n))
    gam = np.zeros((N, 2 * n, n))
    base = 2 * sub * np.arange(N)
    for s in range(sub):
        taus = tuple(held + d[base + 2 * s + o] for o in (0, 1, 1, 2))

        def stage_torque(js: int, _q: np.ndarray, _v: np.ndarray, taus: tuple = taus) -> np.ndarray:
            return taus[js]

        qs, vs, p, g = _rk4_jacobians(stage, qs, vs, h, stage_torque)
        phi = p @ phi
        gam = p @ gam + (g[0] + g[1] + g[2] + g[3])
    A = phi + gam @ np.hstack([Gp, Gd])
    _check(A, gam)
    return Linearisation(A, gam, None, float(period))


@dataclass(frozen=True, eq=False)
class LiftedSystem:
    """The lifted map δy = G·δu of a :class:`Linearisation`, applied matrix-free (never formed).

    A strictly causal LTV system in standard form, steps j = 0..J−1::

        ξ_{j+1} = Ã_j·ξ_j + B̃_j·w_j,   ξ_0 = 0,   y_{s(j)} = C·ξ_j (j = 1..J),   C = [I_p 0]

    - digital (ZOH): ξ_j = δx_j, w_j = δu_j (j < N; u_N acts on nothing), s(j) = j, J = N;
    - ideal (memory interpolated): ξ_j = (δx_{j−1}, δu_{j−1}) (3n), w_j = δu_j (j ≤ N), s(j) = j − 1,
      J = N + 1, Ã_0 = [[I, 0], [0, 0]], B̃_0 = [0; I], Ã_j = [[A_{j−1}, B_{j−1}], [0, 0]],
      B̃_j = [B'_{j−1}; I].

    y = δq (``outputs = n``) or (δq, δq̇) (``outputs = 2n``) at the samples 0..N (rows), u on the samples.
    """

    A: np.ndarray
    B: np.ndarray
    outputs: int
    offset: int
    samples: int

    @classmethod
    def of(cls, lin: Linearisation, *, velocities: bool = False) -> LiftedSystem:
        """The standard form of ``lin``, output δq (and δq̇ when ``velocities``)."""
        n, N = lin.n, lin.steps
        p = 2 * n if velocities else n
        if lin.B1 is None:
            return cls(lin.A, lin.B, p, 0, N + 1)
        nx = 3 * n
        A = np.zeros((N + 1, nx, nx))
        B = np.zeros((N + 1, nx, n))
        A[0, : 2 * n, : 2 * n] = np.eye(2 * n)
        B[0, 2 * n :] = np.eye(n)
        A[1:, : 2 * n, : 2 * n] = lin.A
        A[1:, : 2 * n, 2 * n :] = lin.B
        B[1:, : 2 * n] = lin.B1
        B[1:, 2 * n :] = np.eye(n)
        return cls(A, B, p, 1, N + 1)

    def frozen(self, mask: np.ndarray) -> LiftedSystem:
        """The same system with the inputs at the samples where ``mask`` (samples,) is True removed (B̃_j = 0).

        Those inputs then move nothing: the gradient there is 0 and the norm-optimal Δu there is 0 (S = 0).
        """
        keep = ~np.asarray(mask, dtype=bool)[: self.steps]
        return LiftedSystem(self.A, self.B * keep[:, None, None], self.outputs, self.offset, self.samples)

    @property
    def steps(self) -> int:
        """J, the steps of the standard form."""
        return int(self.A.shape[0])

    @property
    def n(self) -> int:
        """Number of inputs per sample (joints)."""
        return int(self.B.shape[2])

    def forward(self, du: np.ndarray) -> np.ndarray:
        """δy = G·δu: (samples × n) → (samples × p) (in the kernel when it is there, else numpy)."""
        backend = _kernel()
        out = None if backend is None else backend.lifted_pass("forward", self.A, self.B, du, *self._dims)
        return self.forward_numpy(du) if out is None else out

    def adjoint(self, lam: np.ndarray) -> np.ndarray:
        """Gᵀ·λ: (samples × p) → (samples × n) (in the kernel when it is there, else numpy)."""
        backend = _kernel()
        out = None if backend is None else backend.lifted_pass("adjoint", self.A, self.B, lam, *self._dims)
        return self.adjoint_numpy(lam) if out is None else out

    @property
    def _dims(self) -> tuple[int, int, int]:
        return self.outputs, self.offset, self.samples

    def forward_numpy(self, du: np.ndarray) -> np.ndarray:
        """δy = G·δu: (samples × n) → (samples × p), the numpy reference."""
        y = np.zeros((self.samples, self.outputs))
        xi = np.zeros(self.A.shape[1])
        p, off = self.outputs, self.offset
        for j in range(self.steps):
            xi = self.A[j] @ xi + self.B[j] @ du[j]
            y[j + 1 - off] = xi[:p]
        return y

    def adjoint_numpy(self, lam: np.ndarray) -> np.ndarray:
        """Gᵀ·λ: (samples × p) → (samples × n), one backward pass μ_j = Ãᵀ_j·μ_{j+1} + Cᵀ·λ_{s(j)} (numpy)."""
        g = np.zeros((self.samples, self.n))
        mu = np.zeros(self.A.shape[1])
        p, off = self.outputs, self.offset
        for j in range(self.steps - 1, -1, -1):
            mu[:p] += lam[j + 1 - off]
            g[j] = self.B[j].T @ mu
            mu = self.A[j].T @ mu
        return g

    def norm_optimal(
        self,
        e: np.ndarray,
        u: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        S: np.ndarray | None = None,
        sample_weight: np.ndarray | None = None,
    ) -> np.ndarray:
        """Δu = argmin Σ ‖e + G·Δu‖²_Q + ‖Δu‖²_R + ‖u + Δu‖²_S by a backward Riccati sweep and a forward pass.

        With V_j(ξ) = ξᵀ·P_j·ξ + 2·p_jᵀ·ξ the cost-to-go, P_J = CᵀQC, p_J = CᵀQ·e_{s(J)}, and for j = J−1..0::

            H = R + S + B̃ᵀPB̃,   L = B̃ᵀPÃ,   K_j = H⁻¹·L,   k_j = H⁻¹·(B̃ᵀp + S·u_j)
            P ← ÃᵀPÃ − Lᵀ·K_j (+ CᵀQC),   p ← Ãᵀp − Lᵀ·k_j (+ CᵀQ·e_{s(j)})      (the bracket for j ≥ 1)

        then ξ_0 = 0, Δu_j = −K_j·ξ_j − k_j, ξ_{j+1} = Ãξ_j + B̃Δu_j. O(J·nx³) time, O(J·n·nx) memory.
        ``e``: samples × p; ``u``: samples × n (the current memory, for S); rows without an input keep Δu = 0;
        ``sample_weight``: w_i ≥ 0 per sample, Q_i = w_i·Q (None: 1 everywhere). In the kernel when it is
        there (_kernel/linearise.cpp, the same algebra in the same order), else :meth:`norm_optimal_numpy`.
        """
        n = self.n
        S0 = np.zeros((n, n)) if S is None else S
        w = np.ones(self.samples) if sample_weight is None else np.asarray(sample_weight, dtype=float)
        backend = _kernel()
        out = None if backend is None else backend.lifted_norm_optimal(self.A, self.B, e, u, Q, R, S0, w, *self._dims)
        if out is None:
            return self.norm_optimal_numpy(e, u, Q, R, S, sample_weight)
        du, bad = out
        if bad >= 0:
            raise LinearisationError(
                f"the norm-optimal Riccati sweep turned singular or non-finite at step {bad} (sample "
                f"{bad + 1 - self.offset}): the weights R + S must keep R + S + B̃ᵀPB̃ invertible",
                sample=int(bad + 1 - self.offset),
            )
        return du

    def norm_optimal_numpy(
        self,
        e: np.ndarray,
        u: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        S: np.ndarray | None = None,
        sample_weight: np.ndarray | None = None,
    ) -> np.ndarray:
        """:meth:`norm_optimal` in numpy, the reference."""
        J, nx, n, pout, off = self.steps, self.A.shape[1], self.n, self.outputs, self.offset
        S = np.zeros((n, n)) if S is None else S
        CQC = np.zeros((nx, nx))
        CQC[:pout, :pout] = Q
        Kg = np.empty((J, n, nx))
        kg = np.empty((J, n))
        w = np.ones(self.samples) if sample_weight is None else np.asarray(sample_weight, dtype=float)
        P = w[J - off] * CQC
        pv = np.zeros(nx)
        pv[:pout] = w[J - off] * (Q @ e[J - off])
        RS = R + S
        for j in range(J - 1, -1, -1):
            A, B = self.A[j], self.B[j]
            PB = P @ B
            H = RS + B.T @ PB
            L = PB.T @ A
            rhs = np.column_stack([L, B.T @ pv + S @ u[j]])
            sol = np.linalg.solve(H, rhs)
            Kg[j], kg[j] = sol[:, :nx], sol[:, nx]
            P = A.T @ P @ A - L.T @ Kg[j]
            P = 0.5 * (P + P.T)
            pv = A.T @ pv - L.T @ kg[j]
            if j >= 1:
                P += w[j - off] * CQC
                pv[:pout] += w[j - off] * (Q @ e[j - off])
        du = np.zeros((self.samples, n))
        xi = np.zeros(nx)
        for j in range(J):
            du[j] = -Kg[j] @ xi - kg[j]
            xi = self.A[j] @ xi + self.B[j] @ du[j]
        return du
