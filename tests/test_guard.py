"""Issue 12: the safety layer under the APF (apf_mav.core.guard), checked against the plant it predicts."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.core.field import Obstacle, obstacle_params, surface_distance
from apf_mav.core.gains import Gains
from apf_mav.core.guard import ESCAPES, Guard, _Path
from apf_mav.core.guidance import Guidance
from apf_mav.core.law import thrust_cmd_n, turn_radius_m
from apf_mav.core.mission import Mission
from apf_mav.core.types import Command, VehicleEstimate
from apf_mav.formats.airframes import builtin_airframe
from sitl_plant.dynamics import Dynamics, PlantState

AF = builtin_airframe()
G = Gains()
TOWER = Obstacle("cylinder", 0.0, 0.0, 0.0, 10.0, height_m=80.0, name="tower")
RATE_HZ, SUB = 25, 4


def _estimate(s: PlantState, t: float = 0.0) -> VehicleEstimate:
    return VehicleEstimate(t, *s[:7])


def _f0(guard: Guard, est: VehicleEstimate) -> list[float]:
    return [surface_distance(p, est.north_m, est.east_m, est.down_m) for p in guard.params]


def _fly(s: PlantState, thrust: float, bank: float, gamma: float, seconds: float) -> list[PlantState]:
    dyn = Dynamics(AF)
    out = [s]
    h = 1.0 / (RATE_HZ * SUB)
    for _ in range(round(seconds * RATE_HZ * SUB)):
        s = dyn.step(s, thrust, bank, gamma, h)
        out.append(s)
    return out


def test_the_prediction_follows_the_plant_within_the_margin():
    """The closed-form path (each lag as its equivalent delay) against RK4 of eqs. (1)-(11) for 3 s, the thrust
    from eq. (22) holding the speed as the guard's escapes do: a reversal from full left to full right bank while
    climbing is the hardest case for the delay model."""
    dyn = Dynamics(AF)
    h = 1.0 / (RATE_HZ * SUB)
    for bank0, bank, gamma in ((-AF.bank_max_rad, AF.bank_max_rad, AF.gamma_max_rad), (0.0, AF.bank_max_rad, 0.0),
                               (0.2, -0.3, -0.2), (0.0, 0.0, AF.gamma_min_rad), (0.0, 0.0, 0.0)):  # fmt: skip
        v = 14.0
        s = PlantState(0.0, 0.0, -50.0, 0.4, v, 0.0, bank0, dyn.trim_thrust_n(v, 0.0, bank0))
        guard = Guard(AF, G, ())
        path = _Path(AF, _estimate(s), guard.mean_speed(v, v, bank, gamma), bank, gamma)
        flown = [s]
        for _ in range(3 * RATE_HZ):
            thrust = thrust_cmd_n(AF, G, s.airspeed_mps, v, math.cos(gamma) / math.cos(bank), s.gamma_rad)
            for _ in range(SUB):
                s = dyn.step(s, thrust, bank, gamma, h)
                flown.append(s)
        worst = max(math.dist(path.at(k / (RATE_HZ * SUB)), q[:3]) for k, q in enumerate(flown))
        assert worst < G.guard_margin_m, (bank0, bank, gamma, worst)


def test_a_tower_dead_ahead_gets_a_full_bank_escape_at_the_last_moment():
    """Flying straight at a tower, the guard leaves the APF's command alone while waiting is safe, then takes a
    full-bank escape, which clears the tower in the plant."""
    guard = Guard(AF, G, obstacle_params((TOWER,)))
    dyn = Dynamics(AF)
    straight = Command(dyn.trim_thrust_n(13.0, 0.0, 0.0), 0.0, 0.0, 0.0, 13.0, 1.0)
    s = PlantState(-120.0, 0.0, -20.0, 0.0, 13.0, 0.0, 0.0, straight.thrust_n)
    for k in range(400):
        est = _estimate(s, k / RATE_HZ)
        cmd, state = guard.apply(est, straight, None, _f0(guard, est))
        if state is not None:
            break
        assert cmd == straight
        s = _fly(s, *cmd[:3], 1.0 / RATE_HZ)[-1]
    else:
        raise AssertionError("the guard never engaged")
    face = TOWER.surface(*s[:3])[0]
    assert 20.0 < face < 45.0, face  # the last moment: a turn radius (~30 m) and the bank's lag from the face
    assert ESCAPES[state.escape] in ("right", "left") and abs(cmd.bank_rad) == AF.bank_max_rad
    flown = _fly(s, cmd.thrust_n, cmd.bank_rad, cmd.gamma_rad, 6.0)
    assert min(TOWER.surface(*q[:3])[0] for q in flown) > 0.0
    # far away, or flying past it, the APF's command goes through untouched
    far = VehicleEstimate(0.0, -200.0, 0.0, -20.0, 0.0, 13.0, 0.0, 0.0)
    assert guard.apply(far, straight, None, _f0(guard, far)) == (straight, None)
    beside = far._replace(north_m=-40.0, east_m=25.0)
    assert guard.apply(beside, straight, None, _f0(guard, beside)) == (straight, None)


def test_no_escape_from_a_tower_too_close():
    guard = Guard(AF, G, obstacle_params((TOWER,)))
    est = VehicleEstimate(0.0, -21.0, 0.0, -20.0, 0.2, 13.0, 0.0, 0.0)  # 11 m from the face, 11 deg off its centre
    assert not guard.has_escape(est, _f0(guard, est))
    assert guard.has_escape(est._replace(north_m=-60.0), _f0(guard, est._replace(north_m=-60.0)))


def test_the_guard_costs_nothing_without_obstacles_in_reach():
    guard = Guard(AF, G, obstacle_params((TOWER,)))
    v = 13.0
    assert guard.reach_m(v) == guard.threshold_m(v) + guard.n * v * guard.dt
    assert guard.reach_m(v) < 2.0 * turn_radius_m(AF, v)


speeds = st.floats(AF.speed_min_mps + 0.5, 20.0)
angles = st.floats(-math.pi, math.pi)


@settings(max_examples=120, deadline=None)
@given(st.floats(5.0, 60.0), angles, angles, speeds, st.floats(AF.bank_min_rad, AF.bank_max_rad),
       st.floats(-0.15, 0.15), st.sampled_from(("cylinder", "sphere")), angles)  # fmt: skip
def test_from_any_state_with_an_escape_the_guidance_never_flies_into_contact(dist, bearing, heading, v, bank, gamma,
                                                                             shape, goal_bearing):
    """The issue's invariant: a state from which some escape is clear (the check's definition) is never flown into
    contact within the horizon by the full guidance (APF + guard), in the plant of eqs. (1)-(11)."""
    ob = TOWER if shape == "cylinder" else Obstacle("sphere", 0.0, 0.0, -30.0, 10.0, name="sphere")
    r = ob.radius_m + dist
    n, e = r * math.cos(bearing), r * math.sin(bearing)
    goal = (80.0 * math.cos(goal_bearing), 80.0 * math.sin(goal_bearing), -30.0)
    guidance = Guidance(AF, G, Mission((goal, (goal[0] + 100.0, goal[1], -30.0))), (ob,))
    assert guidance.guard is not None
    dyn = Dynamics(AF)
    s = PlantState(n, e, -30.0, heading, v, gamma, bank, dyn.trim_thrust_n(v, gamma, bank))
    est = _estimate(s)
    if est.north_m ** 2 + est.east_m ** 2 < 0.0 or not guidance.guard.has_escape(est, _f0(guidance.guard, est)):
        return
    gs = guidance.initial_state()
    h = 1.0 / (RATE_HZ * SUB)
    for k in range(round(G.guard_horizon_s * RATE_HZ)):
        cmd, gs = guidance.step(gs, _estimate(s, k / RATE_HZ))
        for _ in range(SUB):
            s = dyn.step(s, cmd.thrust_n, cmd.bank_rad, cmd.gamma_rad, h)
            assert ob.surface(s.north_m, s.east_m, s.down_m)[0] > 0.0, (k, s)


def test_the_guard_sample_spacing_is_bounded():
    import pytest

    from apf_mav.core.gains import gains_from_mapping
    from apf_mav.errors import InputError

    assert gains_from_mapping({"guard_step_s": 0.1}, "gains").guard_step_s == 0.1
    for bad in (0.001, 2.0):
        with pytest.raises(InputError, match=r"guard_step_s must be within \[0.02, 1.0\]"):
            gains_from_mapping({"guard_step_s": bad}, "gains")


def test_a_pursuit_turn_feeds_forward_the_arc_through_the_goal():
    """The circle tangent to the velocity through a goal at distance d, eta off the heading, turns at
    2 v sin(eta) / d: what the heading loop (omega_psi eta) lacks of that is fed forward, and nothing while the
    goal is inside the turn circle (the hold) or within the acceptance radius."""
    g = Guidance(AF, G, Mission(((0.0, 0.0, -30.0),)), ())
    v = 14.0
    r = turn_radius_m(AF, v)
    fed = 0
    for d, eta_deg in ((30.0, 20.0), (20.0, 10.0), (40.0, 30.0), (3.0 * r, 20.0)):
        eta = math.radians(eta_deg)
        # the aircraft d from the goal, heading eta left of the goal's bearing (the goal on its right)
        est = VehicleEstimate(0.0, -d, 0.0, -30.0, -eta, v, 0.0, 0.0)
        rate = g._arc_rate(est, (0.0, 0.0, -30.0), 5.0)
        need = 2.0 * v * math.sin(eta) / d
        assert math.isclose(rate, need - G.omega_psi_per_s * eta if need > G.omega_psi_per_s * eta else 0.0,
                            abs_tol=1e-12)  # fmt: skip
        assert rate >= 0.0
        fed += rate > 0.0
    assert fed == 2  # near goals: the loop alone under-turns; far ones: it turns enough
    # the goal inside the turn circle: d < 2 R sin(eta)
    est = VehicleEstimate(0.0, -r, 0.0, -30.0, -math.radians(80.0), v, 0.0, 0.0)
    assert g._arc_rate(est, (0.0, 0.0, -30.0), 5.0) == 0.0
    est = VehicleEstimate(0.0, -4.0, 0.0, -30.0, -0.3, v, 0.0, 0.0)
    assert g._arc_rate(est, (0.0, 0.0, -30.0), 5.0) == 0.0


def test_a_climbing_turn_is_the_last_resort_where_no_gentler_escape_is_clear():
    """25 m from a tower's face, 9 deg off its centre at 13 m/s: full bank at the APF's level flight-path angle,
    a wings-level climb and the rest all meet the tower within the horizon; full bank at the full climb (a circle
    cos(20 deg) tighter) is clear. The guard takes it, flies clear of the tower in the plant, and the pre-flight
    check does not flag the start. Where a gentler escape is clear, it is never chosen."""
    from apf_mav.core.feasibility import check

    guard = Guard(AF, G, obstacle_params((TOWER,)))
    dyn = Dynamics(AF)
    s = PlantState(-35.0, 0.0, -20.0, math.radians(9.0), 13.0, 0.0, 0.0, dyn.trim_thrust_n(13.0, 0.0, 0.0))
    straight = Command(s.thrust_n, 0.0, 0.0, math.radians(9.0), 13.0, 1.0)
    est = _estimate(s)
    f0 = _f0(guard, est)
    cands = guard._escapes(est, 13.0, straight)
    clear = [c is not None and guard.predict(est, 13.0, *c, f0, 13.0).conflict_k > guard.n for c in cands]
    assert [ESCAPES[i] for i, ok in enumerate(clear) if ok] == ["right-climb"]
    state = None
    h = 1.0 / (RATE_HZ * SUB)
    closest = math.inf
    for k in range(6 * RATE_HZ):
        est = _estimate(s, k / RATE_HZ)
        cmd, state = guard.apply(est, straight, state, _f0(guard, est))
        if k == 0:
            assert state is not None and ESCAPES[state.escape] == "right-climb"
            assert cmd.bank_rad == AF.bank_max_rad and cmd.gamma_rad > 0.9 * AF.gamma_max_rad
        for _ in range(SUB):
            thrust = thrust_cmd_n(AF, G, s.airspeed_mps, cmd.speed_mps, cmd.load_factor, s.gamma_rad)
            s = dyn.step(s, thrust, cmd.bank_rad, cmd.gamma_rad, h)
            closest = min(closest, TOWER.surface(*s[:3])[0])
    assert closest > 0.0, closest
    m = Mission(((-35.0, 200.0, -20.0),))
    assert check(AF, G, m, (TOWER,), start=(-35.0, 0.0, -20.0), start_heading_rad=math.radians(9.0)) == []
    # flying in from farther out, the guard engages where a plain bank is still clear, and takes that
    for k in range(100):
        est = VehicleEstimate(k / RATE_HZ, -80.0 + k * 13.0 / RATE_HZ, 0.0, -20.0, 0.0, 13.0, 0.0, 0.0)
        cmd, state = guard.apply(est, straight._replace(heading_rad=0.0), None, _f0(guard, est))
        if state is not None:
            break
    assert state is not None and ESCAPES[state.escape] in ("right", "left"), state
