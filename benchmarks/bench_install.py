"""The README's two installs in sequence in a fresh virtual environment: one compile, then a cache hit.

Run: ``python benchmarks/bench_install.py`` (about 3 minutes on 2 cores; needs the package index).
A copy of the working tree (``git ls-files``, as a fresh clone) goes into a temporary folder with a
new venv and an empty build cache (``XDG_CACHE_HOME`` there); then

1. ``pip install -v .``                     (the first README command's install)
2. ``pip install -v -e ".[test,mujoco]"``   (the second README command's install)

each timed (wall) with the peak resident memory of the process tree (``/usr/bin/time -v``, when
present), and its log searched for setup.py's "compiling the kernel" / "reused from the build cache"
lines. The pytest and ``pdtilc paper`` halves of the commands are not run. Writes
benchmarks/install.json.
"""

from __future__ import annotations

import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INSTALLS = [
    ("pip install .", ["install", "-v", "."]),
    ('pip install -e ".[test,mujoco]"', ["install", "-v", "-e", ".[test,mujoco]"]),
]


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main() -> None:
    work = Path(tempfile.mkdtemp(prefix="pdtilc-install-"))
    src = work / "clone"
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in filter(None, files.decode().split("\0")):
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PDTILC_BUILD_CACHE")}
    env["XDG_CACHE_HOME"] = str(work / "cache")
    subprocess.run([sys.executable, "-m", "venv", str(work / "venv")], check=True)
    py = str(work / "venv" / "bin" / "python")
    env["PATH"] = f"{work / 'venv' / 'bin'}:{env['PATH']}"
    subprocess.run([py, "-m", "pip", "install", "--quiet", "--upgrade", "pip"], check=True, env=env)
    timer = shutil.which("time") and Path("/usr/bin/time").exists()
    steps = []
    for label, args in INSTALLS:
        log = work / f"{len(steps) + 1}.log"
        stats = work / f"{len(steps) + 1}.time"
        cmd = [py, "-m", "pip", *args]
        if timer:
            cmd = ["/usr/bin/time", "-v", "-o", str(stats), *cmd]
        load = _load()
        start = time.perf_counter()
        with log.open("w") as out:
            subprocess.run(cmd, cwd=src, env=env, stdout=out, stderr=subprocess.STDOUT, check=True)
        wall = time.perf_counter() - start
        text = log.read_text(errors="replace")
        peak = None
        if timer:
            found = re.search(r"Maximum resident set size \(kbytes\): (\d+)", stats.read_text())
            peak = round(int(found.group(1)) / 1024**2, 2) if found else None
        lines = [ln.strip() for ln in text.splitlines() if "pdtilc_pin: " in ln and "kernel" in ln]
        steps.append(
            {
                "command": label,
                "wall_s": round(wall, 1),
                "peak_rss_gb_largest_process": peak,
                "compiled": any("compiling the kernel" in ln for ln in lines),
                "reused_from_cache": any("reused from the build cache" in ln for ln in lines),
                "log_lines": lines,
                "load_before": load,
            }
        )
        print(json.dumps(steps[-1], ensure_ascii=False))
    check = subprocess.run(
        [py, "-c", "import pdtilc_pin.kernel as k; k.load_kernel(); print(k.kernel_status())"],
        cwd=work,
        env={**env, "PDTILC_REQUIRE_KERNEL": "1"},
        capture_output=True,
        text=True,
    )
    result = {
        "what": "the README's two installs in sequence, fresh venv, empty build cache (pytest / paper not run)",
        "command": "python benchmarks/bench_install.py",
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "installs": steps,
        "kernel_after_second_install": check.stdout.strip() or check.stderr.strip()[-300:],
        "load_after": _load(),
        "note": "wall times include downloading/installing the dependencies (pip cache warm); "
        "the machine was shared with other jobs: see load",
    }
    (ROOT / "benchmarks" / "install.json").write_text(json.dumps(result, indent=2, ensure_ascii=False) + "\n")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
