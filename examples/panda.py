"""Franka Panda (fingers locked) learning a default trajectory.

Run: `python examples/panda.py` (full) or `python examples/panda.py --short` (CI).
The experiment is described by `examples/panda.toml`; `pdtilc run examples/panda.toml` does the same.
"""

from __future__ import annotations

import sys

from _common import run_example


def main(argv: list[str] | None = None) -> int:
    """Run the example (see the module docstring)."""
    return run_example("panda.toml", __doc__.splitlines()[0], argv, short={"trials": 3, "duration": 5.0})


if __name__ == "__main__":
    sys.exit(main())
