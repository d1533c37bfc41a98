"""The compiled trial kernel: both trial loops of :mod:`pdtilc_pin.sim` in C++ over Pinocchio, and their Python adapter.

Built at install time against pip's ``pin`` headers (see setup.py) as a pybind11 extension
(``_kernel/engine.cpp`` over Pinocchio, ``_kernel/bindings.cpp`` over pybind11) whose arguments
are typed and shape-checked. The model is handed over joint by joint (type, axis, placement,
inertia), so the C++ side runs on the very model the Python side loaded, reduced models and
gravity included. When the kernel is missing or fails its self-check, callers fall back to the
numpy simulator, which computes the same thing (set ``PDTILC_REQUIRE_KERNEL=1`` to make that an
error, as CI does).

The adapter is the only code that talks to the extension: :func:`run_ideal` and
:func:`run_digital` hand one trial over (the law's form, the surface and the hardware as objects
built once per trial) and turn the kernel's status into an error through one map
(:data:`STATUS`); the engines' failure messages (:func:`divergence_error`,
:func:`singular_error`, :func:`torque_error`) are shared with the numpy engines.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from .exceptions import DivergenceError, KernelUnavailableError, PdtilcWarning, ShapeError

if TYPE_CHECKING:
    from .laws import LearningLaw
    from .surface import PredefinedTimeSurface

__all__ = [
    "API",
    "STATUS",
    "KernelRun",
    "build_kernel",
    "divergence_error",
    "kernel_form",
    "kernel_status",
    "kernel_surface",
    "lifted_pass",
    "linearise_digital",
    "linearise_ideal",
    "lineariser",
    "load_kernel",
    "model_arrays",
    "run_digital",
    "run_ideal",
    "singular_error",
    "supports_model",
    "torque_error",
]

API = 2
"""The extension's interface version (``_trial_kernel.API``); another one is refused (rebuild it)."""

_JOINT_CODES = {
    "JointModelRX": 0,
    "JointModelRY": 1,
    "JointModelRZ": 2,
    "JointModelRevoluteUnaligned": 3,
    "JointModelPX": 4,
    "JointModelPY": 5,
    "JointModelPZ": 6,
    "JointModelPrismaticUnaligned": 7,
}
"""Pinocchio joint types the kernel rebuilds → their codes in _kernel/engine.cpp."""


@functools.lru_cache(maxsize=1)
def _load() -> tuple[Any, str]:
    """(the extension module, "") or (None, why it is unavailable)."""
    # The kernel needs libpinocchio_default from the pin that is imported here; loading it
    # by absolute path first makes the dynamic loader reuse it whatever the kernel's RUNPATH.
    pin_lib = Path(pin.__file__).resolve().parents[3] / "libpinocchio_default.so"
    try:
        if pin_lib.is_file():
            ctypes.CDLL(str(pin_lib), mode=ctypes.RTLD_GLOBAL)
        module = importlib.import_module("pdtilc_pin._trial_kernel")
    except ModuleNotFoundError:
        return None, "the compiled kernel was not built at install time"
    except (ImportError, OSError) as err:
        return None, f"the compiled kernel does not load ({err})"
    reason = _self_check(module)
    return (module, "") if reason is None else (None, reason)


def _self_check(module: Any) -> str | None:
    """Check the interface version, and compare one crba + nonLinearEffects of the kernel with Python's Pinocchio."""
    if getattr(module, "API", 1) != API:
        return f"the compiled kernel has interface {getattr(module, 'API', 1)}, this version needs {API} (rebuild it)"
    model = pin.buildSampleModelManipulator()
    if not supports_model(model):
        return None
    q = np.linspace(0.1, 0.7, model.nq)
    v = np.linspace(-0.5, 0.5, model.nv)
    got = build_kernel(module, model).bare_calls(q, v, 1)
    q1 = q.copy()
    q1[0] += 1e-9
    data = model.createData()
    want = pin.crba(model, data, q1)[0, 0] + pin.nonLinearEffects(model, data, q1, v)[0]
    if not np.isclose(got, want, rtol=1e-10, atol=1e-12):
        return f"the compiled kernel disagrees with Python's Pinocchio ({got!r} != {want!r}); ABI mismatch?"
    return None


