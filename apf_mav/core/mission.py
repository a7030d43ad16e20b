"""Missions: an ordered list of waypoints in local NED with an acceptance radius.

Sequencing rule: the active waypoint counts as reached once the aircraft is within
the acceptance radius AND the distance to it has stopped shrinking (the point of
closest approach has passed). That flies through the waypoint instead of turning
away at the edge of the acceptance sphere, so misses are small, and a waypoint is
never reached by merely grazing the sphere's edge while still closing in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InputError


@dataclass(frozen=True, slots=True)
class Mission:
    """Waypoints (north_m, east_m, down_m) in order, and the acceptance radius."""

    waypoints_ned: tuple[tuple[float, float, float], ...]
    acceptance_radius_m: float = 5.0

    def __post_init__(self) -> None:
        if not self.waypoints_ned:
            raise InputError("mission.waypoints", "the waypoint list is empty")
        for i, wp in enumerate(self.waypoints_ned):
            if len(wp) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in wp):
                raise InputError(f"mission.waypoints[{i}]", f"must be three finite numbers, got {wp!r}")
        if not (math.isfinite(self.acceptance_radius_m) and self.acceptance_radius_m > 0):
            raise InputError("mission.acceptance_radius_m", f"must be positive, got {self.acceptance_radius_m!r}")

    def __len__(self) -> int:
        return len(self.waypoints_ned)

