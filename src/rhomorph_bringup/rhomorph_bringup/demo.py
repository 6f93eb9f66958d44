"""`make demo`: the main job on fake hardware (grows with the planner issue)."""
from __future__ import annotations

import sys


def main() -> int:
    """Bring up what exists and report it."""
    from rhomorph_msgs.action import Reconfigure  # noqa: F401 - proves the interfaces load

    print("rhomorph demo: interfaces built; the planner is not there yet, nothing to run.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
