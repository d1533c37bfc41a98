"""Defaults that work on an arbitrary arm: reference, initial states, gains.

- Reference: per-joint sinusoids around a home configuration (mid-range), amplitude a
  fraction of each joint's range, frequency low enough that the peak speed stays a
  fraction of the joint's velocity limit, phases spread so the joints do not move in step.
- Initial states: q(0) uniform around the home configuration (a fraction of the range),
  q̇(0) uniform within a fraction of the velocity limits.
- Gains: H2 = s·diag(max M_ii) with s chosen so that every eigenvalue μ of M⁻¹·H2 is at
  least 2·margin at every sampled configuration (ρ = max 1/|1 − μ| < 1 needs μ > 2), and
  H1 = rate·H2, so that S decays at about ``rate`` [1/s] under the feedback part.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .exceptions import DegenerateLimitsWarning
from .laws import PDTypeILC
from .references import SinusoidReference
from .robot import Robot

__all__ = [
    "default_gains",
    "default_initial_states",
    "default_reference",
    "degenerate_limits",
    "home_configuration",
    "joint_ranges",
    "velocity_limits",
]

UNBOUNDED_RANGE = 2.0 * math.pi  # [rad], the range used for a continuous joint
UNKNOWN_VELOCITY = 2.0  # [rad/s], used where the URDF gives no velocity limit


def degenerate_limits(robot: Robot) -> tuple[list[str], list[str]]:
    """Joints whose URDF limits say nothing: (lower = upper position limits, zero velocity limits).

    Some exporters write ``lower = upper = 0`` and ``velocity = 0`` for "no limit" (e.g.
    example-robot-data's ``double_pendulum``); a missing ``velocity`` attribute also reads as 0.
    """
    lower, upper = robot.position_limits
    flat = np.isfinite(lower) & np.isfinite(upper) & (upper <= lower)
    still = np.array(robot.model.velocityLimit, dtype=float) == 0.0
    names = robot.joint_names
    return [names[i] for i in np.flatnonzero(flat)], [names[i] for i in np.flatnonzero(still)]


def _warn_degenerate(robot: Robot, position: bool) -> None:
    flat, still = degenerate_limits(robot)
    if position and flat:
        message = (
            f"robot {robot.name!r}: joints {flat} have lower = upper position limits in the URDF; "
            f"treating them as unbounded: the defaults use a ±π rad range around 0 and the reference "
            "limit check skips them"
        )
    elif not position and still:
        message = (
            f"robot {robot.name!r}: joints {still} have a zero (or missing) velocity limit in the URDF; "
            f"the defaults assume {UNKNOWN_VELOCITY:g} rad/s and the reference limit check skips them"
        )
    else:
        return
    # One warning per robot and kind: Python's default filter shows a repeated message once.
    warnings.warn(DegenerateLimitsWarning(message), stacklevel=2)


def joint_ranges(robot: Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, range) with ±π around 0 standing in for unbounded joints.

    Joints with lower = upper in the URDF (see :func:`degenerate_limits`) count as
    unbounded too, with a :class:`~pdtilc_pin.exceptions.DegenerateLimitsWarning`.
    """
    lower, upper = robot.position_limits
    flat = np.isfinite(lower) & np.isfinite(upper) & (upper <= lower)
    if flat.any():
        _warn_degenerate(robot, position=True)
        lower, upper = np.where(flat, -np.inf, lower), np.where(flat, np.inf, upper)
    lower = np.where(np.isfinite(lower), lower, -UNBOUNDED_RANGE / 2)
    upper = np.where(np.isfinite(upper), upper, UNBOUNDED_RANGE / 2)
    return lower, upper, upper - lower


def home_configuration(robot: Robot) -> np.ndarray:
    """Mid-range of every joint [rad or m]."""
    lower, upper, _ = joint_ranges(robot)
    return 0.5 * (lower + upper)


def velocity_limits(robot: Robot) -> np.ndarray:
    """URDF velocity limits, with a modest stand-in where none (or 0) is given [rad/s], with a warning for 0."""
    vel = robot.velocity_limits
    if (np.array(robot.model.velocityLimit, dtype=float) == 0.0).any():
        _warn_degenerate(robot, position=False)
    return np.where(np.isfinite(vel), vel, UNKNOWN_VELOCITY)


def default_reference(
    robot: Robot,
    *,
    amplitude_fraction: float = 0.15,
    max_amplitude: float = 0.5,
    max_omega: float = 1.5,
    speed_fraction: float = 0.25,
    offset: np.ndarray | None = None,
) -> SinusoidReference:
    """q_d,i = home_i + A_i·sin(ω_i·t + φ_i), inside the limits and slow enough to follow.

    A_i = min(amplitude_fraction·range_i, max_amplitude) [rad], ω_i = min(max_omega,
    speed_fraction·v_max,i / A_i) [rad/s], ω_i spread over [0.7, 1]·ω_i, φ_i = i·2π/n.
    """
    _, _, span = joint_ranges(robot)
    n = robot.nv
    amplitude = np.minimum(amplitude_fraction * span, max_amplitude)
    omega = np.minimum(max_omega, speed_fraction * velocity_limits(robot) / np.maximum(amplitude, 1e-9))
    omega = omega * np.linspace(1.0, 0.7, n)
    phase = np.arange(n) * 2.0 * math.pi / max(n, 1)
    home = home_configuration(robot) if offset is None else np.asarray(offset, dtype=float)
    return SinusoidReference(amplitude=amplitude, omega=omega, phase=phase, offset=home)


def default_initial_states(
    robot: Robot,
    trials: int,
    *,
    center: np.ndarray,
    position_fraction: float = 0.1,
    velocity_fraction: float = 0.1,
    seed: int | None = None,
) -> np.ndarray:
    """Initial states x0 = (q(0), q̇(0)), one row per trial.

    q(0) is uniform in center ± position_fraction·range/2 (clipped to the limits) and
    q̇(0) uniform in ±velocity_fraction·v_max.
    """
    rng = np.random.default_rng(seed)
    lower, upper, span = joint_ranges(robot)
    n = robot.nv
    unit = rng.random((trials, 2 * n)) * 2.0 - 1.0
    q0 = np.clip(center + unit[:, :n] * position_fraction * span / 2, lower, upper)
    v0 = unit[:, n:] * velocity_fraction * velocity_limits(robot)
    return np.hstack([q0, v0])


def default_gains(robot: Robot, configurations: np.ndarray, *, margin: float = 25.0, rate: float = 2.0) -> PDTypeILC:
    """Diagonal H2 with every μ = eig(M⁻¹·H2) ≥ 2·margin at the given configurations; H1 = rate·H2.

    Then ρ((I − M⁻¹·H2)⁻¹) = max 1/|1 − μ| ≤ 1/(2·margin − 1) there.
    """
    masses = np.array([robot.mass_matrix(q) for q in configurations])
    d = masses[:, np.arange(robot.nv), np.arange(robot.nv)].max(axis=0)
    scale = 1.0 / np.sqrt(d)
    # eig(M⁻¹·D) = 1 / eig(D^(−1/2)·M·D^(−1/2)).
    normalised = masses * scale[None, :, None] * scale[None, None, :]
    mu_min = 1.0 / np.linalg.eigvalsh(normalised).max()
    h2 = d * (2.0 * margin / mu_min)
    return PDTypeILC(H1=rate * h2, H2=h2)
