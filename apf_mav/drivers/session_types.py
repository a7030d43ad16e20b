"""What a flight session takes and gives: its configuration, its actions, its result, its phases.

See :mod:`apf_mav.drivers.session` for the state machine.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple

from ..core.airframe import Airframe
from ..core.gains import Gains
from ..errors import InputError
from ..formats.resolve import MissionSpec, ObstacleSpec
from ..mavlink.messages import MAV_COMP_ID_ONBOARD_COMPUTER, Record
from ..mavlink.modes import Autopilot
from .engines import check_engine
from .observer import Telemetry

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_LINK = 3
EXIT_TAKEOVER = 4
EXIT_INTERRUPTED = 130



class Send(NamedTuple):
    """Send ``record`` to the vehicle (packed with this session's identity)."""

    record: Record


class Say(NamedTuple):
    """Announce ``text`` (an event line: a phase, a failsafe, a warning)."""

    text: str


class Status(NamedTuple):
    """The status line now (the bridge adds the link's quality): mode, waypoint, speed, bank, thrust."""

    parts: tuple[str, ...]


Action = Send | Say | Status
Received = tuple[float, Record]  # (local receive time, record)


@dataclass
class SessionConfig:
    """Everything one session needs; ``mission`` and ``obstacles`` come from :mod:`apf_mav.formats.resolve`."""

    airframe: Airframe
    mission: MissionSpec
    gains: Gains = field(default_factory=Gains)
    obstacles: ObstacleSpec = field(default_factory=lambda: ObstacleSpec("none"))
    autopilot: Autopilot | None = None  # None: from the vehicle's heartbeat
    engage: bool = False
    resume: bool = False
    rate_hz: float = 25.0
    on_exit: str = "LOITER"
    sysid: int | None = None  # our system id; None: the vehicle's
    compid: int = MAV_COMP_ID_ONBOARD_COMPUTER
    wait_s: float = 30.0  # for the vehicle's heartbeat, its position, its mission
    telemetry_timeout_s: float = 2.0  # position older than this while flying -> failsafe
    heartbeat_timeout_s: float = 5.0  # peers count a component lost after 4-5 missed heartbeats
    estimator: bool = True  # the Kalman filter between telemetry and guidance
    target_system: int | None = None  # follow only this vehicle (default: the first vehicle heartbeat)
    max_flight_s: float | None = None  # vehicle time limit for the guided flight
    lockstep: bool = False  # answer the plant's lockstep markers (sitl-plant --lockstep)
    upload: bool = False  # put the mission and obstacles on the vehicle (mission, fence) and fly what it holds
    link_name: str = "the link"  # for messages ("no vehicle heartbeat on udpin:...")
    fleet: bool = False  # every other system's GLOBAL_POSITION_INT on the link is traffic (ADS-B always is)
    separation_m: float = 15.0  # the protected radius of the traffic heard
    linger: bool = False  # lockstep fleets: after the end, go on answering step markers (idle) for the others
    atmosphere: str = "isa"  # isa: VFR_HUD's airspeed is equivalent (ArduPilot, PX4); constant: it is the true one
    guidance: str = "python"  # which guidance flies (apf_mav.drivers.engines): python | compiled

    def __post_init__(self) -> None:
        if not (0.5 <= self.rate_hz <= 200.0):
            raise InputError("--rate", f"must be within 0.5..200 Hz, got {self.rate_hz!r}")
        self.on_exit = self.on_exit.upper()
        if self.on_exit not in ("LOITER", "RTL"):
            raise InputError("--on-exit", f"must be LOITER or RTL, got {self.on_exit!r}")
        check_engine(self.guidance)
        if self.atmosphere not in ("isa", "constant"):
            raise InputError("--atmosphere", f"must be isa or constant, got {self.atmosphere!r}")
        if not (self.separation_m > 0.0 and self.separation_m < 10_000.0):
            raise InputError("--separation", f"must be a positive number of metres, got {self.separation_m!r}")
        if self.upload and (self.mission.kind == "vehicle" or self.obstacles.from_vehicle):
            raise InputError("--upload", "puts --mission FILE and --obstacles FILE on the vehicle; 'vehicle' is there "
                             "already")


@dataclass
class SessionResult:
    exit_code: int
    reason: str
    commands_sent: int = 0
    waypoints_reached: int = 0
    latencies_s: list[float] = field(default_factory=list)  # position received -> command made
    fixes_rejected: int = 0  # positions the estimator's gate refused (glitches)
    estimator_resets: int = 0
    packets_rejected: int = 0  # counted by the I/O loop: not MAVLink, bad CRC or signature
    packets_other: int = 0  # counted by the I/O loop: other systems' traffic (normal, not bad)


class Phase(Enum):
    CONNECTING = "connecting"
    SETTING_UP = "setting up"
    LOADING = "loading the mission"
    FLYING = "flying"
    EXITING = "exiting"
    DONE = "done"




def target_of(tel: Telemetry) -> tuple[int, int]:
    """(system, component) our messages are for: the vehicle followed, its autopilot."""
    return tel.target_system or 1, 1


def autopilot_of(cfg: SessionConfig, tel: Telemetry) -> Autopilot:
    return cfg.autopilot or tel.autopilot or "ardupilot"
