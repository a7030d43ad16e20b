"""State estimation: a constant-velocity Kalman filter (filterpy) over NED position and velocity.

Fed by the position messages (LOCAL_POSITION_NED or GLOBAL_POSITION_INT converted about the
origin, each with its NED velocity), it

* predicts the state to the moment a command is computed (:meth:`Estimator.state_at`), which
  bridges short telemetry gaps;
* rejects glitches by innovation gating: a position whose squared Mahalanobis distance from the
  prediction exceeds ``gate_chi2`` (3 degrees of freedom; 16.27 is the 99.9 % point) is refused
  (its velocity is still used), so a 50 m GPS jump does not yank the aircraft. A position refused
  for longer than ``reset_after_s`` is believed after all: the filter restarts there (a real
  jump of the origin, a reset of the autopilot's EKF).

A fix the gate accepts is passed through as it is at its own time (:meth:`Estimator.apply`): the
autopilot's positions and velocities are already the output of its own EKF, and filtering them a
second time would only add lag; the filter's job here is the gate and the prediction.

State x = [n, e, d, vn, ve, vd]; process noise is a white acceleration of ``accel_sigma_mps2``
(the discrete constant-velocity model, Bar-Shalom et al., *Estimation with Applications to
Tracking and Navigation*, 2001, sec. 6.3.2). filterpy (and with it scipy, ~0.7-1 s to import) is
imported when the first estimator is made, never at ``import apf_mav``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .law import VehicleEstimate


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    accel_sigma_mps2: float = 3.0  # unmodelled acceleration: a 30 deg banked turn is ~5.7 m/s^2
    position_sigma_m: float = 0.5  # measurement noise of a position fix
    velocity_sigma_mps: float = 0.3
    gate_chi2: float = 16.27  # 99.9 % of chi-square with 3 degrees of freedom
    reset_after_s: float = 3.0


def preload() -> None:
    """Import filterpy (and scipy) now, e.g. in a thread while the link comes up: it takes ~1 s."""
    import filterpy.kalman  # noqa: F401


class Estimator:
    """One aircraft's position/velocity filter. Deterministic: same messages, same estimates."""

    def __init__(self, cfg: EstimatorConfig | None = None) -> None:
        import numpy as np
        from filterpy.kalman import KalmanFilter

        self.cfg = cfg or EstimatorConfig()
        self._np = np
        self.kf: Any = KalmanFilter(dim_x=6, dim_z=6)
        self.kf.H = np.eye(6)
        self._h_vel = np.hstack([np.zeros((3, 3)), np.eye(3)])
        p2, v2 = self.cfg.position_sigma_m**2, self.cfg.velocity_sigma_mps**2
        self.kf.R = np.diag([p2, p2, p2, v2, v2, v2])
        self._r_vel = np.diag([v2, v2, v2])
        self.t_s: float | None = None
        self.rejected = 0  # positions refused by the gate
        self.resets = 0
        self._rejecting_since: float | None = None
        self.last_fix_accepted = False
        self._cache: dict[float, tuple[Any, Any]] = {}  # (F, Q) by time step: telemetry comes at a few fixed rates

    def _matrices(self, dt: float) -> tuple[Any, Any]:
        cached = self._cache.get(dt)
        if cached is None:
            cached = self._cache[dt] = self._make_matrices(dt)
            if len(self._cache) > 64:  # irregular telemetry: keep the cache small
                self._cache.pop(next(iter(self._cache)))
        return cached

    def _make_matrices(self, dt: float) -> tuple[Any, Any]:
        np = self._np
        f = np.eye(6)
        f[0, 3] = f[1, 4] = f[2, 5] = dt
        q1 = np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]]) * self.cfg.accel_sigma_mps2**2
        q = np.zeros((6, 6))
        for i in range(3):
            q[np.ix_([i, i + 3], [i, i + 3])] = q1
        return f, q

    def _reset(self, t_s: float, z: Any) -> None:
        np = self._np
        self.kf.x = z.reshape(6, 1).astype(float)
        self.kf.P = np.array(self.kf.R, dtype=float) * 4.0
        self.t_s = t_s
        self._rejecting_since = None

    def _advance(self, t_s: float) -> None:
        assert self.t_s is not None
        dt = t_s - self.t_s
        if dt > 0.0:
            f, q = self._matrices(dt)
            self.kf.predict(F=f, Q=q)  # filterpy copies nothing: F and Q are only read
            self.t_s = t_s

    def update(self, t_s: float, pos_ned: tuple[float, float, float], vel_ned: tuple[float, float, float]) -> bool:
        """Take one position fix at vehicle time ``t_s``; False if the gate refused its position."""
        np = self._np
        z = np.array([*pos_ned, *vel_ned], dtype=float)
        self.last_fix_accepted = False
        if not np.all(np.isfinite(z)):
            self.rejected += 1
            return False
        if self.t_s is None or t_s < self.t_s - 1.0:  # first fix, or the vehicle's clock restarted
            self._reset(t_s, z)
            self.last_fix_accepted = True
            return True
        self._advance(t_s)
        innovation = z[:3] - self.kf.x[:3, 0]
        s = self.kf.P[:3, :3] + self.kf.R[:3, :3]
        d2 = float(innovation @ np.linalg.solve(s, innovation))
        if d2 <= self.cfg.gate_chi2:
            self._rejecting_since = None
            self.kf.update(z.reshape(6, 1))
            self.last_fix_accepted = True
            return True
        self.rejected += 1
        if self._rejecting_since is None:
            self._rejecting_since = t_s
        if t_s - self._rejecting_since > self.cfg.reset_after_s:
            self.resets += 1
            self._reset(t_s, z)
            self.last_fix_accepted = True
            return True
        self.kf.update(z[3:].reshape(3, 1), R=self._r_vel, H=self._h_vel)  # the velocity is still good
        return False

    def state_at(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(position, velocity) predicted to ``t_s`` (not stored: predicting twice is harmless)."""
        assert self.t_s is not None, "no fix yet"
        x = self.kf.x[:, 0]
        dt = max(0.0, t_s - self.t_s)
        pos = (float(x[0] + x[3] * dt), float(x[1] + x[4] * dt), float(x[2] + x[5] * dt))
        return pos, (float(x[3]), float(x[4]), float(x[5]))

    def apply(self, measured: VehicleEstimate, t_s: float | None = None) -> VehicleEstimate:
        """The estimate at ``t_s`` (default: the newest fix's time).

        At the time of an accepted fix, the fix itself; otherwise (a refused fix, a later moment)
        ``measured`` with position and flight-path angle from the filter's prediction.
        """
        t = measured.t_s if t_s is None else t_s
        if self.last_fix_accepted and t == measured.t_s:
            return measured
        (n, e, d), (vn, ve, vd) = self.state_at(t)
        gamma = math.atan2(-vd, math.hypot(vn, ve))
        return measured._replace(t_s=t, north_m=n, east_m=e, down_m=d, gamma_rad=gamma)
