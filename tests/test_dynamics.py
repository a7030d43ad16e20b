"""The plant against closed-form results, not against its own output."""

import math

import pytest

from apf_mav.core.frames import wrap_pi
from apf_mav.formats.airframes import builtin_airframe
from sitl_plant.dynamics import Dynamics, PlantState

AF = builtin_airframe()
G = AF.gravity_mps2


def level(v: float, heading: float = 0.0, thrust: float | None = None, bank: float = 0.0) -> PlantState:
    dyn = Dynamics(AF)
    t = dyn.trim_thrust_n(v, 0.0, bank) if thrust is None else thrust
    return PlantState(0.0, 0.0, -100.0, heading, v, 0.0, bank, t)


def fly(dyn: Dynamics, s: PlantState, cmd: tuple[float, float, float], seconds: float, dt: float = 0.02):
    for _ in range(round(seconds / dt)):
        s = dyn.step(s, *cmd, dt)
    return s


def test_trim_thrust_equals_eq6_drag_and_holds_speed():
    dyn = Dynamics(AF)
    v = 15.0
    trim = dyn.trim_thrust_n(v)
    q = 0.5 * AF.air_density_kgpm3 * v * v * AF.wing_area_m2
    assert trim == pytest.approx(q * AF.cd0 + 2 * AF.induced_drag_k * AF.weight_n**2 / (AF.air_density_kgpm3 * v * v
                                 * AF.wing_area_m2))  # fmt: skip
    s = fly(dyn, level(v), (trim, 0.0, 0.0), 30.0)
    assert s.airspeed_mps == pytest.approx(v, abs=1e-9)
    assert s.alt_m == pytest.approx(100.0, abs=1e-9)
    assert s.north_m == pytest.approx(v * 30.0, rel=1e-9)


