"""Missions: an ordered list of waypoints in local NED, and what the mission asks on the way.

Sequencing rule: the active waypoint counts as reached once the aircraft is within its
acceptance radius AND the distance to it has stopped shrinking (the point of closest approach
has passed). That flies through the waypoint instead of turning away at the edge of the
acceptance sphere, so misses are small, and a waypoint is never reached by merely grazing the
sphere's edge while still closing in.

What a mission file can add (:mod:`apf_mav.formats.missions` reads it from the items):

* ``radii_m``: a waypoint's own acceptance radius (NAV_WAYPOINT param 2), where it has one;
* ``speeds_mps``: the cruise airspeed on the leg to each waypoint (DO_CHANGE_SPEED; None: the airframe's);
* ``end_mode``: the mode the mission ends in (``RTL`` after a final NAV_RETURN_TO_LAUNCH, ``LOITER``
  after a final NAV_LOITER_*), instead of the driver's on-exit mode;
* ``takeoff_down_m``: NAV_TAKEOFF's altitude (NED down about the origin): the take-off is the
  autopilot's, and the guidance is engaged only above it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InputError

END_MODES = ("RTL", "LOITER")


@dataclass(frozen=True, slots=True)
class Mission:
    """Waypoints (north_m, east_m, down_m) in order, the acceptance radius, and the items' requests."""

    waypoints_ned: tuple[tuple[float, float, float], ...]
    acceptance_radius_m: float = 5.0
    radii_m: tuple[float | None, ...] | None = None  # per waypoint; None: acceptance_radius_m
    speeds_mps: tuple[float | None, ...] | None = None  # per waypoint's leg; None: the airframe's cruise speed
    end_mode: str | None = None
    takeoff_down_m: float | None = None

    def __post_init__(self) -> None:
        if not self.waypoints_ned:
            raise InputError("mission.waypoints", "the waypoint list is empty")
        for i, wp in enumerate(self.waypoints_ned):
            if len(wp) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in wp):
                raise InputError(f"mission.waypoints[{i}]", f"must be three finite numbers, got {wp!r}")
        if not (math.isfinite(self.acceptance_radius_m) and self.acceptance_radius_m > 0):
            raise InputError("mission.acceptance_radius_m", f"must be positive, got {self.acceptance_radius_m!r}")
        for name in ("radii_m", "speeds_mps"):
            values = getattr(self, name)
            if values is None:
                continue
            if len(values) != len(self.waypoints_ned):
                raise InputError(f"mission.{name}", f"needs one value per waypoint, got {len(values)}")
            for i, v in enumerate(values):
                if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                    raise InputError(f"mission.{name}[{i}]", f"must be positive, got {v!r}")
        if self.end_mode is not None and self.end_mode not in END_MODES:
            raise InputError("mission.end_mode", f"must be one of {', '.join(END_MODES)}, got {self.end_mode!r}")

    def __len__(self) -> int:
        return len(self.waypoints_ned)

    def radius_m(self, i: int) -> float:
        """The acceptance radius of waypoint ``i``: its own, else the mission's."""
        own = self.radii_m[i] if self.radii_m is not None else None
        return own if own is not None else self.acceptance_radius_m

    def speed_mps(self, i: int) -> float | None:
        """The cruise airspeed the mission asks on the leg to waypoint ``i`` (None: the airframe's)."""
        return self.speeds_mps[i] if self.speeds_mps is not None else None
