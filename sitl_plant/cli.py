"""The ``sitl-plant`` command line: the paper's Aerosonde as a MAVLink vehicle over UDP.

``python -m sitl_plant.cli`` runs it too. Exit status: 0 when the run ends (``--duration``
or a signal), 2 on bad input (one line on stderr, never a traceback).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path
from types import FrameType

from apf_mav.errors import InputError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sitl-plant",
        description="Fly the paper's point-mass Aerosonde as an ArduPlane-like (or PX4-like) MAVLink 2 vehicle "
        "over UDP. Everything binds to and sends on 127.0.0.1 unless told otherwise.",
    )
    p.add_argument(
        "--master",
        default="udpout:127.0.0.1:14550",
        metavar="URL",
        help="main endpoint: udpout:HOST:PORT (send there) or udpin:HOST:PORT (listen there); "
        "default udpout:127.0.0.1:14550, like ArduPlane SITL; the lockstep controller lives here",
    )
    p.add_argument("--out", action="append", default=[], metavar="URL", help="another endpoint (repeatable)")
    p.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="wire conventions: ArduPlane (default) or PX4",
    )
    p.add_argument("--sysid", type=int, default=1, metavar="N", help="MAVLink system id (default 1)")
    p.add_argument(
        "--bind",
        default=None,
        metavar="ADDR",
        help="local address of udpout sockets (default 127.0.0.1 for loopback targets)",
    )
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="physics step rate (default 50 Hz)")
    p.add_argument("--speedup", type=float, default=1.0, metavar="N", help="run N times faster than real time")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="advance simulated time only as the master endpoint's controller answers",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S simulated seconds")
    p.add_argument(
        "--start",
        metavar="N,E,ALT,HDG,V",
        help="start flying level at north N, east E (m from home), ALT m above home, heading HDG deg, airspeed V m/s",
    )
    p.add_argument(
        "--start-mode",
        choices=("LOITER", "GUIDED", "AUTO", "RTL", "MANUAL"),
        default=None,
        help="the mode of an airborne start (default LOITER; GUIDED waits for SET_ATTITUDE_TARGET)",
    )
    p.add_argument(
        "--airborne",
        default=None,
        metavar="ALT",
        help="start flying level at cruise speed, ALT metres above home, armed, in LOITER",
    )
    p.add_argument(
        "--home",
        default=None,
        metavar="LAT,LON,ALT",
        help="home / local origin (default -35.363261,149.165230,584: ArduPilot's test field)",
    )
    p.add_argument("--airframe", default="aerosonde", metavar="NAME|FILE", help="airframe (default aerosonde)")
    p.add_argument("--cruise-speed", type=float, default=15.0, metavar="MPS", help="built-in autopilot airspeed")
    p.add_argument("--loiter-radius", type=float, default=60.0, metavar="M", help="LOITER/RTL circle radius")
    p.add_argument("--rtl-alt", type=float, default=100.0, metavar="M", help="RTL altitude above home")
    p.add_argument("--takeoff-alt", type=float, default=30.0, metavar="M", help="take-off altitude above home")
    p.add_argument(
        "--of-loss-timeout",
        type=float,
        default=1.0,
        metavar="S",
        help="PX4 COM_OF_LOSS_T: offboard stream loss before the failsafe (default 1.0 s)",
    )
    p.add_argument("--tlog", type=Path, default=None, metavar="FILE", help="record every packet in and out")
    p.add_argument(
        "--truth",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the true state every step as CSV (the columns of apf-mav sim)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p  # fmt: skip


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(where, f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise InputError(where, f"must be finite, got {text!r}")
    return value


def _home(text: str | None):  # type: ignore[no-untyped-def]
    from apf_mav.geo import GeoOrigin

    from .vehicle import DEFAULT_HOME

    if text is None:
        return DEFAULT_HOME
    parts = text.split(",")
    if len(parts) != 3:
        raise InputError("--home", f"expected LAT,LON,ALT, got {text!r}")
    lat, lon, alt = (_number(x, "--home") for x in parts)
    if not (-90 < lat < 90 and -180 <= lon <= 180):
        raise InputError("--home", f"latitude must be in (-90, 90) and longitude in [-180, 180], got {text!r}")
    return GeoOrigin(lat, lon, alt)


def _stop(signum: int, frame: FrameType | None) -> None:
    from .vehicle import Stop

    raise Stop()


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        from apf_mav.airframe import load_airframe

        from .autopilot import AutopilotConfig
        from .vehicle import Stop, Vehicle, VehicleConfig, log, parse_endpoint

        airborne = None
        if args.airborne is not None:
            airborne = _number(args.airborne, "--airborne")
            if airborne <= 0:
                raise InputError("--airborne", f"must be a positive altitude in metres, got {args.airborne!r}")
        start = None
        if args.start is not None:
            parts = args.start.split(",")
            if len(parts) != 5:
                raise InputError("--start", f"expected N,E,ALT,HEADING_DEG,SPEED, got {args.start!r}")
            n, e, a, hdg, v = (_number(x, "--start") for x in parts)
            if v <= 0:
                raise InputError("--start", f"airspeed must be positive, got {v!r}")
            start = (n, e, a, math.radians(hdg), v)
            if airborne is not None:
                raise InputError("--start", "give --start or --airborne, not both")
        if args.start_mode is not None and start is None and airborne is None:
            raise InputError("--start-mode", "needs --start or --airborne")
        if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
            raise InputError("--duration", f"must be a positive number of seconds, got {args.duration!r}")
        if not 1 <= args.sysid <= 255:
            raise InputError("--sysid", f"must be 1..255, got {args.sysid}")
        airframe = load_airframe(args.airframe)
        try:
            ap_cfg = AutopilotConfig(flavour=args.autopilot, cruise_speed_mps=args.cruise_speed,
                                     loiter_radius_m=args.loiter_radius, rtl_alt_m=args.rtl_alt,
                                     takeoff_alt_m=args.takeoff_alt,
                                     offboard_loss_timeout_s=args.of_loss_timeout)  # fmt: skip
        except ValueError as exc:
            raise InputError("autopilot", str(exc)) from None
        if not airframe.speed_min_mps <= args.cruise_speed <= airframe.speed_max_mps:
            raise InputError("--cruise-speed", f"must be within the airframe's {airframe.speed_min_mps:g}.."
                             f"{airframe.speed_max_mps:g} m/s, got {args.cruise_speed:g}")  # fmt: skip
        cfg = VehicleConfig(
            master=parse_endpoint(args.master, "--master"),
            outs=tuple(parse_endpoint(u, "--out") for u in args.out),
            rate_hz=args.rate,
            speedup=args.speedup,
            lockstep=args.lockstep,
            airborne_alt_m=airborne,
            start=start,
            start_mode=args.start_mode,
            home=_home(args.home),
            system_id=args.sysid,
            bind_host=args.bind,
            tlog=args.tlog,
            truth=args.truth,
            duration_s=args.duration,
            quiet=args.quiet,
        )
        vehicle = Vehicle(cfg, airframe, ap_cfg)
    except InputError as exc:
        print(f"sitl-plant: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not args.quiet:
        log(vehicle.describe())
    try:
        vehicle.run()
    except Stop:
        pass
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        vehicle.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