def load_kernel() -> Any:
    """The loaded extension module, or None (with a one-time :class:`PdtilcWarning` saying why).

    With ``PDTILC_REQUIRE_KERNEL`` set in the environment a missing kernel raises
    :class:`KernelUnavailableError` instead.
    """
    module, reason = _load()
    if module is None:
        if os.environ.get("PDTILC_REQUIRE_KERNEL"):
            raise KernelUnavailableError(f"PDTILC_REQUIRE_KERNEL is set but {reason}")
        _warn_once(reason)
    return module


def kernel_status() -> str:
    """'compiled' or the reason the numpy simulator is used."""
    module, reason = _load()
    return "compiled" if module is not None else reason


@functools.lru_cache(maxsize=1)
def _warn_once(reason: str) -> None:
    warnings.warn(
        PdtilcWarning(f"pdtilc_pin: {reason}; using the pure Python simulator (same results, about 40× slower)"),
        stacklevel=3,
    )


def build_kernel(module: Any, model: pin.Model) -> Any:
    """A ``Kernel`` of the extension for this model (its own C++ Pinocchio model, built once)."""
    a = model_arrays(model)
    return module.Kernel(a["parents"], a["types"], a["axes"], a["placements"], a["inertias"], a["gravity"])


def supports_model(model: pin.Model) -> bool:
    """True when every joint is a one-DoF joint type the kernel knows."""
    return all(model.joints[i].shortname() in _JOINT_CODES for i in range(1, model.njoints))


def model_arrays(model: pin.Model) -> dict[str, np.ndarray]:
    """Joint-by-joint description of a model: parents, types, axes, placements, inertias, gravity."""
    nj = model.njoints
    parents = np.zeros(nj, dtype=np.intc)
    types = np.zeros(nj, dtype=np.intc)
    axes = np.zeros((nj, 3))
    placements = np.zeros((nj, 12))
    inertias = np.zeros((nj, 10))
    for i in range(1, nj):
        joint = model.joints[i]
        parents[i] = model.parents[i]
        types[i] = _JOINT_CODES[joint.shortname()]
        if types[i] in (3, 7):
            axes[i] = np.asarray(joint.extract().axis, dtype=float)
        placement = model.jointPlacements[i]
        placements[i, :9] = np.asarray(placement.rotation, dtype=float).reshape(9)
        placements[i, 9:] = np.asarray(placement.translation, dtype=float)
        inertia = model.inertias[i]
        rot = np.asarray(inertia.inertia, dtype=float)
        inertias[i] = [
            inertia.mass,
            *np.asarray(inertia.lever, dtype=float),
            rot[0, 0],
            rot[0, 1],
            rot[1, 1],
            rot[0, 2],
            rot[1, 2],
            rot[2, 2],
        ]
    gravity = np.asarray(model.gravity.linear, dtype=float).copy()
    return {
        "parents": parents,
        "types": types,
        "axes": axes,
        "placements": placements,
        "inertias": inertias,
        "gravity": gravity,
        "njoints": np.array(nj),
    }


# -- one trial in the kernel -------------------------------------------------------------------


@dataclass(frozen=True)
class KernelRun:
    """One finished compiled trial.

    Attributes:
        arrays: the trial's arrays on the samples (``q``, ``v``, ``qdd``, ``u``, ``e``, ``edot``,
            ``s``, ``sdot``; digital mode also ``q_true``, ``v_true``, ``torque``), ``s0`` and ``mu``:
            μ = eig(M⁻¹·R) at every sample (samples × n) for a law whose ρ is a function of it,
            NaN (samples × n) for a law whose contraction does not depend on μ
            (``rho_uses_mass = False``), samples × 0 for a law without ρ.
        calls: how many times the trial called each Pinocchio algorithm (``aba``, ``rnea``,
            ``crba``, ``nle``) and the eigenvalue solver (``eig``; n = 2 uses a closed form), and
            ``seconds``, the C++ loop's own CPU time (``mu_seconds``: the wall time of crba + μ in it).

    """

    arrays: dict[str, np.ndarray]
    calls: dict[str, float]


