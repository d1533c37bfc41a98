"""The paper's 2-DOF arm with the paper's disturbance (Case 2).

Run: `python examples/two_link.py` (full) or `python examples/two_link.py --short` (CI).
The experiment is described by `examples/two_link.toml`; `pdtilc run examples/two_link.toml` does the same.
"""

from __future__ import annotations

import sys

from _common import run_example


def main(argv: list[str] | None = None) -> int:
    """Run the example (see the module docstring)."""
    return run_example("two_link.toml", __doc__.splitlines()[0], argv, short={"trials": 3, "duration": 9.0})


if __name__ == "__main__":
    sys.exit(main())
