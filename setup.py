"""Build the optional compiled trial kernel against pip's Pinocchio (``pin``) headers.

Everything else about the package lives in pyproject.toml. The kernel is a pybind11
extension (typed, shape-checked arguments; the GIL released during a trial), built
without debug information and stripped. It is optional: when its build fails the install
goes on and pdtilc_pin falls back to its numpy simulator (same results, slower), saying
so at run time; set ``PDTILC_REQUIRE_KERNEL=1`` to make a failed build an error instead.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

REQUIRED = bool(os.environ.get("PDTILC_REQUIRE_KERNEL"))


def _cmeel_prefix() -> Path | None:
    """The cmeel.prefix folder that holds Pinocchio's headers and libraries."""
    for entry in sys.path:
        prefix = Path(entry) / "cmeel.prefix"
        if (prefix / "include" / "pinocchio").is_dir():
            return prefix
    return None


class OptionalBuildExt(build_ext):
    """build_ext that warns instead of failing when the kernel cannot be compiled."""

    def run(self) -> None:
        """Build, or explain why not."""
        try:
            super().run()
        except Exception as err:  # noqa: BLE001 - any compiler failure keeps the numpy path
            if REQUIRED:
                raise
            print(f"pdtilc_pin: compiled kernel not built ({err}); the numpy simulator will be used")

    def build_extension(self, ext: Extension) -> None:
        """Build one extension, or explain why not."""
        try:
            super().build_extension(ext)
        except Exception as err:  # noqa: BLE001
            if REQUIRED:
                raise
            print(f"pdtilc_pin: compiled kernel not built ({err}); the numpy simulator will be used")


def _kernel_extension(prefix: Path) -> Extension:
    import pybind11

    return Extension(
        "pdtilc_pin._trial_kernel",
        # Four units: engine.cpp (the trial loops), step.cpp (the controller's step) and linearise.cpp
        # (∂ABA along a trial) over Pinocchio (calling the library's own instantiations of the
        # algorithms, so none is compiled here; loop.hpp holds what the loops share, model.hpp the
        # model's construction), bindings.cpp over pybind11.
        sources=[
            "src/pdtilc_pin/_kernel/engine.cpp",
            "src/pdtilc_pin/_kernel/step.cpp",
            "src/pdtilc_pin/_kernel/linearise.cpp",
            "src/pdtilc_pin/_kernel/bindings.cpp",
        ],
        depends=[
            "src/pdtilc_pin/_kernel/engine.hpp",
            "src/pdtilc_pin/_kernel/loop.hpp",
            "src/pdtilc_pin/_kernel/step.hpp",
            "src/pdtilc_pin/_kernel/surface.hpp",
            "src/pdtilc_pin/_kernel/model.hpp",
            "src/pdtilc_pin/_kernel/linearise.hpp",
        ],
        include_dirs=[pybind11.get_include(), str(prefix / "include"), str(prefix / "include" / "eigen3")],
        library_dirs=[str(prefix / "lib")],
        libraries=["pinocchio_default"],
        define_macros=[
            ("PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", None),
            ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
            ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
            ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
            ("NDEBUG", None),
        ],
        # -g0 after Python's own -g: no debug information (66 MB → about 1 MB); -s strips the rest.
        extra_compile_args=["-std=c++17", "-O2", "-g0", "-fvisibility=hidden", "-w"],
        extra_link_args=["-s"],
        # site-packages/pdtilc_pin/ → site-packages/cmeel.prefix/lib; kernel.py also preloads it.
        runtime_library_dirs=["$ORIGIN/../cmeel.prefix/lib"],
        language="c++",
    )


ext_modules = []
prefix = _cmeel_prefix()
if os.environ.get("PDTILC_NO_KERNEL"):
    print("pdtilc_pin: PDTILC_NO_KERNEL is set; the compiled kernel is not built")
elif prefix is not None:
    ext_modules.append(_kernel_extension(prefix))
elif REQUIRED:
    raise RuntimeError("PDTILC_REQUIRE_KERNEL is set but Pinocchio's headers (pip's pin) are not importable")
else:
    print("pdtilc_pin: Pinocchio headers not found at build time; the numpy simulator will be used")

setup(ext_modules=ext_modules, cmdclass={"build_ext": OptionalBuildExt})
