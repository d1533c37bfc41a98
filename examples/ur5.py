"""UR5 learning a default trajectory from random initial states.

Run: `python examples/ur5.py` (full) or `python examples/ur5.py --short` (CI).
The experiment is described by `examples/ur5.toml`; `pdtilc run examples/ur5.toml` does the same.
"""

from __future__ import annotations

import sys

from _common import run_example


def main(argv: list[str] | None = None) -> int:
    """Run the example (see the module docstring)."""
    return run_example("ur5.toml", __doc__.splitlines()[0], argv, short={"trials": 3, "duration": 4.0})


if __name__ == "__main__":
    sys.exit(main())
