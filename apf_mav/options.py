"""Command-line options shared by several subcommands (``apf_mav.cli`` and the drivers' own parsers)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

FAULT_FLAGS = ("loss", "latency_ms", "jitter_ms", "gps_glitch", "blackout", "seed")  # sitl: passed to sitl-plant


def add_guidance_options(p: argparse.ArgumentParser) -> None:
    """``--gains FILE`` and ``--acceptance-radius M``: the same on sim, sitl, fly and replay."""
    p.add_argument("--gains", default=None, metavar="FILE",
                   help="a TOML file with a [gains] table (any field of apf_mav.core.gains.Gains; a scenario file "
                   "works); unknown keys are refused")  # fmt: skip
    p.add_argument("--acceptance-radius", type=float, default=None, metavar="M",
                   help="acceptance radius of waypoints without their own (NAV_WAYPOINT param 2)")  # fmt: skip


def warn_feasibility(sc: Any, quiet: bool) -> None:
    """The pre-flight feasibility check's findings on a scenario, one warning line each (stderr)."""
    from .formats.scenario import check_scenario

    for finding in check_scenario(sc):
        if not quiet:
            print(f"apf-mav: warning: {finding}", file=sys.stderr)
