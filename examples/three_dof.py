"""A hand-written 3-DOF URDF arm with every default.

Run: `python examples/three_dof.py` (full) or `python examples/three_dof.py --short` (CI).
The experiment is described by `examples/three_dof.toml`; `pdtilc run examples/three_dof.toml` does the same.
"""

from __future__ import annotations

import sys

from _common import run_example


def main(argv: list[str] | None = None) -> int:
    """Run the example (see the module docstring)."""
    return run_example("three_dof.toml", __doc__.splitlines()[0], argv, short={"trials": 3, "duration": 4.0})


if __name__ == "__main__":
    sys.exit(main())
