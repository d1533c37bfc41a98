"""Exact stability conditions of the sampled S-loop (docs/digital.md, "The sampled S-loop").

A law with in-trial feedback ``u = … − Ks·S − Ka·Ṡ̂`` run every Tc with zero-order hold, q̈ estimated
from measured q̇, and a total delay of d periods (sensor + actuator). Per mode of one frozen
configuration (M⁻¹·Ks, M⁻¹·Ka sharing eigenvectors), linearised about the surface — S = ė + φ(e)
with local slope φ'(e), written a = φ'(e)·Tc — the loop's characteristic polynomial in z is::

    P(z) = z^d·(z − 1)²·(z − 1 + β) + g·[(z − 1) + (a/2)·(z + 1)]·(z − 1 + β)
           + μa·(z − 1)·[β·(z − 1) + a·(z − 1 + β)]

with g = Tc·μs, μs = eig(M⁻¹·Ks), μa = eig(M⁻¹·Ka), and β the q̈ filter's weight (β = 1: the
backward difference (q̇_i − q̇_(i−1))/Tc; β = 1 − e^(−2π·f_c·Tc): its first-order low-pass). The loop
is stable when every root of P lies inside the unit circle. Special cases (tested):

- Ka = 0, β = 1: P = z·[(z − 1)²·z^d + g·((z − 1) + (a/2)·(z + 1))];
- a → 0: the double root at z = 1 splits, and for small g it stays inside iff a < 2/(2d + 1);
- d = 0, a = 0: Tc·eig((M + Ka)⁻¹·Ks) < 2·(1 − μa)/(1 + μa);
- g = 0, a = 0: μa < 1 (β = 1), μa < 2/β − 1 (filtered), the neutral-type q̈ loop.

``a`` is not capped inside S: the surface's φ(e) ~ sig(e)^(1−λ) has an unbounded slope at e = 0,
so for every g there is an |e| below which some a leaves the stable region (:func:`chatter_threshold`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..exceptions import ParameterError

__all__ = [
    "DEFAULT_LOOP_GAIN",
    "LOOP_GAIN_MARGIN",
    "chatter_threshold",
    "default_loop_gain",
    "filter_weight",
    "loop_gain_bound",
    "loop_polynomial",
    "loop_stable",
    "max_root",
    "loop_companion",
    "mode_pairs",
    "pd_sensitivity",
    "s_loop_condition",
    "spectral_radius",
    "worst_bound",
]

DEFAULT_LOOP_GAIN = 0.3
"""The budget's loop gain Tc·max μs where the exact bound allows it (:func:`default_loop_gain`)."""
LOOP_GAIN_MARGIN = 0.5
"""The default loop gain is at most this fraction of the exact bound at the worst slope."""
_A_GRID = 24


def filter_weight(acceleration: str, cutoff: float, period: float) -> float:
    """β of the q̈ estimate: 1 for ``"difference"``, 1 − e^(−2π·f_c·Tc) for ``"filtered"``."""
    if acceleration == "difference":
        return 1.0
    if acceleration == "filtered":
        return 1.0 - math.exp(-2.0 * math.pi * cutoff * period)
    raise ParameterError(f"acceleration must be 'difference' or 'filtered', got {acceleration!r}")