def kernel_form(lib: Any, law: LearningLaw) -> Any:
    """The law's :class:`~pdtilc_pin.laws.FeedbackForm` as a kernel ``Form``, with L = R^(−1/2) when ρ needs μ."""
    from .laws.base import inverse_sqrt

    form = law.form()
    if form is None:
        raise ValueError(f"the law {type(law).__qualname__} has no generic feedback form")
    R = law.rho_matrix()
    root = inverse_sqrt(R) if R is not None and law.rho_uses_mass else None
    return lib.Form(**form.matrices(), model=form.model, rho_root=root)


def kernel_surface(lib: Any, surface: PredefinedTimeSurface) -> Any:
    """The surface's constants as a kernel ``Surface`` (ε = None counts as 0, as in ``phi_dphi``)."""
    eps = 0.0 if surface.eps is None else float(surface.eps)
    return lib.Surface(surface.c, surface.a, surface.b, surface.lam, surface.alpha, eps)


def run_ideal(
    lib: Any,
    model: pin.Model,
    law: LearningLaw,
    surface: PredefinedTimeSurface,
    *,
    qd: np.ndarray,
    vd: np.ndarray,
    ad: np.ndarray,
    decay: np.ndarray,
    memory: np.ndarray,
    disturbance: np.ndarray,
    x0: np.ndarray,
    dt: float,
    bound: float,
    trial_index: int,
) -> KernelRun:
    """One ideal-mode trial of ``law`` on ``model`` in the kernel (sim/ideal.py's loop).

    The reference (qd, vd, ad), exp(−α·t) (decay), the memory and the time-only disturbance
    are sampled on the half-step grid t_j = j·dt/2 (2N + 1 rows); x0 = (q(0), q̇(0)).

    Raises:
        DivergenceError: the trial diverged, or M(q) − K turned singular (:data:`STATUS`).

    """
    kernel = build_kernel(lib, model)
    status, fail_time, arrays, calls = kernel.run_ideal(
        kernel_form(lib, law), kernel_surface(lib, surface), qd, vd, ad, decay, memory, disturbance, x0, dt, bound
    )
    if status != 0:
        i = int(round(fail_time / dt))
        raise _failure(status, trial_index, fail_time, arrays["q"][i], arrays["v"][i], bound)
    return KernelRun(_with_mu(law, arrays), dict(calls))


