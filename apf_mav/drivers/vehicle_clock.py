"""The vehicle's clock as a flight session sees it: vehicle seconds per local second, and the vehicle's time now.

The vehicle's time is that of its position fixes (``time_boot_ms``); between fixes it is extrapolated at the rate
measured between an early fix and the newest (``sitl --speedup`` runs the vehicle faster than the wall clock).
"""

from __future__ import annotations

from ..mavlink.messages import Record
from .observer import Observer


class VehicleClock:
    """Vehicle time from one session's :class:`~apf_mav.drivers.observer.Observer`."""

    def __init__(self, obs: Observer) -> None:
        self.obs = obs
        self._ref: tuple[float, float] | None = None  # (vehicle time, local time) of an early fix
        self._rate = 1.0  # vehicle seconds per local second

    def take(self, rec: Record, rx: float) -> None:
        """Note the first local-frame fix as the reference (call with every record taken)."""
        tel = self.obs.tel
        if self._ref is None and type(rec) is self.obs.position_type and tel.local is not None:
            self._ref = (tel.local.t_s, rx)

    def rate(self) -> float:
        """Vehicle seconds per local second, from the fixes so far (1 until there are 2 s of them)."""
        tel = self.obs.tel
        if self._ref is not None and tel.local is not None and tel.local_rx_s is not None:
            dt_wall = tel.local_rx_s - self._ref[1]
            if dt_wall > 2.0:
                self._rate = max(0.1, min(100.0, (tel.local.t_s - self._ref[0]) / dt_wall))
        return self._rate

    def now(self, now: float) -> float:
        """The vehicle's time now, extrapolated from its newest fix, to the millisecond a command carries (replay
        predicts to that time_boot_ms: the same instant)."""
        obs = self.obs
        pos_rx = obs.tel.position_rx_s(obs.origin)
        est = obs.estimate()
        assert est is not None and pos_rx is not None
        return round((est.t_s + (now - pos_rx) * self.rate()) * 1000.0) / 1000.0

    def fix_time(self) -> float | None:
        """The vehicle time of the newest position fix."""
        fix = self.obs.tel.fix(self.obs.origin)
        return fix[0] if fix is not None else None
