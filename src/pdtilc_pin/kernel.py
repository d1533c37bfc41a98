"""The compiled trial kernel: both trial loops of :mod:`pdtilc_pin.sim` in C++ over Pinocchio, and their Python adapter.

Built at install time against pip's ``pin`` headers (see setup.py) as a pybind11 extension
(``_kernel/engine.cpp`` and ``_kernel/step.cpp`` over Pinocchio, ``_kernel/bindings.cpp`` over pybind11) whose arguments
are typed and shape-checked. The model is handed over joint by joint (type, axis, placement,
inertia), so the C++ side runs on the very model the Python side loaded, reduced models and
gravity included. When the kernel is missing or fails its self-check, callers fall back to the
numpy simulator, which computes the same thing (set ``PDTILC_REQUIRE_KERNEL=1`` to make that an
error, as CI does).

The adapter is the only code that talks to the extension: :func:`run_ideal` and
:func:`run_digital` hand one trial over (the law's form, the surface and the hardware as objects
built once per trial) and turn the kernel's status into an error through one map
(:data:`STATUS`); the engines' failure messages (:func:`divergence_error`,
:func:`singular_error`, :func:`torque_error`) are shared with the numpy engines. The controller's
compiled step (``Controller(engine="compiled")``) is a kernel ``Step`` built by :func:`build_step`
and bound to each trial by :func:`start_step` (its statuses: :data:`STEP_STATUS`); the laws'
updates and the controller's ρ take their model terms for every sample in one call
(:func:`mass_times_rows`, :func:`inverse_dynamics_rows`, :func:`mu_rows`; Pinocchio row by row
without the kernel). The module duck-types the laws and the surface, so it sits below them.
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
from typing import Any

import numpy as np
import pinocchio as pin

from .exceptions import DivergenceError, KernelUnavailableError, PdtilcWarning, ShapeError

# The laws and the surface are duck-typed here (``law.form()``, ``law.rho_root()``, the surface's
# constants): this module sits below them in the layers, so that a law's update and the controller
# call the kernel too.

__all__ = [
    "API",
    "STATUS",
    "STEP_STATUS",
    "KernelRun",
    "build_kernel",
    "build_step",
    "inverse_dynamics_rows",
    "mass_times_rows",
    "mu_rows",
    "start_step",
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


def kernel_form(lib: Any, law: Any) -> Any:
    """The law's :class:`~pdtilc_pin.laws.FeedbackForm` as a kernel ``Form``, with L = R^(−1/2) when ρ needs μ."""
    form = law.form()
    if form is None:
        raise ValueError(f"the law {type(law).__qualname__} has no generic feedback form")
    return lib.Form(**form.matrices(), model=form.model, rho_root=law.rho_root())


def kernel_surface(lib: Any, surface: Any) -> Any:
    """The surface's constants as a kernel ``Surface`` (ε = None counts as 0, as in ``phi_dphi``)."""
    eps = 0.0 if surface.eps is None else float(surface.eps)
    return lib.Surface(surface.c, surface.a, surface.b, surface.lam, surface.alpha, eps)