@pytest.mark.parametrize(("v", "bank_deg"), [(12.0, 30.0), (15.0, 30.0), (20.0, -20.0)])
def test_steady_coordinated_turn_radius_and_rate(v: float, bank_deg: float):
    dyn = Dynamics(AF)
    phi = math.radians(bank_deg)
    trim = dyn.trim_thrust_n(v, 0.0, phi)
    s0 = level(v, bank=phi)
    rate_closed = G * math.tan(phi) / v
    radius_closed = v * v / (G * abs(math.tan(phi)))
    # one full period of the closed-form turn
    period = 2 * math.pi / abs(rate_closed)
    track = [s0]
    s = s0
    dt = 0.01
    for _ in range(round(period / dt)):
        s = dyn.step(s, trim, phi, 0.0, dt)
        track.append(s)
    assert s.airspeed_mps == pytest.approx(v, abs=1e-9)  # trim in the turn holds speed (eq. 6 with n = 1/cos phi)
    # rate from the heading change over a short span
    k = 100
    measured_rate = wrap_pi(track[k].heading_rad - track[0].heading_rad) / (k * dt)
    assert measured_rate == pytest.approx(rate_closed, rel=1e-6)
    # radius from the circle's geometry: every point equidistant from the turn centre
    side = 1.0 if phi > 0 else -1.0
    cn, ce = 0.0, side * radius_closed  # centre to the right of a north heading for a right bank
    for p in track[:: len(track) // 12]:
        assert math.hypot(p.north_m - cn, p.east_m - ce) == pytest.approx(radius_closed, rel=1e-6)
    # after one closed-form period the aircraft is back where it started
    assert math.hypot(s.north_m, s.east_m) < 0.01 * radius_closed


def test_steady_climb_rate_v_sin_gamma():
    dyn = Dynamics(AF)
    v, gam = 15.0, math.radians(8.0)
    thrust = dyn.trim_thrust_n(v, gam)
    s = PlantState(0.0, 0.0, 0.0, 0.5, v, gam, 0.0, thrust)
    s2 = fly(dyn, s, (thrust, 0.0, gam), 10.0)
    assert s2.airspeed_mps == pytest.approx(v, abs=1e-9)
    assert (s2.alt_m - s.alt_m) / 10.0 == pytest.approx(v * math.sin(gam), rel=1e-9)
    assert math.hypot(s2.north_m, s2.east_m) / 10.0 == pytest.approx(v * math.cos(gam), rel=1e-9)


@pytest.mark.parametrize("axis", ["thrust", "bank", "gamma"])
def test_each_lag_reaches_63_percent_in_one_time_constant(axis: str):
    # isolate each lag: the others sit at their targets
    dyn = Dynamics(AF)
    s = level(15.0, thrust=50.0)
    target = {"thrust": 150.0, "bank": math.radians(20.0), "gamma": math.radians(10.0)}[axis]
    tau = {"thrust": AF.tau_thrust_s, "bank": AF.tau_bank_s, "gamma": AF.tau_gamma_s}[axis]
    start = {"thrust": s.thrust_n, "bank": s.bank_rad, "gamma": s.gamma_rad}[axis]
    cmd = (
        target if axis == "thrust" else s.thrust_n,
        target if axis == "bank" else 0.0,
        target if axis == "gamma" else 0.0,
    )
    dt = tau / 50
    s1 = fly(dyn, s, cmd, tau, dt)
    got = {"thrust": s1.thrust_n, "bank": s1.bank_rad, "gamma": s1.gamma_rad}[axis]
    fraction = (got - start) / (target - start)
    assert fraction == pytest.approx(1.0 - math.exp(-1.0), abs=1e-6)


def test_commands_saturate_to_table1():
    dyn = Dynamics(AF)
    s = fly(dyn, level(15.0), (1e6, 3.0, -3.0), 20.0)
    assert s.thrust_n <= AF.thrust_max_n + 1e-9
    assert s.bank_rad <= AF.bank_max_rad + 1e-12
    assert s.gamma_rad >= AF.gamma_min_rad - 1e-12
    with pytest.raises(ValueError):
        dyn.step(s, math.nan, 0.0, 0.0, 0.02)


def test_wind_separates_airspeed_from_ground_velocity():
    wind = (3.0, -4.0, 0.0)
    dyn = Dynamics(AF, wind)
    v = 15.0
    s = fly(dyn, level(v), (Dynamics(AF).trim_thrust_n(v), 0.0, 0.0), 10.0)
    assert s.airspeed_mps == pytest.approx(v, abs=1e-9)
    assert s.north_m == pytest.approx((v + 3.0) * 10.0, rel=1e-9)
    assert s.east_m == pytest.approx(-4.0 * 10.0, rel=1e-9)


def test_deterministic_bit_for_bit():
    dyn = Dynamics(AF, (1.0, 2.0, 0.1))
    cmds = [(80.0 + 30 * math.sin(k / 7), 0.4 * math.sin(k / 11), 0.2 * math.cos(k / 13)) for k in range(2000)]

    def run():
        s = level(14.0)
        out = []
        for c in cmds:
            s = dyn.step(s, *c, 0.04)
            out.append(s)
        return out

    assert run() == run()


def test_energy_conservation_without_drag_or_thrust():
    # with drag removed (cd0 = k = 0) and no thrust, eq. (1) and (5) conserve v^2/2 + g h
    from dataclasses import replace

    af = replace(AF, cd0=0.0, induced_drag_k_override=0.0)
    dyn = Dynamics(af)
    s = PlantState(0.0, 0.0, -50.0, 0.0, 20.0, math.radians(10.0), math.radians(15.0), 0.0)
    e0 = 0.5 * s.airspeed_mps**2 + G * s.alt_m
    s = fly(dyn, s, (0.0, math.radians(15.0), math.radians(-5.0)), 10.0, dt=0.01)
    e1 = 0.5 * s.airspeed_mps**2 + G * s.alt_m
    assert e1 == pytest.approx(e0, rel=1e-8)
