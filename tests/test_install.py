"""A plain, non-editable install run from another folder still finds the shipped URDF."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_non_editable_install_loads_two_link(tmp_path):
    target = tmp_path / "site"
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(target), str(ROOT)]
    if all(importlib.util.find_spec(m) is not None for m in ("setuptools", "wheel")):
        cmd.insert(4, "--no-build-isolation")
    # The compiled kernel is not what this test is about, and its build takes a minute.
    build_env = {**os.environ, "PDTILC_NO_KERNEL": "1"}
    subprocess.run(cmd, check=True, cwd=tmp_path, capture_output=True, timeout=300, env=build_env)
    assert (target / "pdtilc_pin" / "urdf" / "two_link_arm.urdf").is_file()
    assert (target / "pdtilc_pin" / "py.typed").is_file()  # PEP 561: the type hints ship
    # One source for the version: the wheel's metadata is __version__ of the package.
    from pdtilc_pin import __version__

    (dist_info,) = target.glob("pdtilc_pin-*.dist-info")
    metadata = (dist_info / "METADATA").read_text(encoding="utf-8")
    assert f"\nVersion: {__version__}\n" in metadata
    assert "Requires-Dist: Pillow" in metadata and "Requires-Dist: u-msgpack-python" in metadata
    script = (
        "import pdtilc_pin, pathlib; "
        "r = pdtilc_pin.load_robot('two_link'); "
        "print(pathlib.Path(pdtilc_pin.__file__).parent); print(r.urdf_path); print(r.total_mass)"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(target)
    out = subprocess.run(
        [sys.executable, "-c", script], check=True, cwd=tmp_path, capture_output=True, text=True, env=env
    ).stdout.split("\n")
    assert Path(out[0]).is_relative_to(target), out
    assert Path(out[1]).is_relative_to(target), out
    assert float(out[2]) == 15.0
