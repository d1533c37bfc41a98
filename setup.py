"""Build the optional compiled trial kernel against pip's Pinocchio (``pin``) headers.

Everything else about the package lives in pyproject.toml. The kernel is a pybind11
extension (typed, shape-checked arguments; the GIL released during a trial), built
without debug information and stripped. It is optional: when its build fails the install
goes on and pdtilc_pin falls back to its numpy simulator (same results, slower), saying
so at run time; set ``PDTILC_REQUIRE_KERNEL=1`` to make a failed build an error instead.

One compile per machine: a built kernel is kept in a build cache and copied, not compiled
again, by the next install whose key matches (``pip install .`` then ``pip install -e .``).
The key is a SHA-256 of the kernel's sources and headers, the compile and link flags, the
compile and link commands (CFLAGS, CPPFLAGS and LDFLAGS included), the library folders, the
compiler's ``--version``, the Pinocchio (``pin``), ``cmeel-eigen`` and pybind11 versions,
Pinocchio's ``config.hpp`` and the Python version and extension suffix. The cache folder is
``$PDTILC_BUILD_CACHE`` if set, else ``$XDG_CACHE_HOME/pdtilc_pin``, else ``~/.cache/pdtilc_pin``;
``PDTILC_BUILD_CACHE=off`` turns the cache off.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
from importlib import metadata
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


HERE = Path(__file__).resolve().parent
KERNEL_DIR = HERE / "src" / "pdtilc_pin" / "_kernel"


def _build_cache_dir() -> Path | None:
    """The kernel build cache folder, or None when ``PDTILC_BUILD_CACHE=off``."""
    explicit = os.environ.get("PDTILC_BUILD_CACHE")
    if explicit is not None and explicit.strip().lower() in ("off", "0", "no", "false", ""):
        return None
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "pdtilc_pin"


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


def _kernel_key(ext: Extension, compiler_cmd: list[str]) -> str:
    """SHA-256 over everything that changes the compiled kernel (see the module docstring)."""
    import pybind11

    digest = hashlib.sha256()

    def add(label: str, value: str | bytes) -> None:
        data = value if isinstance(value, bytes) else value.encode()
        digest.update(f"{label}:{len(data)}:".encode() + data)

    for path in sorted(KERNEL_DIR.glob("*.[ch]pp")) + [HERE / "setup.py"]:
        add(path.name, path.read_bytes())
    add(
        "flags",
        repr(
            (
                ext.extra_compile_args,
                ext.extra_link_args,
                ext.define_macros,
                ext.libraries,
                ext.library_dirs,
                ext.runtime_library_dirs,
            )
        ),
    )
    add("compiler", repr(compiler_cmd))
    try:
        version = subprocess.run(
            [compiler_cmd[0], "--version"], capture_output=True, text=True, timeout=30, check=False
        ).stdout
    except (OSError, subprocess.SubprocessError, IndexError):
        version = "unknown"
    add("compiler-version", version)
    add("versions", repr((_version("pin"), _version("cmeel-eigen"), pybind11.__version__)))
    for include in ext.include_dirs:
        config = Path(include) / "pinocchio" / "config.hpp"
        if config.is_file():
            add("pinocchio-config", config.read_bytes())
    add("python", repr((sys.version, sys.platform, sysconfig.get_config_var("EXT_SUFFIX"))))
    return digest.hexdigest()[:32]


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
        """Copy the kernel from the build cache, or build it (and cache it), or explain why not."""
        try:
            self._cached_build(ext)
        except Exception as err:  # noqa: BLE001
            if REQUIRED:
                raise
            print(f"pdtilc_pin: compiled kernel not built ({err}); the numpy simulator will be used")

    def _cached_build(self, ext: Extension) -> None:
        dest = Path(self.get_ext_fullpath(ext.name))
        cache = _build_cache_dir()
        if cache is None:
            super().build_extension(ext)
            return
        # The compile and the link command (CFLAGS, CPPFLAGS and LDFLAGS are in them).
        compiler_cmd = list(getattr(self.compiler, "compiler_so", None) or []) + list(
            getattr(self.compiler, "linker_so", None) or []
        )
        key = _kernel_key(ext, compiler_cmd)
        cached = cache / f"_trial_kernel-{key}{sysconfig.get_config_var('EXT_SUFFIX') or '.so'}"
        if cached.is_file():
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(cached, dest)
            print(f"pdtilc_pin: compiled kernel reused from the build cache {cached} (not compiled again)")
            return
        print(f"pdtilc_pin: compiling the kernel (about 1.5 minutes on 2 cores); it will be cached as {cached}")
        super().build_extension(ext)
        try:  # a cache that cannot be written only costs the next install a compile
            cache.mkdir(parents=True, exist_ok=True)
            partial = cached.with_name(f"{cached.name}.{os.getpid()}.partial")
            shutil.copyfile(dest, partial)
            os.replace(partial, cached)
        except OSError as err:
            print(f"pdtilc_pin: the build cache {cache} is not writable ({err}); the kernel was not cached")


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
