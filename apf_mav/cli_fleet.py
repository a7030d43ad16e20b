"""The fleet parts of the ``apf-mav`` command line (issue 14): ``sim`` and ``sitl`` of a fleet file, and
``fly --mission FLEET --target-system 1,2,3``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .errors import InputError
from .options import FAULT_FLAGS, warn_feasibility


def load_fleet_args(args: argparse.Namespace) -> Any:
    from .formats.fleet import resolve_fleet

    fleet = resolve_fleet(args.scenario, airframe=args.airframe, gains=args.gains,
                          acceptance_radius_m=args.acceptance_radius)  # fmt: skip
    for v in fleet.vehicles:
        warn_feasibility(v.scenario, args.quiet)
    return fleet


def fleet_outputs(args: argparse.Namespace, result: Any, out_dir: Path, title: str) -> int:
    """Write a fleet run's figures (``--plot``) and print its summary; the exit status."""
    from .formats.fleet_report import print_fleet_summary

    fleet = result.fleet
    if args.plot:
        from .plots import plot_fleet

        plot_fleet(result.rows, {v.name: v.scenario.mission for v in fleet.vehicles}, out_dir,
                   obstacles=fleet.obstacles, intruders=fleet.intruders, separation_m=fleet.separation_m,
                   closest=result.summary["closest"], title=title)  # fmt: skip
    if not args.quiet:
        print_fleet_summary(result.summary, out_dir)
    return 0 if result.summary["success"] else 1


def cmd_sim_fleet(args: argparse.Namespace) -> int:
    from .drivers.fleet_sim import run_fleet, write_fleet_outputs

    fleet = load_fleet_args(args)
    out_dir = args.out if args.out is not None else Path("runs") / fleet.name
    result = run_fleet(fleet)
    write_fleet_outputs(result, out_dir)
    return fleet_outputs(args, result, out_dir, fleet.name)


def target_systems(text: str | None) -> list[int]:
    """``--target-system N[,M...]``: the system ids, each 1..255, no repeats (empty: not given)."""
    if text is None:
        return []
    ids = []
    for part in text.split(","):
        if not part.strip().isdigit() or not 1 <= int(part) <= 255:
            raise InputError("--target-system", f"must be system ids 1..255, comma-separated, got {text!r}")
        ids.append(int(part))
    if len(set(ids)) != len(ids):
        raise InputError("--target-system", f"names a vehicle twice: {text!r}")
    return ids


def fleet_configs(args: argparse.Namespace, targets: list[int]) -> list[Any]:
    """``fly --mission FLEET --target-system 1,2,3``: one session per vehicle, each its [[vehicle]] entry."""
    from .drivers.fleet_sitl import vehicle_session_config
    from .formats.fleet import is_fleet, resolve_fleet

    if not is_fleet(args.mission):
        raise InputError("--target-system", "several vehicles fly a fleet --mission (a [[vehicle]] per system id)")
    if not targets:
        raise InputError("--mission", "a fleet file: say which vehicles with --target-system N[,M...]")
    for flag in ("obstacles", "sysid", "airframe"):
        if getattr(args, flag) is not None:
            raise InputError(f"--{flag}", "not with a fleet --mission (each vehicle's comes from its entry)")
    fleet = resolve_fleet(args.mission, gains=args.gains, acceptance_radius_m=args.acceptance_radius)
    by_id = {v.system_id: v for v in fleet.vehicles}
    cfgs = []
    for k in targets:
        if k not in by_id:
            raise InputError("--target-system", f"the fleet {fleet.name} has no vehicle with system id {k}")
        how: dict[str, Any] = dict(
            upload=args.upload, autopilot=args.autopilot, engage=args.engage, resume=args.resume, rate_hz=args.rate,
            on_exit=args.on_exit, compid=args.compid, wait_s=args.wait_s, max_flight_s=args.max_flight_s,
            estimator=args.estimator, telemetry_timeout_s=args.telemetry_timeout,
            heartbeat_timeout_s=args.heartbeat_timeout, atmosphere=args.atmosphere,
        )  # fmt: skip
        if args.separation is not None:
            how["separation_m"] = args.separation
        cfgs.append(vehicle_session_config(fleet, by_id[k], args.connect, **how))
    return cfgs


def cmd_sitl_fleet(args: argparse.Namespace, fleet: Any) -> int:
    from .drivers.fleet_sitl import run_fleet_sitl

    for flag in ("ardupilot", "alt_offset", "speedup", "resume", "signing_key", "plant_airframe", *FAULT_FLAGS):
        if getattr(args, flag) not in (None, False):
            raise InputError(f"--{flag.replace('_', '-')}", "is for a single aircraft; a fleet (or traffic) flies the "
                             "bundled plant in lockstep")  # fmt: skip
    if args.autopilot != "ardupilot":
        raise InputError("--autopilot", "a fleet flies the plant's ArduPlane face so far")
    out_dir = args.out if args.out is not None else Path("runs") / f"{fleet.name}-sitl"
    result = run_fleet_sitl(fleet, out_dir, bridges=args.bridges, status=not args.quiet)
    return fleet_outputs(args, result, out_dir, f"{fleet.name} (SITL)")
