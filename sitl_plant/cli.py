"""The ``sitl-plant`` command line (the MAVLink vehicle is being built; see the sitl-plant issue)."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    print("sitl-plant: the MAVLink vehicle is not built yet", file=sys.stderr)
    return 2