def _check(g: float, a: float, d: int, mu_a: float, beta: float) -> None:
    if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 0:
        raise ParameterError(f"delay must be an integer >= 0 [periods], got {d!r}")
    for name, value in (("g", g), ("a", a), ("mu_a", mu_a)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
    if not (math.isfinite(beta) and 0.0 < beta <= 1.0):
        raise ParameterError(f"beta must lie in (0, 1], got {beta!r}")


def loop_polynomial(g: float, a: float, d: int = 0, mu_a: float = 0.0, beta: float = 1.0) -> np.ndarray:
    """Coefficients (highest power first) of P(z) in the module docstring."""
    _check(g, a, d, mu_a, beta)
    # np.convolve is np.polymul without its poly1d wrapping (no leading coefficient here is 0), and
    # _add is np.polyadd: the same floating-point operations, a tenth of the Python overhead.
    zm1 = np.array([1.0, -1.0])  # z − 1
    filt = np.array([1.0, beta - 1.0])  # z − 1 + β
    first = np.convolve(np.convolve(np.convolve(zm1, zm1), filt), np.r_[1.0, np.zeros(d)])
    surface = np.array([1.0 + 0.5 * a, -1.0 + 0.5 * a])  # (z − 1) + (a/2)(z + 1)
    second = g * np.convolve(surface, filt)
    third = mu_a * np.convolve(zm1, beta * zm1 + a * filt)
    return _add(_add(first, second), third)


def _add(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """np.polyadd of two coefficient arrays (highest power first)."""
    if len(p) < len(q):
        p, q = q, p
    out = p.copy()
    out[len(p) - len(q) :] += q
    return out


def max_root(g: float, a: float, d: int = 0, mu_a: float = 0.0, beta: float = 1.0) -> float:
    """The largest |root| of P(z): the loop's per-period growth factor."""
    return float(np.max(np.abs(np.roots(loop_polynomial(g, a, d, mu_a, beta)))))


def loop_stable(g: float, a: float, d: int = 0, mu_a: float = 0.0, beta: float = 1.0) -> bool:
    """True when every root of P(z) lies strictly inside the unit circle."""
    return max_root(g, a, d, mu_a, beta) < 1.0 - 1e-12


def _stable_many(gs: np.ndarray, a: float, d: int, mu_a: float, beta: float) -> np.ndarray:
    """[:func:`loop_stable` (g, a, d, mu_a, beta) for g in gs], bit for bit, with one batched eigvals call.

    Each P(z) is formed by :func:`loop_polynomial` and its companion matrix as ``np.roots`` forms it
    (trailing zero coefficients stripped: roots at 0, which do not change the largest |root|), so the
    eigenvalues are LAPACK's for the same matrices.
    """
    polys = [loop_polynomial(float(g), a, d, mu_a, beta) for g in gs]
    out = np.empty(len(polys), dtype=bool)
    by_size: dict[int, list[int]] = {}
    stripped = []
    for k, poly in enumerate(polys):
        nz = np.nonzero(poly)[0]
        poly = poly[int(nz[0]) : int(nz[-1]) + 1]
        stripped.append(poly)
        by_size.setdefault(len(poly), []).append(k)
    for size, ks in by_size.items():
        if size < 2:  # a constant: no root but the stripped zeros
            out[ks] = True
            continue
        comp = np.zeros((len(ks), size - 1, size - 1))
        if size > 2:
            comp[:, np.arange(1, size - 1), np.arange(size - 2)] = 1.0
        for row, k in enumerate(ks):
            comp[row, 0, :] = -stripped[k][1:] / stripped[k][0]
        radius = np.max(np.abs(np.linalg.eigvals(comp)), axis=1)
        out[ks] = radius < 1.0 - 1e-12
    return out


def loop_gain_bound(a: float, d: int = 0, mu_a: float = 0.0, beta: float = 1.0, *, tol: float = 1e-6) -> float:
    """The largest g = Tc·μs with the loop stable on all of (0, g] at slope a (0 when none is).

    Found by scanning then bisecting g; the stable set in g is an interval starting at 0+ for a > 0.
    """
    _check(0.0, a, d, mu_a, beta)
    if a <= 0.0:
        raise ParameterError(f"the slope a = φ'·Tc must be > 0 (a = 0 leaves a root at z = 1), got {a!r}")
    grid = np.linspace(0.0, 4.0, 401)[1:]
    ok = list(_stable_many(grid, a, d, mu_a, beta))
    if not ok[0]:
        lo, hi = 0.0, float(grid[0])
        if not loop_stable(hi * 1e-3, a, d, mu_a, beta):
            return 0.0
        lo = hi * 1e-3
    else:
        first_bad = next((i for i, good in enumerate(ok) if not good), None)
        if first_bad is None:
            return float(grid[-1])
        lo, hi = float(grid[first_bad - 1]), float(grid[first_bad])
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if loop_stable(mid, a, d, mu_a, beta) else (lo, mid)
    return lo


@functools.lru_cache(maxsize=256)
def worst_bound(a_max: float, d: int = 0, mu_a: float = 0.0, beta: float = 1.0) -> float:
    """The least over a in (0, a_max] of :func:`loop_gain_bound` (a log grid and a_max itself).

    A pure function of its four numbers, kept per process (about 10⁴ root findings a call; every
    law and scenario of a comparison with the same period and delay asks for the same bound).
    """
    grid = np.geomspace(a_max * 1e-3, a_max, _A_GRID)
    return min(loop_gain_bound(float(a), d, mu_a, beta) for a in grid)


def default_loop_gain(
    a_max: float, d: int = 0, mu_a: float = 0.0, beta: float = 1.0, *, preferred: float = DEFAULT_LOOP_GAIN
) -> float:
    """The budget's loop gain g_cl = Tc·max eig((M + Ka)⁻¹·Ks): min(preferred, margin·bound/(1 + μa)).

    The bound is :func:`worst_bound` over a in (0, a_max] (in the polynomial's g = Tc·eig(M⁻¹·Ks),
    hence the 1/(1 + μa) to the closed-loop convention), times :data:`LOOP_GAIN_MARGIN`.
    """
    bound = worst_bound(a_max, d, mu_a, beta) / (1.0 + mu_a)
    if bound <= 0.0:
        raise ParameterError(
            f"no loop gain keeps the sampled S-loop stable at slope a = {a_max:g}, delay {d}, μa = {mu_a:g}, "
            f"β = {beta:g}: lower Ka or the delay"
        )
    return min(preferred, LOOP_GAIN_MARGIN * bound)


def chatter_threshold(slope_coefficient: float, lam: float, g: float, d: int = 0, mu_a: float = 0.0) -> float:
    """The |e| [rad] below which the exact surface's slope leaves the stable region at loop gain g.

    φ'(e)·Tc ≈ k·|e|^(−λ) near 0 with k = c·a·(1 − λ)·Tc (``slope_coefficient``); the loop is unstable
    once k·|e|^(−λ) exceeds the largest stable a at g, found by bisection on a.
    """
    lo, hi = 1e-9, 4.0
    if not loop_stable(g, lo, d, mu_a):
        return math.inf
    if loop_stable(g, hi, d, mu_a):
        return 0.0
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if loop_stable(g, mid, d, mu_a) else (lo, mid)
    return (slope_coefficient / lo) ** (1.0 / lam)


def loop_companion(G: np.ndarray, A: np.ndarray, a: float, d: int = 0, beta: float = 1.0) -> np.ndarray:
    """The block companion matrix ((d + 3)·n square) of the multivariable sampled S-loop at one configuration.

    With G = Tc·M⁻¹·Ks and A = M⁻¹·Ka (n×n, left-multiplying the joint vector, not necessarily
    commuting) and one slope a on every joint, the loop's matrix polynomial is::

        P(z) = z^d·(z − 1)²·(z − 1 + β)·I + [(z − 1) + (a/2)·(z + 1)]·(z − 1 + β)·G
               + (z − 1)·[β·(z − 1) + a·(z − 1 + β)]·A,

    monic of degree d + 3; its latent roots (det P(z) = 0) are the eigenvalues of this matrix, so the
    loop is stable iff its spectral radius is < 1. Per mode (G, A sharing eigenvectors) det P factors
    into :func:`loop_polynomial`'s scalar P.
    """
    _check(0.0, a, d, 0.0, beta)
    G, A = np.asarray(G, dtype=float), np.asarray(A, dtype=float)
    n = G.shape[0]
    if G.shape != (n, n) or A.shape != (n, n):
        raise ParameterError(f"G and A must be square of one size, got {G.shape} and {A.shape}")
    zm1, filt = np.array([1.0, -1.0]), np.array([1.0, beta - 1.0])
    lead = np.asarray(np.polymul(np.polymul(np.polymul(zm1, zm1), filt), np.r_[1.0, np.zeros(d)]), dtype=float)
    on_g = np.asarray(np.polymul(np.array([1.0 + 0.5 * a, -1.0 + 0.5 * a]), filt), dtype=float)
    on_a = np.asarray(np.polymul(zm1, np.polyadd(beta * zm1, a * filt)), dtype=float)
    m = d + 3

    def coeff(poly: np.ndarray, power: int) -> float:  # coefficient of z^power, poly highest power first
        k = len(poly) - 1 - power
        return float(poly[k]) if 0 <= k < len(poly) else 0.0

    blocks = [coeff(lead, j) * np.eye(n) + coeff(on_g, j) * G + coeff(on_a, j) * A for j in range(m)]
    companion = np.zeros((m * n, m * n))
    companion[: (m - 1) * n, n:] = np.eye((m - 1) * n)
    for j in range(m):  # last block row: −C_0 … −C_(m−1)
        companion[(m - 1) * n :, j * n : (j + 1) * n] = -blocks[j]
    return companion


def spectral_radius(
    mass: np.ndarray, Ks: np.ndarray, Ka: np.ndarray, period: float, a: float, d: int = 0, beta: float = 1.0
) -> float:
    """Max |eig| of :func:`loop_companion` at M with G = Tc·M⁻¹·Ks, A = M⁻¹·Ka: the loop's growth per period."""
    G = period * np.linalg.solve(mass, Ks)
    A = np.linalg.solve(mass, Ka)
    return float(np.max(np.abs(np.linalg.eigvals(loop_companion(G, A, a, d, beta)))))


def mode_pairs(mass: np.ndarray, Ks: np.ndarray, Ka: np.ndarray) -> list[tuple[float, float]]:
    """(μs, μa) per mode at one M: paired exactly when Ka ∝ Ks (shared eigenvectors), else each μs with max μa."""
    mu_s = np.sort(np.linalg.eigvals(np.linalg.solve(mass, Ks)).real)
    if not np.any(Ka):
        return [(float(m), 0.0) for m in mu_s]
    mu_a = np.sort(np.linalg.eigvals(np.linalg.solve(mass, Ka)).real)
    ratio = float(np.trace(Ka) / np.trace(Ks))
    if np.allclose(Ka, ratio * Ks, rtol=1e-9, atol=1e-12 * float(np.abs(Ka).max())):
        return [(float(s), float(ratio * s)) for s in mu_s]
    return [(float(m), float(mu_a.max())) for m in mu_s]


def s_loop_condition(
    mass: np.ndarray,
    Ks: np.ndarray,
    Ka: np.ndarray,
    period: float,
    *,
    delay: int = 0,
    beta: float = 1.0,
    a_max: float = 0.1,
) -> str:
    """Empty when the sampled S-loop is stable at M for every slope a in (0, a_max], else why not ("; …").

    Decided by the spectral radius of :func:`loop_companion` (every Ks, Ka, commuting or not, any delay
    d, on a log grid of one slope a shared by the joints) and μa = eig(M⁻¹·Ka) below the neutral bound;
    for d = 0, a → 0 and Ka ∝ Ks this is Tc·eig((M + Ka)⁻¹·Ks) < 2·(1 − μa)/(1 + μa). The reason names μa =
    eig(M⁻¹·Ka) and its bound (1 with the backward-difference q̈, 2/β − 1
    with the filtered one), and the loop gains Tc·eig(M⁻¹·Ks) beside the exact bound at the
    worst slope.
    """
    neutral = 1.0 if beta == 1.0 else 2.0 / beta - 1.0
    mass, Ks, Ka = (np.asarray(x, dtype=float) for x in (mass, Ks, Ka))
    grid = np.geomspace(a_max * 1e-3, a_max, _A_GRID)
    # The decision: the multivariable loop's companion matrix (exact for any Ks, Ka at this M and a uniform slope).
    radius = max(spectral_radius(mass, Ks, Ka, period, float(a), delay, beta) for a in grid)
    mu_a_all = np.linalg.eigvals(np.linalg.solve(mass, Ka)).real if np.any(Ka) else np.zeros(1)
    if radius < 1.0 - 1e-12 and float(mu_a_all.max()) < neutral:
        return ""
    # The reason: the worst mode as the scalar analysis pairs them (μs with its μa; exact when Ka ∝ Ks).
    pairs = mode_pairs(mass, Ks, Ka)
    bad = []
    for mu_s, mu_a in pairs:
        g = period * mu_s
        worst = max(max_root(g, float(a), delay, max(mu_a, 0.0), beta) for a in grid)
        bad.append((g, mu_a, worst))
    g, mu_a, worst = max(bad, key=lambda x: x[2])
    mu_a = max(mu_a, float(mu_a_all.max()))
    worst = max(worst, radius)
    estimate = "backward-difference" if beta == 1.0 else f"filtered (β = {beta:.4g})"
    if mu_a >= neutral:
        return (
            f"; the q̈ feedback is too strong for the {estimate} estimate: μ = eig(M⁻¹·Ka) = {mu_a:.4g} "
            f"must be below {neutral:.4g} (the neutral-type loop's bound)"
        )
    bound = worst_bound(a_max, delay, mu_a, beta)
    return (
        f"; the sampled S-loop is unstable: Tc·eig(M⁻¹·Ks) = {g:.4g} with μ = eig(M⁻¹·Ka) = {mu_a:.4g}, "
        f"delay {delay} periods and the surface's slope a = φ'·Tc up to {a_max:.3g}: the exact bound is "
        f"{bound:.4g} (roots of the loop polynomial inside the unit circle; |root| = {worst:.4g} here)"
    )


def pd_sensitivity(
    bandwidth: float, period: float, delay: int = 0, *, points: int = 20000
) -> tuple[float, float, float]:
    """(max |S|, the frequency of the max [Hz], the lowest frequency with |S| > 1 [Hz]) of a sampled PD mode.

    One unit-mass mode q̈ = u under zero-order hold, u_i = −Kp·q_(i−d) − Kd·q̇_(i−d) with the budget's
    Kd = ω_b, Kp = (ω_b/2)² (measured q̇, d periods of delay): the open loop
    L(z) = z^(−d)·K·(zI − A)⁻¹·B, A = [[1, Tc], [0, 1]], B = [Tc²/2, Tc], and S = 1/(1 + L) on
    z = e^(jθ), θ in (0, π]. S is the trial-to-trial factor of learning from the feedback (m_(k+1) = u_k).
    """
    if not (math.isfinite(bandwidth) and bandwidth > 0 and math.isfinite(period) and period > 0):
        raise ParameterError(f"bandwidth and period must be > 0, got {bandwidth!r}, {period!r}")
    if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
        raise ParameterError(f"delay must be an integer >= 0 [periods], got {delay!r}")
    theta = np.linspace(math.pi / points, math.pi, points)
    z = np.exp(1j * theta)
    kp, kd, tc = 0.25 * bandwidth**2, bandwidth, period
    # K·(zI − A)⁻¹·B with (zI − A)⁻¹ = [[1/(z−1), Tc/(z−1)²], [0, 1/(z−1)]]
    loop = (kp * (tc * tc / 2 / (z - 1) + tc * tc / (z - 1) ** 2) + kd * tc / (z - 1)) * z ** (-delay)
    s = np.abs(1.0 / (1.0 + loop))
    above = np.nonzero(s > 1.0)[0]
    hz = theta / (2.0 * math.pi * tc)
    return float(s.max()), float(hz[int(s.argmax())]), float(hz[above[0]]) if above.size else math.inf
