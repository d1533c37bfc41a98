"""UR5 learning a waypoint move (four poses in 6 s, at rest at both ends).

Run: `python examples/ur5_waypoints.py` (full) or `python examples/ur5_waypoints.py --short` (CI).
The experiment is described by `examples/ur5_waypoints.toml`; `pdtilc run examples/ur5_waypoints.toml` does the same.
"""

from __future__ import annotations

import sys

from _common import run_example


def main(argv: list[str] | None = None) -> int:
    """Run the example (see the module docstring)."""
    return run_example("ur5_waypoints.toml", __doc__.splitlines()[0], argv, short={"trials": 3, "duration": 4.0})


if __name__ == "__main__":
    sys.exit(main())
