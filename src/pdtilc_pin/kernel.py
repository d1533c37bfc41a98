"""The compiled trial kernel: the RK4 loop of :mod:`pdtilc_pin.simulate` in C++ over Pinocchio.

Built at install time against pip's ``pin`` headers (see setup.py) and called through
ctypes. The model is handed over joint by joint (type, axis, placement, inertia), so
the C++ side runs on the very model the Python side loaded, reduced models and
gravity included. When the kernel is missing or fails its self-check, callers fall
back to the pure Python simulator, which computes the same thing.
"""

from __future__ import annotations

import ctypes
import functools
import importlib.machinery
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from .exceptions import PdtilcWarning

if TYPE_CHECKING:
    from .surface import PredefinedTimeSurface

__all__ = ["kernel_status", "load_kernel", "model_arrays", "supports_model"]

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

_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)
_MODEL_ARGS: list[Any] = [ctypes.c_int, _I, _I, _D, _D, _D, _D]


def _library_path() -> Path | None:
    here = Path(__file__).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = here / f"_trial_kernel{suffix}"
        if candidate.is_file():
            return candidate
    return None


@functools.lru_cache(maxsize=1)
def _load() -> tuple[ctypes.CDLL | None, str]:
    path = _library_path()
    if path is None:
        return None, "the compiled kernel was not built at install time"
    # The kernel needs libpinocchio_default from the pin that is imported here; loading it
    # by absolute path first makes the dynamic loader reuse it whatever the kernel's RUNPATH.
    pin_lib = Path(pin.__file__).resolve().parents[3] / "libpinocchio_default.so"
    try:
        if pin_lib.is_file():
            ctypes.CDLL(str(pin_lib), mode=ctypes.RTLD_GLOBAL)
        lib = ctypes.CDLL(str(path))
    except OSError as err:
        return None, f"the compiled kernel {path.name} does not load ({err})"
    lib.pdtilc_run_trial.restype = ctypes.c_int
    # model, n, steps, dt, 9 input arrays, 6 surface scalars, x0, bound, 10 output arrays
    lib.pdtilc_run_trial.argtypes = [
        *_MODEL_ARGS, ctypes.c_int, ctypes.c_int, ctypes.c_double, *[_D] * 9, *[ctypes.c_double] * 6,
        _D, ctypes.c_double, *[_D] * 10,
    ]  # fmt: skip
    lib.pdtilc_bare_calls.restype = ctypes.c_double
    lib.pdtilc_bare_calls.argtypes = [*_MODEL_ARGS, ctypes.c_int, _D, _D, ctypes.c_int]
    reason = _self_check(lib)
    return (lib, "") if reason is None else (None, reason)


def _self_check(lib: ctypes.CDLL) -> str | None:
    """Compare one crba + nonLinearEffects of the kernel with Python's Pinocchio."""
    model = pin.buildSampleModelManipulator()
    if not supports_model(model):
        return None
    q = np.linspace(0.1, 0.7, model.nq)
    v = np.linspace(-0.5, 0.5, model.nv)
    arrays = model_arrays(model)
    got = lib.pdtilc_bare_calls(*_model_call_args(arrays), model.nv, _ptr(q), _ptr(v), 1)
    q1 = q.copy()
    q1[0] += 1e-9
    data = model.createData()
    want = pin.crba(model, data, q1)[0, 0] + pin.nonLinearEffects(model, data, q1, v)[0]
    if not np.isclose(got, want, rtol=1e-10, atol=1e-12):
        return f"the compiled kernel disagrees with Python's Pinocchio ({got!r} != {want!r}); ABI mismatch?"
    return None


def load_kernel() -> ctypes.CDLL | None:
    """The loaded kernel, or None (with a one-time :class:`PdtilcWarning` saying why)."""
    lib, reason = _load()
    if lib is None:
        _warn_once(reason)
    return lib


def kernel_status() -> str:
    """'compiled' or the reason the Python simulator is used."""
    lib, reason = _load()
    return "compiled" if lib is not None else reason


@functools.lru_cache(maxsize=1)
def _warn_once(reason: str) -> None:
    warnings.warn(
        PdtilcWarning(f"pdtilc_pin: {reason}; using the pure Python simulator (same results, about 40× slower)"),
        stacklevel=3,
    )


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


def _ptr(arr: np.ndarray) -> Any:
    if arr.dtype == np.intc:
        return arr.ctypes.data_as(_I)
    return arr.ctypes.data_as(_D)


def _model_call_args(arrays: dict[str, np.ndarray]) -> list[object]:
    return [
        int(arrays["njoints"]),
        _ptr(arrays["parents"]),
        _ptr(arrays["types"]),
        _ptr(arrays["axes"]),
        _ptr(arrays["placements"]),
        _ptr(arrays["inertias"]),
        _ptr(arrays["gravity"]),
    ]


def run_trial_kernel(
    lib: ctypes.CDLL,
    arrays: dict[str, np.ndarray],
    *,
    n: int,
    steps: int,
    dt: float,
    qd: np.ndarray,
    vd: np.ndarray,
    ad: np.ndarray,
    decay: np.ndarray,
    u_half: np.ndarray,
    d_half: np.ndarray,
    H1: np.ndarray,
    H2: np.ndarray,
    surface: PredefinedTimeSurface,
    x0: np.ndarray,
    bound: float,
) -> tuple[int, float, dict[str, np.ndarray]]:
    """Run one trial in C++; returns (status, fail_time, arrays on the sample grid).

    status: 0 done, 1 diverged at fail_time, 2 M − H2 singular at fail_time. The kernel
    computes S0 itself (returned as ``out["s0"]``) so that S(0) = 0 exactly.
    """
    s0_out = np.zeros(n)
    inputs = [np.ascontiguousarray(x, dtype=float) for x in (qd, vd, ad, decay, u_half, d_half, s0_out, H1, H2, x0)]
    inputs[6] = s0_out  # written by the kernel
    out: dict[str, np.ndarray] = {
        name: np.zeros((steps + 1, n)) for name in ("q", "v", "qdd", "u", "e", "edot", "s", "sdot")
    }
    mass = np.zeros((steps + 1, n, n))
    fail = np.zeros(1)
    status = lib.pdtilc_run_trial(
        *_model_call_args(arrays),
        n,
        steps,
        dt,
        *(_ptr(x) for x in inputs[:9]),
        surface.c,
        surface.a,
        surface.b,
        surface.lam,
        surface.alpha,
        surface.eps,
        _ptr(inputs[9]),
        bound,
        *(_ptr(out[k]) for k in ("q", "v", "qdd", "u", "e", "edot", "s", "sdot")),
        _ptr(mass),
        _ptr(fail),
    )
    out["mass"] = mass
    out["s0"] = s0_out
    return int(status), float(fail[0]), out