def run_digital(
    lib: Any,
    controller: Any,
    plant_model: pin.Model,
    settings: Any,
    *,
    disturbance: np.ndarray,
    noise_q: np.ndarray,
    noise_v: np.ndarray,
    x0: np.ndarray,
    bound: float,
    trial_index: int,
    hint: Callable[[], str] | None = None,
    record: dict[str, np.ndarray] | None = None,
    friction: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> KernelRun:
    """One digital-mode trial in the kernel (sim/digital.py's loop, controller.py's step).

    ``friction``: the plant's (damping, Coulomb friction, smoothing width) per joint
    (sim/plant.py PinocchioPlant), or None.

    ``controller`` is a :class:`~pdtilc_pin.controller.Controller` (its model, law, surface,
    reference samples, memory, q̈ estimate and torque limit), ``settings`` the
    :class:`~pdtilc_pin.sim.DigitalSettings` (substeps, delays, encoder); the disturbance is
    d(t) + d_nr(t) at the plant's stage times (2·N·substeps + 1 rows), the noise samples × n.
    ``hint`` adds to a divergence message (called only then); ``record`` receives the plant's
    ``q``, ``v`` and the applied ``torque``, as in :func:`~pdtilc_pin.sim.run_digital_trial`.

    Raises:
        ShapeError: x0 is not (q, q̇) of the plant.
        DivergenceError: the plant diverged, or the torque turned non-finite (:data:`STATUS`).

    """
    n = plant_model.nv
    x0 = np.ascontiguousarray(x0, dtype=float)
    if x0.shape != (2 * n,):
        raise ShapeError(f"initial state must have shape ({2 * n},) (q then v), got shape {x0.shape}")
    kernel = build_kernel(lib, controller.robot.model)
    arrays = model_arrays(plant_model)
    arrays.pop("njoints")
    kernel.set_plant(**arrays)
    if friction is not None:
        damping, coulomb, width = friction
        kernel.set_plant_friction(np.asarray(damping, dtype=float), np.asarray(coulomb, dtype=float), float(width))
    counts = settings.encoder_counts
    hardware = lib.Hardware(
        substeps=settings.substeps,
        sensor_delay=settings.sensor_delay,
        actuator_delay=settings.actuator_delay,
        encoder_step=2.0 * math.pi / counts if counts else 0.0,
        filtered=controller.acceleration == "filtered",
        beta=controller._beta,
        limit=controller.torque_limit,
    )
    status, fail_time, out, calls = kernel.run_digital(
        kernel_form(lib, controller.law),
        kernel_surface(lib, controller.surface),
        hardware,
        controller._qd,
        controller._vd,
        controller._ad,
        controller._decay,
        np.ascontiguousarray(controller.memory, dtype=float),
        disturbance,
        noise_q,
        noise_v,
        x0,
        controller.period,
        bound,
    )
    if record is not None:
        record.update(q=out["q_true"], v=out["v_true"], torque=out["torque"])
    if status != 0:
        i = int(round(fail_time / controller.period))
        raise _failure(status, trial_index, fail_time, out["q_true"][i], out["v_true"][i], bound, periods=i, hint=hint)
    return KernelRun(_with_mu(controller.law, out), dict(calls))


def _with_mu(law: LearningLaw, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``mu`` as :class:`KernelRun` documents it: NaN columns where ρ does not depend on μ."""
    out = dict(arrays)
    R = law.rho_matrix()
    if R is not None and not law.rho_uses_mass:
        out["mu"] = np.full((len(out["q"]), R.shape[0]), np.nan)
    return out


# -- the trial's linearisation (_kernel/linearise.cpp) -----------------------------------------


def lineariser(model: pin.Model) -> Any | None:
    """The kernel's ``Lineariser`` for ``model``, or None (no kernel, an old one, or an unknown joint type).

    No warning when it is missing: :mod:`pdtilc_pin.linearise` then runs its numpy reference (same result).
    """
    module, _ = _load()
    if module is None or not hasattr(module, "Lineariser") or not supports_model(model):
        return None
    a = model_arrays(model)
    return module.Lineariser(a["parents"], a["types"], a["axes"], a["placements"], a["inertias"], a["gravity"])


def linearise_digital(
    lib: Any,
    q: np.ndarray,
    v: np.ndarray,
    torque: np.ndarray,
    Gp: np.ndarray,
    Gd: np.ndarray,
    period: float,
    substeps: int,
    disturbance: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """(A, B, bad) of the digital period (linearise.py ``linearise_digital``) from ``lib = lineariser(model)``.

    ``bad``: −1, or the first sample whose A_i, B_i are not finite.
    """
    A, B, bad = lib.digital(
        np.ascontiguousarray(q, dtype=float),
        np.ascontiguousarray(v, dtype=float),
        np.ascontiguousarray(torque, dtype=float),
        np.ascontiguousarray(Gp, dtype=float),
        np.ascontiguousarray(Gd, dtype=float),
        float(period),
        int(substeps),
        None if disturbance is None else np.ascontiguousarray(disturbance, dtype=float),
    )
    return A, B, int(bad)


def linearise_ideal(
    lib: Any,
    q: np.ndarray,
    v: np.ndarray,
    memory: np.ndarray,
    qd_half: np.ndarray,
    vd_half: np.ndarray,
    Gp: np.ndarray,
    Gd: np.ndarray,
    dt: float,
    disturbance_half: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(A, B, B1, bad) of the ideal step (linearise.py ``linearise_ideal``) from ``lib = lineariser(model)``."""
    c = np.ascontiguousarray
    A, B, B1, bad = lib.ideal(
        c(q, dtype=float),
        c(v, dtype=float),
        c(memory, dtype=float),
        c(qd_half, dtype=float),
        c(vd_half, dtype=float),
        c(Gp, dtype=float),
        c(Gd, dtype=float),
        float(dt),
        None if disturbance_half is None else c(disturbance_half, dtype=float),
    )
    return A, B, B1, int(bad)


def lifted_pass(
    direction: str, A: np.ndarray, B: np.ndarray, x: np.ndarray, outputs: int, offset: int, samples: int
) -> np.ndarray | None:
    """G·x (``direction = "forward"``) or Gᵀ·x (``"adjoint"``) of linearise.py's LiftedSystem in the kernel, or None."""
    module, _ = _load()
    name = "lifted_" + direction
    if module is None or not hasattr(module, name):
        return None
    c = np.ascontiguousarray
    return getattr(module, name)(c(A, dtype=float), c(B, dtype=float), c(x, dtype=float), outputs, offset, samples)


# -- failures: the one status → error map ------------------------------------------------------

STATUS = {1: "diverged", 2: "M(q) − K singular", 3: "non-finite torque"}
"""The kernel's non-zero statuses (0: the trial finished); :func:`_failure` maps each to its error."""


def _failure(
    status: int,
    trial_index: int,
    t_fail: float,
    q: np.ndarray,
    v: np.ndarray,
    bound: float,
    *,
    periods: int | None = None,
    hint: Callable[[], str] | None = None,
) -> DivergenceError:
    """The error for a kernel status (the only place the codes are read)."""
    if status == 1:
        return divergence_error(trial_index, t_fail, q, v, bound, periods=periods, why=hint() if hint else "")
    if status == 2:
        return singular_error(trial_index, t_fail)
    if status == 3:
        return torque_error(trial_index, t_fail)
    return DivergenceError(
        f"trial {trial_index}: compiled kernel failed with status {status}", trial=trial_index, time=0.0
    )


def divergence_error(
    trial_index: int,
    t_fail: float,
    q: np.ndarray,
    v: np.ndarray,
    bound: float,
    *,
    periods: int | None = None,
    why: str = "",
) -> DivergenceError:
    """Trial k left the bound (or turned non-finite) at t_fail [s]; ``periods`` given: in digital mode."""
    where = "" if periods is None else " in digital mode"
    when = "" if periods is None else f" ({periods} control periods)"
    return DivergenceError(
        f"trial {trial_index} diverged{where} at t = {t_fail:.6g} s{when}: max |q| = {np.abs(q).max():.3g} rad, "
        f"max |q̇| = {np.abs(v).max():.3g} rad/s (bound {bound:g}; non-finite counts too){why}",
        trial=trial_index,
        time=float(t_fail),
    )


def singular_error(trial_index: int, t_fail: float, detail: str = "") -> DivergenceError:
    """M(q) − K singular at t_fail [s] (the ideal mode's algebraic loop has no solution)."""
    return DivergenceError(
        f"trial {trial_index}: M(q) − K is singular (K the law's acceleration gain) at t = {t_fail:.6g} s{detail}",
        trial=trial_index,
        time=float(t_fail),
    )


def torque_error(trial_index: int, t_fail: float) -> DivergenceError:
    """The controller's torque turned non-finite at t_fail [s]."""
    return DivergenceError(
        f"trial {trial_index}: the controller's torque turned non-finite at t = {t_fail:.6g} s",
        trial=trial_index,
        time=float(t_fail),
    )


def _register_linearisation() -> None:
    """Hand this adapter to :mod:`pdtilc_pin.linearise` (below it in the layers), its compiled backend."""
    import sys

    from . import linearise

    linearise.set_compiled_backend(sys.modules[__name__])


_register_linearisation()
