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
from typing import Any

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
        action="append",
        default=None,
        metavar="N,E,ALT,HDG,V",
        help="start flying level at north N, east E (m from home), ALT m above home, heading HDG deg, airspeed V m/s "
        "(with --vehicles: once per vehicle, in system id order)",
    )
    fl = p.add_argument_group("fleet", "several aircraft in one process, stepped together (sitl_plant.fleet)")
    fl.add_argument("--vehicles", type=int, default=None, metavar="N",
                    help="fly N aircraft, system ids 1..N, each with its own --start; all on the --master endpoint "
                    "(packets routed by target system) unless --endpoint-per-vehicle")  # fmt: skip
    fl.add_argument("--endpoint-per-vehicle", action="store_true",
                    help="vehicle k on --master's port + k - 1; every vehicle's GLOBAL_POSITION_INT also goes to "
                    "every other vehicle's endpoint")  # fmt: skip
    fl.add_argument("--intruder", action="append", default=[], metavar="N,E,ALT,HDG,V[,CLIMB,TURN]",
                    help="another aircraft on a scripted track (m from home, deg, m/s, deg/s right), forwarded by "
                    "every vehicle as ADSB_VEHICLE at 2 Hz (repeatable)")  # fmt: skip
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
    p.add_argument(
        "--atmosphere",
        choices=("isa", "constant"),
        default="isa",
        help="isa (default): the air thins with altitude above --home's (ISA), VFR_HUD reports the equivalent "
        "airspeed, as ArduPilot SITL and PX4 SIH do; constant: the paper's density at every altitude (true = "
        "equivalent airspeed)",
    )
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
    p.add_argument("--quiet", action="store_true", help="print nothing but errors (no start and end lines)")
    f = p.add_argument_group(
        "faults",
        "All in simulated time and reproducible: with the same --seed a lockstep run loses and delays the same "
        "datagrams and writes the same truth file.",
    )
    f.add_argument("--seed", default="0", metavar="N", help="seed of every fault decision (default 0)")
    f.add_argument(
        "--loss",
        default="0",
        metavar="P",
        help="lose this fraction (0 <= P < 1) of the datagrams each way (per datagram and endpoint out, per "
        "datagram in); lockstep repeats a lost marker or reply after --lockstep-resend-ms",
    )
    f.add_argument(
        "--latency-ms",
        default="0",
        metavar="L",
        help="delay every datagram each way by L ms of simulated time (rounded up to a step; in lockstep the "
        "marker and the reply's step are not delayed, the telemetry and what the reply commands are)",
    )
    f.add_argument(
        "--jitter-ms",
        default="0",
        metavar="J",
        help="plus a uniform -J..+J ms (J <= L); datagrams never overtake each other",
    )
    f.add_argument(
        "--gps-glitch",
        default=None,
        metavar="T,DN,DE,DURATION",
        help="from T s for DURATION s the reported position (GLOBAL_POSITION_INT, GPS_RAW_INT, LOCAL_POSITION_NED) "
        "is off by DN m north and DE m east; the truth is not",
    )
    f.add_argument(
        "--wind",
        default=None,
        metavar="N,E,D",
        help="constant wind (m/s, NED, the direction it blows toward); airspeed stays airspeed, ground velocities "
        "include it",
    )
    f.add_argument(
        "--blackout",
        default=None,
        metavar="T,DURATION",
        help="no datagram out or in from T s for DURATION s; in lockstep the plant flies on its own meanwhile, at "
        "--speedup times real time",
    )
    f.add_argument(
        "--lockstep-resend-ms",
        default=None,
        metavar="MS",
        help="repeat the lockstep marker after MS ms of wall silence (default 500; with --loss adaptive: "
        "1.5 x the smoothed reply time + 2 ms, longer after steps that needed a repeat)",
    )
    p.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: sign everything sent and drop everything received unsigned or wrongly signed; "
        "FILE holds 32 raw bytes, 64 hex digits or a passphrase (hashed with SHA-256)",
    )
    return p  # fmt: skip


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(where, f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise InputError(where, f"must be finite, got {text!r}")
    return value


def _numbers(text: str, where: str, names: str) -> list[float]:
    parts = text.split(",")
    if len(parts) != names.count(",") + 1:
        raise InputError(where, f"expected {names}, got {text!r}")
    return [_number(x, where) for x in parts]


def _faults(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from .faults import Blackout, FaultConfig, GpsGlitch

    try:
        seed = int(args.seed)
    except ValueError:
        raise InputError("--seed", f"must be an integer, got {args.seed!r}") from None
    glitch = blackout = None
    if args.gps_glitch is not None:
        glitch = GpsGlitch(*_numbers(args.gps_glitch, "--gps-glitch", "T,DN,DE,DURATION"))
    if args.blackout is not None:
        blackout = Blackout(*_numbers(args.blackout, "--blackout", "T,DURATION"))
    wind = (0.0, 0.0, 0.0)
    if args.wind is not None:
        n, e, d = _numbers(args.wind, "--wind", "N,E,D")
        wind = (n, e, d)
    loss = _number(args.loss, "--loss")
    latency, jitter = _number(args.latency_ms, "--latency-ms"), _number(args.jitter_ms, "--jitter-ms")
    return FaultConfig(seed=seed, loss=loss, latency_ms=latency, jitter_ms=jitter, gps_glitch=glitch,
                       blackout=blackout, wind_ned_mps=wind)  # fmt: skip


def _home(text: str | None):  # type: ignore[no-untyped-def]
    from apf_mav.core.geo import GeoOrigin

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


def _start(text: str) -> tuple[float, float, float, float, float]:
    parts = text.split(",")
    if len(parts) != 5:
        raise InputError("--start", f"expected N,E,ALT,HEADING_DEG,SPEED, got {text!r}")
    n, e, a, hdg, v = (_number(x, "--start") for x in parts)
    if v <= 0:
        raise InputError("--start", f"airspeed must be positive, got {v!r}")
    return (n, e, a, math.radians(hdg), v)


def _stop(signum: int, frame: FrameType | None) -> None:
    from .vehicle import Stop

    raise Stop()


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        from apf_mav.formats.airframes import load_airframe

        from .autopilot import AutopilotConfig
        from .transport import parse_endpoint
        from .vehicle import Stop, Vehicle, VehicleConfig, log

        airborne = None
        if args.airborne is not None:
            airborne = _number(args.airborne, "--airborne")
            if airborne <= 0:
                raise InputError("--airborne", f"must be a positive altitude in metres, got {args.airborne!r}")
        starts = [_start(text) for text in args.start or ()]
        if len(starts) > 1 and args.vehicles is None:
            raise InputError("--start", "one start per vehicle: more than one needs --vehicles N")
        start = starts[0] if starts else None
        if args.vehicles is None and (args.intruder or args.endpoint_per_vehicle):
            raise InputError("--intruder" if args.intruder else "--endpoint-per-vehicle", "needs --vehicles N")
        if start is not None:
            if airborne is not None:
                raise InputError("--start", "give --start or --airborne, not both")
        if args.start_mode is not None and start is None and airborne is None:
            raise InputError("--start-mode", "needs --start or --airborne")
        if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
            raise InputError("--duration", f"must be a positive number of seconds, got {args.duration!r}")
        if not 1 <= args.sysid <= 255:
            raise InputError("--sysid", f"must be 1..255, got {args.sysid}")
        faults = _faults(args)
        resend_s = None
        if args.lockstep_resend_ms is not None:
            resend_ms = _number(args.lockstep_resend_ms, "--lockstep-resend-ms")
            if not 1 <= resend_ms <= 10_000:
                raise InputError("--lockstep-resend-ms", f"must be 1..10000 ms, got {args.lockstep_resend_ms!r}")
            resend_s = resend_ms / 1000
        signing_key = None
        if args.signing_key is not None:
            from apf_mav.mavlink.signing import load_signing_key

            signing_key = load_signing_key(args.signing_key)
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
            atmosphere=args.atmosphere,
            system_id=args.sysid,
            bind_host=args.bind,
            tlog=args.tlog,
            truth=args.truth,
            duration_s=args.duration,
            quiet=args.quiet,
            faults=faults,
            signing_key=signing_key,
            lockstep_resend_s=resend_s,
        )
        if args.vehicles is not None:
            from .fleet import FleetConfig, FleetPlant, intruder_from_text

            intruders = tuple(intruder_from_text(t, i) for i, t in enumerate(args.intruder))
            vehicle: Any = FleetPlant(cfg, airframe, ap_cfg, FleetConfig(args.vehicles, tuple(starts),
                                      args.endpoint_per_vehicle, intruders))  # fmt: skip
        else:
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
    if not args.quiet:
        log(vehicle.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
