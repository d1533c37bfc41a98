"""Every example script runs in its short mode (as CI does) and writes its report."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py") if not p.name.startswith("_"))


def test_every_example_has_a_config():
    assert set(SCRIPTS) == {"two_link.py", "ur5.py", "panda.py", "three_dof.py", "ur5_csv.py", "ur5_waypoints.py"}
    for script in SCRIPTS:
        assert (EXAMPLES / script.replace(".py", ".toml")).is_file()
        assert 'if __name__ == "__main__":' in (EXAMPLES / script).read_text()


@pytest.mark.parametrize("script", SCRIPTS)
def test_example_runs_short(script, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--short", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "REPORT.md").is_file() and (out / "run" / "metrics.json").is_file()
    assert "max ρ" in proc.stdout
