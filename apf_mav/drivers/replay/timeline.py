"""Replay follows the log as it happened: the mission and fence in force at each moment.

A log may hold several uploads (a ground station's, the bridge's own ``--upload``, a DataFlash log's CMD
sets). With ``--mission log`` the guidance at time t flies the last complete mission uploaded at or before
t (the first one also before it), and (``--obstacles log``, the default then) the fence in force then; a
mission without waypoints (home alone, as ArduPlane logs before the real upload) is in force too: nothing is
computed until the next one.
Other missions (a file, a scenario) are in force all along.

The replay loops ask :meth:`Timeline.guidance_at`; a change of the guidance (a new upload in force) starts
it afresh, as does a new bridge session in our own logs and, in position-stepped replays, each entry into
GUIDED (where apf-mav would have engaged).
"""

from __future__ import annotations

from ...core.geo import GeoOrigin
from ...core.guidance import Guidance
from ...core.types import GuidanceState
from ...errors import InputError
from ..engines import make_guidance
from .setup import GuidanceSetup, LogSetup, ReplayOptions, in_force, log_fence, log_mission


class Timeline:
    """The guidance in force at each log time (see the module docs)."""

    def __init__(self, opts: ReplayOptions, setup: LogSetup, gsetup: GuidanceSetup) -> None:
        self.opts, self.setup, self.gsetup = opts, setup, gsetup
        self.origin = GeoOrigin(*setup.origin) if setup.origin is not None else None
        self.home = GeoOrigin(*setup.home) if setup.home is not None else self.origin
        self._built: dict[tuple[float | None, float | None], Guidance | None] = {}
        self.in_force: list[dict[str, object]] = []  # for the summary: each change, when and what
        self._was_guided = False
        if gsetup.guidance is not None and gsetup.mission_t_s is not None:  # the one build_guidance chose
            self._built[(gsetup.mission_t_s, gsetup.fence_t_s)] = gsetup.guidance
            self._seed: dict[str, object] | None = {
                "log_time_s": round(gsetup.mission_t_s, 3), "waypoints": len(gsetup.guidance.mission),
                "obstacles": len(gsetup.guidance.obstacles)}  # fmt: skip
        else:
            self._seed = None

    def guidance_at(self, t: float) -> Guidance | None:
        g = self.gsetup
        if not g.mission_from_log:
            return g.guidance
        mission = in_force(self.setup.missions, t)
        if mission is None:
            return g.guidance
        fence = in_force(self.setup.fences, t) if g.obstacles_from_log else None
        key = (mission[0], fence[0] if fence is not None else None)
        if key not in self._built:
            self._built[key] = self._build(mission, fence, t)
        guidance = self._built[key]
        if guidance is not None and guidance is g.guidance and self._seed is not None:
            self.in_force.append(self._seed)  # first flown now
            self._seed = None
        return guidance

    def start(self, t: float) -> tuple[Guidance | None, GuidanceState | None]:
        """The guidance in force at ``t`` and its initial state: a flight started afresh there."""
        return _afresh(self.guidance_at(t))

    def follow(self, t: float, guided: bool, g: Guidance | None,
               gs: GuidanceState | None) -> tuple[Guidance | None, GuidanceState | None]:  # fmt: skip
        """A position-stepped replay's guidance and state at ``t``: started afresh when a new upload comes in force,
        or as the vehicle enters GUIDED (``guided``: it is in GUIDED now), else as they were."""
        now = self.guidance_at(t)
        if now is not g or (guided and not self._was_guided):
            g, gs = _afresh(now)
        self._was_guided = guided
        return g, gs

    def _build(self, mission: tuple[float, list], fence: tuple[float, list] | None, t: float) -> Guidance | None:
        g = self.gsetup
        entry: dict[str, object] = {"log_time_s": round(t, 3), "mission_items": len(mission[1])}
        try:
            m, _ = log_mission(self.opts, self.setup, mission[1], self.origin, self.home)
        except InputError as exc:
            entry["note"] = f"not flown: {exc}"
            self.in_force.append(entry)
            return None
        obstacles = g.obstacles if fence is None else log_fence(self.opts, fence[1], self.origin, self.home)
        entry.update(waypoints=len(m), obstacles=len(obstacles))  # type: ignore[arg-type]
        self.in_force.append(entry)
        return make_guidance(g.engine, g.airframe, g.gains, m, obstacles)[0]  # type: ignore[arg-type]


def _afresh(g: Guidance | None) -> tuple[Guidance | None, GuidanceState | None]:
    return g, g.initial_state() if g is not None else None
