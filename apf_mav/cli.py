"""The ``apf-mav`` command line.

Exit status: 0 success, 1 mission failed, 2 bad input (one line on stderr, no traceback).
Heavy modules (matplotlib, filterpy/scipy, pymavlink) are imported only by the
subcommands that use them, so ``apf-mav --help`` starts fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .errors import InputError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="apf-mav",
        description="Artificial Potential Field guidance for fixed-wing UAVs (offline simulation and MAVLink).",
    )
    p.add_argument("--version", action="version", version=f"apf-mav {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser(
        "sim",
        help="fly a scenario offline (guidance + the paper's plant in one process)",
        description="Fly a scenario offline and write trajectory.csv and summary.json.",
    )
    sim.add_argument("scenario", metavar="SCENARIO", help="a built-in name (paper-figure8, "
                     "paper-figure8-hemisphere) or a scenario TOML file")  # fmt: skip
    sim.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="output directory (default: runs/<scenario name>)")  # fmt: skip
    sim.add_argument("--airframe", default=None, metavar="FILE", help="airframe TOML file (or built-in name)")
    sim.add_argument("--plot", action="store_true", help="also write the paper's figures as PNG (needs matplotlib)")
    sim.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def _print_summary(summary: dict, out_dir: Path) -> None:  # type: ignore[type-arg]
    verdict = "SUCCESS" if summary["success"] else "FAILED"
    print(f"{summary['scenario']}: {verdict} in {summary['flight_time_s']:.1f} s, "
          f"path {summary['path_length_m']:.0f} m, "
          f"{summary['waypoints_reached']}/{len(summary['waypoints'])} waypoints")  # fmt: skip
    for w in summary["waypoints"]:
        closest = w["closest_approach_m"]
        when = f"t={w['time_s']:.1f} s" if w["time_s"] is not None else "not reached"
        miss = f"{closest:.2f} m" if closest is not None else "-"
        print(
            f"  wp {w['index'] + 1} ({w['north_m']:.0f}, {w['east_m']:.0f}, {w['alt_m']:.0f}): {when}, closest {miss}"
        )
    for o in summary["obstacles"]:
        print(f"  {o['name']}: min clearance {o['min_clearance_m']:.2f} m at t={o['time_s']:.1f} s")
    sp = summary["speed_mps"]
    print(f"  speed {sp['min']:.2f}..{sp['max']:.2f} m/s, min altitude {summary['min_alt_m']:.2f} m")
    for f in summary["failures"]:
        print(f"  failure: {f}")
    print(f"  wrote {out_dir}")


def _cmd_sim(args: argparse.Namespace) -> int:
    from .scenario import load_scenario
    from .sim import run, write_outputs

    sc = load_scenario(args.scenario, airframe=args.airframe)
    out_dir = args.out if args.out is not None else Path("runs") / sc.name
    result = run(sc)
    write_outputs(result, out_dir)
    if args.plot:
        from .plots import plot_trajectory

        plot_trajectory(result.rows, out_dir, airframe=sc.airframe, mission=sc.mission, obstacles=sc.obstacles,
                        title=sc.name)  # fmt: skip
    if not args.quiet:
        _print_summary(result.summary, out_dir)
    return 0 if result.summary["success"] else 1


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "sim":
            return _cmd_sim(args)
    except InputError as exc:
        print(f"apf-mav: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # e.g. matplotlib missing for --plot
        print(f"apf-mav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("apf-mav: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
