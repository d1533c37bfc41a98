"""The compiled trial kernel: the RK4 loop of :mod:`pdtilc_pin.sim` in C++ over Pinocchio.

Built at install time against pip's ``pin`` headers (see setup.py) as a pybind11 extension
whose arguments are typed and shape-checked. The model is handed over joint by joint (type,
axis, placement, inertia), so the C++ side runs on the very model the Python side loaded,
reduced models and gravity included. When the kernel is missing or fails its self-check,
callers fall back to the numpy simulator, which computes the same thing (set
``PDTILC_REQUIRE_KERNEL=1`` to make that an error, as CI does).
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .exceptions import KernelUnavailableError, PdtilcWarning

__all__ = ["build_kernel", "kernel_status", "load_kernel", "model_arrays", "supports_model"]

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
"""Pinocchio joint types the kernel rebuilds → their codes in trial_kernel.cpp."""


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
    """Compare one crba + nonLinearEffects of the kernel with Python's Pinocchio."""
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
