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
Tracking and Navigation*, 2001, sec. 6.3.2).

Two implementations of the same filter: ``backend="filterpy"`` runs filterpy's
``KalmanFilter`` over the 6-state model, the reference; the default ``"axes"`` uses that F, Q,
H, R and the initial P are all block-diagonal per axis, so the filter is exactly three
independent 2-state (position, velocity) filters, written out in closed form: about 5x faster
and without scipy's ~1 s import, which matters for log replay (hundreds of thousands of fixes).
``tests/test_estimator.py`` runs both over turns, gaps and glitches and requires the same
decisions and the same states to 1e-9. filterpy (and scipy) is imported only by the filterpy
backend, never at ``import apf_mav``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .frames import flight_path_angle
from .types import VehicleEstimate


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    accel_sigma_mps2: float = 3.0  # unmodelled acceleration: a 30 deg banked turn is ~5.7 m/s^2
    position_sigma_m: float = 0.5  # measurement noise of a position fix
    velocity_sigma_mps: float = 0.3
    gate_chi2: float = 16.27  # 99.9 % of chi-square with 3 degrees of freedom
    reset_after_s: float = 3.0


class Estimator:
    """One aircraft's position/velocity filter. Deterministic: same messages, same estimates.

    The gate, the reset and the pass-through live here; :class:`_AxesFilter` and
    :class:`_FilterpyFilter` do the Kalman algebra.
    """

    def __init__(self, cfg: EstimatorConfig | None = None, backend: str = "axes") -> None:
        self.cfg = cfg or EstimatorConfig()
        if backend == "axes":
            self.kf: _AxesFilter | _FilterpyFilter = _AxesFilter(self.cfg)
        elif backend == "filterpy":
            self.kf = _FilterpyFilter(self.cfg)
        else:
            raise ValueError(f"backend must be 'axes' or 'filterpy', got {backend!r}")
        self.t_s: float | None = None
        self.rejected = 0  # positions refused by the gate
        self.resets = 0
        self._rejecting_since: float | None = None
        self.last_fix_accepted = False

    def _reset(self, t_s: float, pos: tuple[float, ...], vel: tuple[float, ...]) -> None:
        self.kf.reset(pos, vel)
        self.t_s = t_s
        self._rejecting_since = None

    def update(self, t_s: float, pos_ned: tuple[float, float, float], vel_ned: tuple[float, float, float]) -> bool:
        """Take one position fix at vehicle time ``t_s``; False if the gate refused its position."""
        self.last_fix_accepted = False
        isfinite = math.isfinite
        pn, pe, pd = pos_ned
        vn, ve, vd = vel_ned
        if not (isfinite(pn) and isfinite(pe) and isfinite(pd) and isfinite(vn) and isfinite(ve) and isfinite(vd)):
            self.rejected += 1
            return False
        if self.t_s is None or t_s < self.t_s - 1.0:  # first fix, or the vehicle's clock restarted
            self._reset(t_s, pos_ned, vel_ned)
            self.last_fix_accepted = True
            return True
        dt = t_s - self.t_s
        if dt > 0.0:
            self.kf.predict(dt)
            self.t_s = t_s
        if self.kf.position_d2(pos_ned) <= self.cfg.gate_chi2:
            self._rejecting_since = None
            self.kf.update(pos_ned, vel_ned)
            self.last_fix_accepted = True
            return True
        self.rejected += 1
        if self._rejecting_since is None:
            self._rejecting_since = t_s
        if t_s - self._rejecting_since > self.cfg.reset_after_s:
            self.resets += 1
            self._reset(t_s, pos_ned, vel_ned)
            self.last_fix_accepted = True
            return True
        self.kf.update_velocity(vel_ned)  # the velocity is still good
        return False

    def state_at(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(position, velocity) predicted to ``t_s`` (not stored: predicting twice is harmless)."""
        assert self.t_s is not None, "no fix yet"
        pos, vel = self.kf.state()
        return _predict(self.t_s, pos, vel, t_s)

    def snapshot(self) -> Snapshot:
        """What :meth:`apply` needs, frozen: the filter as of its newest fix."""
        assert self.t_s is not None, "no fix yet"
        pos, vel = self.kf.state()
        return Snapshot(self.t_s, self.last_fix_accepted, pos, vel)

    def apply(self, measured: VehicleEstimate, t_s: float | None = None) -> VehicleEstimate:
        """The estimate at ``t_s`` (default: the newest fix's time); see :meth:`Snapshot.apply`."""
        t = measured.t_s if t_s is None else t_s
        if self.last_fix_accepted and t == measured.t_s:
            return measured
        return _applied(measured, t, *self.state_at(t))


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The filter as of one fix: its time, whether the fix was accepted, position and velocity (NED)."""

    t_s: float
    accepted: bool
    pos: tuple[float, float, float]
    vel: tuple[float, float, float]

    def apply(self, measured: VehicleEstimate, t_s: float | None = None) -> VehicleEstimate:
        """The estimate at ``t_s`` (default: ``measured``'s time), as :meth:`Estimator.apply` gave it then.

        At the time of an accepted fix, the fix itself; otherwise (a refused fix, a later moment)
        ``measured`` with position and flight-path angle from the filter's prediction.
        """
        t = measured.t_s if t_s is None else t_s
        if self.accepted and t == measured.t_s:
            return measured
        return _applied(measured, t, *_predict(self.t_s, self.pos, self.vel, t))


def _predict(fix_t: float, pos: tuple[float, float, float], vel: tuple[float, float, float],
             t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:  # fmt: skip
    (pn, pe, pd), (vn, ve, vd) = pos, vel
    dt = max(0.0, t_s - fix_t)
    return (pn + vn * dt, pe + ve * dt, pd + vd * dt), (vn, ve, vd)


def _applied(measured: VehicleEstimate, t: float, pos: tuple[float, float, float],
             vel: tuple[float, float, float]) -> VehicleEstimate:  # fmt: skip
    (n, e, d), (vn, ve, vd) = pos, vel
    return measured._replace(t_s=t, north_m=n, east_m=e, down_m=d, gamma_rad=flight_path_angle(vn, ve, vd))


class _AxesFilter:
    """The 6-state filter as three independent (position, velocity) filters, in closed form.

    Per axis P = [[a, b], [b, c]]. Predict: F = [[1, dt], [0, 1]], Q = sigma^2 [[dt^4/4, dt^3/2],
    [dt^3/2, dt^2]]. Update with H = I, R = diag(rp, rv): K = P (P + R)^-1, P <- (I - K) P.
    """

    def __init__(self, cfg: EstimatorConfig) -> None:
        self.q = cfg.accel_sigma_mps2**2
        self.rp = cfg.position_sigma_m**2
        self.rv = cfg.velocity_sigma_mps**2
        self.x = [0.0] * 6  # n, e, d, vn, ve, vd
        self.p = [[0.0, 0.0, 0.0] for _ in range(3)]  # per axis: a, b, c

    def reset(self, pos: tuple[float, ...], vel: tuple[float, ...]) -> None:
        self.x = [float(pos[0]), float(pos[1]), float(pos[2]), float(vel[0]), float(vel[1]), float(vel[2])]
        self.p = [[4.0 * self.rp, 0.0, 4.0 * self.rv] for _ in range(3)]

    def predict(self, dt: float) -> None:
        x, q = self.x, self.q
        q11, q12, q22 = dt**4 / 4.0 * q, dt**3 / 2.0 * q, dt * dt * q
        for i in range(3):
            a, b, c = self.p[i]
            x[i] += x[i + 3] * dt
            self.p[i] = [a + 2.0 * b * dt + c * dt * dt + q11, b + c * dt + q12, c + q22]

    def position_d2(self, pos: tuple[float, ...]) -> float:
        x, rp = self.x, self.rp
        return sum((pos[i] - x[i]) ** 2 / (self.p[i][0] + rp) for i in range(3))

    def update(self, pos: tuple[float, ...], vel: tuple[float, ...]) -> None:
        x, rp, rv = self.x, self.rp, self.rv
        for i in range(3):
            a, b, c = self.p[i]
            det = (a + rp) * (c + rv) - b * b
            k11, k12 = (a * (c + rv) - b * b) / det, b * rp / det
            k21, k22 = b * rv / det, (c * (a + rp) - b * b) / det
            y1, y2 = pos[i] - x[i], vel[i] - x[i + 3]
            x[i] += k11 * y1 + k12 * y2
            x[i + 3] += k21 * y1 + k22 * y2
            self.p[i] = [(1.0 - k11) * a - k12 * b, (1.0 - k11) * b - k12 * c, (1.0 - k22) * c - k21 * b]

    def update_velocity(self, vel: tuple[float, ...]) -> None:
        x, rv = self.x, self.rv
        for i in range(3):
            a, b, c = self.p[i]
            s = c + rv
            y = vel[i] - x[i + 3]
            x[i] += b / s * y
            x[i + 3] += c / s * y
            self.p[i] = [a - b * b / s, b - b * c / s, c - c * c / s]

    def state(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        x = self.x
        return (x[0], x[1], x[2]), (x[3], x[4], x[5])


class _FilterpyFilter:
    """The reference: filterpy's ``KalmanFilter`` over the 6-state model."""

    def __init__(self, cfg: EstimatorConfig) -> None:
        import numpy as np
        from filterpy.kalman import KalmanFilter

        self._np = np
        self.cfg = cfg
        self.kf: Any = KalmanFilter(dim_x=6, dim_z=6)
        self.kf.H = np.eye(6)
        self._h_vel = np.hstack([np.zeros((3, 3)), np.eye(3)])
        p2, v2 = cfg.position_sigma_m**2, cfg.velocity_sigma_mps**2
        self.kf.R = np.diag([p2, p2, p2, v2, v2, v2])
        self._r_vel = np.diag([v2, v2, v2])
        self._cache: dict[float, tuple[Any, Any]] = {}  # (F, Q) by time step: telemetry comes at a few fixed rates

    def reset(self, pos: tuple[float, ...], vel: tuple[float, ...]) -> None:
        self.kf.x = self._np.array([*pos, *vel], dtype=float).reshape(6, 1)
        self.kf.P = self._np.array(self.kf.R, dtype=float) * 4.0

    def _matrices(self, dt: float) -> tuple[Any, Any]:
        cached = self._cache.get(dt)
        if cached is None:
            np = self._np
            f = np.eye(6)
            f[0, 3] = f[1, 4] = f[2, 5] = dt
            q1 = np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]]) * self.cfg.accel_sigma_mps2**2
            q = np.zeros((6, 6))
            for i in range(3):
                q[np.ix_([i, i + 3], [i, i + 3])] = q1
            cached = self._cache[dt] = (f, q)
            if len(self._cache) > 64:  # irregular telemetry: keep the cache small
                self._cache.pop(next(iter(self._cache)))
        return cached

    def predict(self, dt: float) -> None:
        f, q = self._matrices(dt)
        self.kf.predict(F=f, Q=q)

    def position_d2(self, pos: tuple[float, ...]) -> float:
        np = self._np
        innovation = np.array(pos, dtype=float) - self.kf.x[:3, 0]
        s = self.kf.P[:3, :3] + self.kf.R[:3, :3]
        return float(innovation @ np.linalg.solve(s, innovation))

    def update(self, pos: tuple[float, ...], vel: tuple[float, ...]) -> None:
        self.kf.update(self._np.array([*pos, *vel], dtype=float).reshape(6, 1))

    def update_velocity(self, vel: tuple[float, ...]) -> None:
        self.kf.update(self._np.array(vel, dtype=float).reshape(3, 1), R=self._r_vel, H=self._h_vel)

    def state(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        x = self.kf.x[:, 0]
        return (float(x[0]), float(x[1]), float(x[2])), (float(x[3]), float(x[4]), float(x[5]))
