"""setup.py's kernel build cache: the key follows the sources and flags, a hit copies instead of compiling."""

from __future__ import annotations

import shutil
import types
from pathlib import Path

import pytest
import setuptools
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parents[1]


def _load_setup(monkeypatch, root: Path) -> dict:
    """setup.py's namespace, with setuptools.setup a no-op (nothing is built)."""
    monkeypatch.setattr(setuptools, "setup", lambda **kw: None)
    namespace = {"__name__": "setup_under_test", "__file__": str(root / "setup.py")}
    exec(compile((root / "setup.py").read_text(encoding="utf-8"), str(root / "setup.py"), "exec"), namespace)
    return namespace


@pytest.fixture
def tree(tmp_path):
    """A copy of setup.py and the kernel sources (the key reads them)."""
    root = tmp_path / "repo"
    shutil.copytree(ROOT / "src" / "pdtilc_pin" / "_kernel", root / "src" / "pdtilc_pin" / "_kernel")
    shutil.copy(ROOT / "setup.py", root / "setup.py")
    return root


def _ext(ns: dict):
    prefix = ns["_cmeel_prefix"]()
    if prefix is None:
        pytest.skip("Pinocchio's headers (pip's pin) are not importable here")
    return ns["_kernel_extension"](prefix)


def test_cache_folder_follows_the_environment(monkeypatch, tree, tmp_path):
    monkeypatch.delenv("PDTILC_NO_KERNEL", raising=False)
    ns = _load_setup(monkeypatch, tree)
    monkeypatch.setenv("PDTILC_BUILD_CACHE", str(tmp_path / "explicit"))
    assert ns["_build_cache_dir"]() == tmp_path / "explicit"
    monkeypatch.setenv("PDTILC_BUILD_CACHE", "off")
    assert ns["_build_cache_dir"]() is None
    monkeypatch.delenv("PDTILC_BUILD_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert ns["_build_cache_dir"]() == tmp_path / "xdg" / "pdtilc_pin"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert ns["_build_cache_dir"]() == tmp_path / "home" / ".cache" / "pdtilc_pin"


def test_key_changes_with_a_source_a_flag_or_the_compiler(monkeypatch, tree):
    monkeypatch.delenv("PDTILC_NO_KERNEL", raising=False)
    ns = _load_setup(monkeypatch, tree)
    ext = _ext(ns)
    key = ns["_kernel_key"](ext, ["c++"])
    assert key == ns["_kernel_key"](ext, ["c++"])  # deterministic
    assert key != ns["_kernel_key"](ext, ["clang++"])
    ext.extra_compile_args = [*ext.extra_compile_args, "-O3"]
    flagged = ns["_kernel_key"](ext, ["c++"])
    assert flagged != key
    engine = tree / "src" / "pdtilc_pin" / "_kernel" / "engine.cpp"
    engine.write_text(engine.read_text(encoding="utf-8") + "\n// changed\n", encoding="utf-8")
    assert ns["_kernel_key"](ext, ["c++"]) != flagged


def test_a_cache_hit_copies_and_does_not_compile(monkeypatch, tree, tmp_path, capsys):
    monkeypatch.delenv("PDTILC_NO_KERNEL", raising=False)
    monkeypatch.setenv("PDTILC_BUILD_CACHE", str(tmp_path / "cache"))
    ns = _load_setup(monkeypatch, tree)
    ext = _ext(ns)
    cmd = object.__new__(ns["OptionalBuildExt"])
    cmd.compiler = types.SimpleNamespace(compiler_so=["c++", "-O2"])
    dest = tmp_path / "build" / "_trial_kernel.so"
    cmd.get_ext_fullpath = lambda name: str(dest)
    compiled: list[str] = []

    def fake_compile(self, extension):  # stands for the 80 s compile: writes the "library"
        compiled.append(extension.name)
        Path(self.get_ext_fullpath(extension.name)).parent.mkdir(parents=True, exist_ok=True)
        Path(self.get_ext_fullpath(extension.name)).write_bytes(b"kernel bytes")

    monkeypatch.setattr(build_ext, "build_extension", fake_compile)
    cmd.build_extension(ext)  # miss: compiles and fills the cache
    assert compiled == ["pdtilc_pin._trial_kernel"]
    (cached,) = (tmp_path / "cache").iterdir()
    assert cached.read_bytes() == b"kernel bytes" and ns["_kernel_key"](ext, ["c++", "-O2"]) in cached.name
    dest.unlink()
    cmd.build_extension(ext)  # hit: copied, not compiled
    assert compiled == ["pdtilc_pin._trial_kernel"]
    assert dest.read_bytes() == b"kernel bytes"
    assert "reused from the build cache" in capsys.readouterr().out
    monkeypatch.setenv("PDTILC_BUILD_CACHE", "off")  # off: always compiles
    cmd.build_extension(ext)
    assert len(compiled) == 2
