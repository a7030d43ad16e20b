"""Command-line options shared by several subcommands (``apf_mav.cli`` and the drivers' own parsers)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .errors import InputError

FAULT_FLAGS = ("loss", "latency_ms", "jitter_ms", "gps_glitch", "blackout", "seed")  # sitl: passed to sitl-plant


def add_guidance_options(p: argparse.ArgumentParser, replay: bool = False) -> None:
    """``--gains FILE``, ``--acceptance-radius M`` and ``--guidance``: the same on sim, sitl, fly and replay (where
    ``--guidance`` defaults to the one that flew)."""
    p.add_argument("--gains", default=None, metavar="FILE",
                   help="a TOML file with a [gains] table (any field of apf_mav.core.gains.Gains; a scenario file "
                   "works); unknown keys are refused")  # fmt: skip
    p.add_argument("--acceptance-radius", type=float, default=None, metavar="M",
                   help="acceptance radius of waypoints without their own (NAV_WAYPOINT param 2)")  # fmt: skip
    said = "the one that flew (the flight note)" if replay else "python"
    p.add_argument("--guidance", choices=("python", "compiled"), default=None if replay else "python",
                   help=f"python: the guidance core; compiled: the same guidance compiled (some microseconds a step "
                   f"beside obstacles, where python takes hundreds; needs pip install 'apf-mav[fast]'; its commands "
                   f"differ from python's in their last bits; steps with traffic, and what it does not fly, are "
                   f"python's); default {said}")  # fmt: skip


def warn_feasibility(sc: Any, quiet: bool) -> None:
    """The pre-flight feasibility check's findings on a scenario, one warning line each (stderr)."""
    from .formats.scenario import check_scenario

    for finding in check_scenario(sc):
        if not quiet:
            print(f"apf-mav: warning: {finding}", file=sys.stderr)


def one_aircraft_guidance(args: argparse.Namespace) -> None:
    """A fleet flies the Python guidance: its aircraft are each other's traffic, whose steps the compiled guidance
    leaves to the core (:mod:`apf_mav.drivers.engines`); ``--guidance compiled`` is refused, in one line."""
    if getattr(args, "guidance", "python") == "compiled":
        raise InputError("--guidance", "compiled is for one aircraft: a fleet's aircraft are each other's traffic, "
                         "whose steps the Python guidance flies")  # fmt: skip