def run_ideal(
    lib: Any,
    model: pin.Model,
    law: Any,
    surface: Any,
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


def _with_mu(law: Any, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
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


def lifted_norm_optimal(
    A: np.ndarray,
    B: np.ndarray,
    e: np.ndarray,
    u: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    S: np.ndarray,
    w: np.ndarray,
    outputs: int,
    offset: int,
    samples: int,
) -> tuple[np.ndarray, int] | None:
    """linearise.py's LiftedSystem.norm_optimal in the kernel: (Δu, −1 or the step whose solve failed), or None."""
    module, _ = _load()
    if module is None or not hasattr(module, "lifted_norm_optimal"):
        return None
    c = np.ascontiguousarray
    du, bad = module.lifted_norm_optimal(
        *(c(x, dtype=float) for x in (A, B, e, u, Q, R, S, w)), outputs, offset, samples
    )
    return np.asarray(du), int(bad)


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


# -- the controller's step (controller.py, engine="compiled") ------------------------------------

STEP_STATUS = {
    1: "not started",
    2: "over",
    3: "time type",
    4: "time",
    5: "input",
    6: "non-finite",
    7: "overrun",
}
"""The compiled step's statuses (``Step.status`` after a step that returned None; _kernel/step.hpp StepStatus)."""


def has_step(lib: Any) -> bool:
    """True when the loaded kernel has the controller's step (a kernel built before it has not)."""
    return lib is not None and all(hasattr(lib, name) for name in ("Step", "rows_call", "mu_rows"))


def build_step(
    lib: Any,
    model: pin.Model,
    *,
    samples: int,
    dt: float,
    beta: float,
    deadline: float,
    filtered: bool,
    position: bool,
    timed: bool,
    torque_limit: np.ndarray,
    rate_limit: np.ndarray,
    hold_damping: np.ndarray,
) -> Any:
    """The kernel's ``Step`` for a controller (built once; :func:`start_step` binds each trial).

    Its ``step(t, q, v)`` returns the command (a new array) or None with ``status`` one of
    :data:`STEP_STATUS` (``time type`` / ``input``: t is not a float, q or q̇ not n contiguous
    float64; the caller converts and calls again); ``hold(q, v)`` the hold command (None: convert
    the input); ``last()`` the last command; ``index`` the steps taken; ``elapsed`` the last
    step's own time [s] (``timed``: measured on CLOCK_MONOTONIC, time.perf_counter's clock).
    """
    a = model_arrays(model)
    a.pop("njoints")
    return lib.Step(
        **a,
        samples=samples,
        dt=dt,
        beta=beta,
        deadline=deadline,
        filtered=filtered,
        position=position,
        timed=timed,
        torque_limit=np.ascontiguousarray(torque_limit, dtype=float),
        rate_limit=np.ascontiguousarray(rate_limit, dtype=float),
        hold_damping=np.ascontiguousarray(hold_damping, dtype=float),
    )


def start_step(
    lib: Any,
    step: Any,
    law: Any,
    surface: Any,
    *,
    position: bool,
    inputs: tuple[np.ndarray, ...],
    log: dict[str, np.ndarray],
    signals: tuple[str, ...],
    step_times: np.ndarray,
    s0: np.ndarray,
    previous: np.ndarray | None,
) -> None:
    """Bind one trial to the controller's ``Step``.

    The law's form (zeros on the position interface: q_cmd = q_d + m), the surface,
    ``inputs`` = (qd, vd, ad, decay, memory) and the arrays the step writes in place: ``log`` (the
    ``signals``, in the kernel's order q v qdd u e edot s sdot),
    ``step_times``, ``s0``; ``previous``: the torque held at t = 0 (None: no rate limit at t = 0).
    """
    if position:
        zero = np.zeros((len(s0), len(s0)))
        form = lib.Form(Gs=zero, Gr=zero, Gp=zero, Gd=zero, K=zero, Cp=zero, Cd=zero, model=False)
    else:
        form = kernel_form(lib, law)
    step.start(
        form,
        kernel_surface(lib, surface),
        *(np.ascontiguousarray(x, dtype=float) for x in inputs),
        rows=[log[name] for name in signals],
        step_times=step_times,
        s0=s0,
        previous=previous,
    )


# -- between trials: the laws' model terms at every sample -------------------------------------


def _rows(model: pin.Model, q: np.ndarray, x: np.ndarray, a: np.ndarray | None) -> np.ndarray | None:
    """The kernel's ``rows_call`` (None when the kernel or the model's joints are not available)."""
    module, _ = _load()
    if not has_step(module) or not supports_model(model):
        return None
    arrays = model_arrays(model)
    arrays.pop("njoints")
    args = [np.ascontiguousarray(y, dtype=float) for y in (q, x)]
    return np.asarray(
        module.rows_call(**arrays, q=args[0], x=args[1], a=None if a is None else np.ascontiguousarray(a, dtype=float))
    )


def mass_times_rows(model: pin.Model, q: np.ndarray, x: np.ndarray) -> np.ndarray:
    """M(q_i)·x_i for every row (rows × n) [N·m]: one kernel call, or Pinocchio row by row without the kernel."""
    out = _rows(model, q, x, None)
    if out is not None:
        return out
    data = model.createData()
    out = np.empty_like(np.asarray(x, dtype=float))
    for i, (qi, xi) in enumerate(zip(q, x)):
        m = pin.crba(model, data, qi)
        out[i] = (np.triu(m) + np.triu(m, 1).T) @ xi
    return out


def inverse_dynamics_rows(model: pin.Model, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """RNEA(q_i, q̇_i, q̈_i) for every row (rows × n) [N·m]: one kernel call, or Pinocchio row by row without it."""
    out = _rows(model, q, v, a)
    if out is not None:
        return out
    data = model.createData()
    return np.array([pin.rnea(model, data, qi, vi, ai) for qi, vi, ai in zip(q, v, a)], dtype=float).reshape(
        np.shape(a)
    )


def mu_rows(law: Any, model: pin.Model, q: np.ndarray) -> np.ndarray | None:
    """μ_i = eig(M(q_i)⁻¹·R) at every row (rows × n, ascending) in one kernel call, as the trial engines form it.

    None when the law's ρ is not a function of μ (``law.rho_root()`` is None), or the kernel (or its
    batch) is not available: the caller then forms μ from the stacked M(q_i)
    (:func:`~pdtilc_pin.laws.base.eigenvalues_minv_times`).
    """
    root = law.rho_root()
    module, _ = _load()
    if root is None or not has_step(module) or not supports_model(model):
        return None
    n = model.nv
    zero = np.zeros((n, n))
    form = module.Form(Gs=zero, Gr=zero, Gp=zero, Gd=zero, K=zero, Cp=zero, Cd=zero, model=False, rho_root=root)
    arrays = model_arrays(model)
    arrays.pop("njoints")
    return np.asarray(module.mu_rows(**arrays, form=form, q=np.ascontiguousarray(q, dtype=float)))


def _register_linearisation() -> None:
    """Hand this adapter to :mod:`pdtilc_pin.linearise` (below it in the layers), its compiled backend."""
    import sys

    from . import linearise

    linearise.set_compiled_backend(sys.modules[__name__])


_register_linearisation()
