"""The batch engine (issue 15) against the scalar core: every step of every flight, and the same summary."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from apf_mav.batch import BatchResult, BatchUnsupported, fly_batch, unsupported
from apf_mav.core.field import polygon_obstacle
from apf_mav.drivers.sim import fly, scenario_summary
from apf_mav.fields import random_field
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.scenario import Scenario, load_scenario
from apf_mav.formats.trajectory import Row


def varied(seed: int, k: int) -> list[Scenario]:
    """``k`` obstacle-free flights around the paper's figure-eight, every setting the batch engine flies drawn at
    random: start, wind, control rate and plant sub-steps, airframe mass and lags, gains, switches, radius."""
    rng = random.Random(seed)
    base = load_scenario("paper-figure8")
    out = []
    for i in range(k):
        s = base.start
        start = replace(s, north_m=s.north_m + rng.uniform(-20, 20), east_m=s.east_m + rng.uniform(-20, 20),
                        heading_rad=rng.uniform(-math.pi, math.pi), airspeed_mps=rng.uniform(12.5, 18.0))  # fmt: skip
        af = replace(base.airframe, mass_kg=base.airframe.mass_kg * rng.uniform(0.8, 1.3),
                     tau_bank_s=rng.uniform(0.3, 1.2), tau_gamma_s=rng.uniform(0.3, 1.2))  # fmt: skip
        g = replace(base.gains, attraction_n_per_m=rng.uniform(0.5, 2.0),
                    attraction_cap_m=rng.choice([0.0, 30.0, 60.0]), omega_psi_per_s=rng.uniform(0.4, 1.2),
                    omega_gamma_per_s=rng.uniform(0.5, 1.5),
                    turn_circle_hold=rng.random() < 0.8, pursuit_arc=rng.random() < 0.8,
                    ground_floor_m=rng.choice([0.0, 3.0]), speed_integral_per_s2=rng.choice([0.0, 0.1, 0.3]),
                    speed_protect_mps=rng.choice([0.0, 0.5]),
                    velocity_tau_s=rng.choice([0.0, 0.0, 0.5, 2.0]))  # fmt: skip
        mission = replace(base.mission, acceptance_radius_m=rng.uniform(3.0, 8.0))
        out.append(replace(base, name=f"varied-{seed}-{i}", start=start, airframe=af, gains=g, mission=mission,
                           wind_ned_mps=(rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(-0.5, 0.5)),
                           control_rate_hz=rng.choice([20.0, 25.0, 50.0]), plant_substeps=rng.choice([1, 2]),
                           duration_s=rng.uniform(40.0, 120.0)))  # fmt: skip
    return out


def test_every_step_and_the_summary_of_every_flight_are_the_scalar_cores() -> None:
    """25 obstacle-free flights (every setting the engine flies drawn at random, and the paper's): every step within
    1e-6 of the scalar core's, the waypoint sequencing step for step, and the summary's every value. (One test: with
    --dist worksteal, flights shared by two tests through a fixture are flown again by each process that takes one.)"""
    scs = varied(15, 24) + [load_scenario("paper-figure8")]
    res = fly_batch(scs, record=True)
    refs = [fly(sc) for sc in scs]
    worst = 0.0
    for sc, rows, flown_rows in zip(scs, res.rows, refs):
        ref = np.array(flown_rows)
        assert rows.shape == ref.shape, sc.name  # the same steps: it ends where sim ends
        worst = max(worst, float(np.max(np.linalg.norm(rows[:, 1:4] - ref[:, 1:4], axis=1))))
        assert np.allclose(rows, ref, rtol=0.0, atol=1e-6), sc.name
        assert np.array_equal(rows[:, 13], ref[:, 13])  # the waypoint sequencing, step for step
    assert worst < 1e-6
    wins = 0
    for i, (sc, rows) in enumerate(zip(scs, res.rows)):
        mine = scenario_summary(sc, [Row(*r) for r in rows], {})
        ref = scenario_summary(sc, refs[i], {})
        wins += mine["success"]
        assert mine["success"] == ref["success"] and mine["failures"] == ref["failures"], sc.name
        assert mine["waypoints_reached"] == ref["waypoints_reached"] == res.waypoints_reached[i]
        assert res.success[i] == ref["success"] and res.within_limits[i] == ref["within_limits"], sc.name
        assert res.min_alt_m[i] == pytest.approx(ref["min_alt_m"], abs=1e-6)
        late = ref["speed_mps"]["min_after_check"]
        assert res.min_speed_after_check_mps[i] == pytest.approx(late if late is not None else math.inf, abs=1e-6)
        for w, (a, b) in enumerate(zip(mine["waypoints"], ref["waypoints"])):
            assert a["closest_approach_m"] == pytest.approx(b["closest_approach_m"], abs=1e-6)
            closest = res.closest_m[i, w]
            assert (closest if math.isfinite(closest) else None) == pytest.approx(b["closest_approach_m"], abs=1e-6)
            assert (None if math.isnan(res.reached_t_s[i, w]) else res.reached_t_s[i, w]) == b["time_s"]
        assert mine["path_length_m"] == pytest.approx(ref["path_length_m"], abs=1e-6)
        assert res.path_length_m[i] == pytest.approx(ref["path_length_m"], abs=1e-6)
        assert res.steps[i] == ref["steps"]
    assert 3 <= wins < len(scs)  # both kinds of flight compared: 5 of the 25 succeed


def obstacle_flights() -> list[Scenario]:
    """Benchmark fields of every geometry class (issue 12's mix), each flown for 60 s, and some with the field's
    switches and gains drawn at random: every branch of the repulsion, the hold beside surfaces, the look-ahead,
    the speed cap and the safety layer (its escapes, the wait, the release)."""
    rng = random.Random(12)
    out = []
    for i in (0, 1, 4, 7, 10, 2, 13, 16):  # on-leg, the four hard geometries, plain
        sc = random_field(7, i)
        out.append(replace(sc, duration_s=60.0))
    for _ in range(6):
        sc = random_field(9, rng.randrange(300))
        g = replace(sc.gains, influence_m=rng.uniform(15.0, 50.0), repulsion_n=rng.uniform(60.0, 200.0),
                    rotation_latch=rng.random() < 0.6, swirl_head_on=rng.random() < 0.6,
                    lookahead_s=rng.choice([0.0, 1.0, 2.0]), speed_from_attraction=rng.random() < 0.7,
                    goal_repulsion_m=rng.choice([0.0, 60.0]), guard_horizon_s=rng.choice([0.0, 2.0, 3.0]),
                    guard_wait_s=rng.choice([0.0, 0.25]), guard_margin_m=rng.uniform(2.0, 6.0))  # fmt: skip
        out.append(replace(sc, name=f"{sc.name}-varied", gains=g, duration_s=60.0))
    return out


def flies_as_the_scalar_core(scs: list[Scenario], res: BatchResult) -> int:
    """Every flight of ``res`` (flown with its rows) against the scalar core's own: every row within 1e-6, the
    verdict, the waypoints reached, the path, the lowest altitude and the clearance. How many command rows beside
    obstacles are at full bank (the safety layer's escapes)."""
    escapes = 0
    for i, sc in enumerate(scs):
        ref = fly(sc)
        a = np.array(ref)
        assert res.rows[i].shape == a.shape, sc.name
        assert np.allclose(res.rows[i], a, rtol=0.0, atol=1e-6), sc.name
        su = scenario_summary(sc, ref, {})
        assert bool(res.success[i]) == su["success"], sc.name
        assert int(res.waypoints_reached[i]) == su["waypoints_reached"], sc.name
        assert res.path_length_m[i] == pytest.approx(su["path_length_m"], abs=1e-6), sc.name
        assert res.min_alt_m[i] == pytest.approx(su["min_alt_m"], abs=1e-6), sc.name
        clear = min([o["min_clearance_m"] for o in su["obstacles"]] + [math.inf])
        assert res.min_clearance_m[i] == pytest.approx(clear, abs=1e-6), sc.name
        if sc.obstacles:
            escapes += int(np.sum(np.isclose(np.abs(res.rows[i][:, 11]), sc.airframe.bank_max_rad)))
    return escapes


def test_obstacle_fields_fly_as_the_scalar_core_step_for_step() -> None:
    """Every step and the verdict and clearance of each field as the scalar core's. And the sample is not one where
    the guard never acts: the flown bank differs from what the APF alone would command somewhere (the escapes at
    full bank), and a field is failed, so both verdicts are compared. (One test: with --dist worksteal, a fixture
    shared by two tests is flown again by each process that takes one.)"""
    scs = obstacle_flights()
    res = fly_batch(scs, record=True)
    assert flies_as_the_scalar_core(scs, res) > 0
    assert res.success.any() and not res.success.all()


def test_what_it_does_not_fly_it_refuses_naming_the_setting() -> None:
    hemi = load_scenario("paper-figure8-hemisphere")
    assert unsupported(hemi) is None
    prism = replace(hemi, obstacles=(polygon_obstacle("prism", ((0, 0), (30, 0), (0, 30)), height_m=40.0),))
    assert "prism" in (unsupported(prism) or "")
    with pytest.raises(BatchUnsupported, match="paper-figure8-hemisphere.*prism"):
        fly_batch([load_scenario("paper-figure8"), prism])
    paper = replace(hemi, gains=replace(hemi.gains, repulsion="paper"))
    assert "gains.repulsion" in (unsupported(paper) or "")
    cruise = replace(load_scenario("paper-figure8"), airframe=builtin_airframe("arduplane-sitl-plane"))
    assert "cruise speed" in (unsupported(cruise) or "")
    escape = load_scenario("paper-figure8")
    escape = replace(escape, gains=replace(escape.gains, escape_after_s=20.0))
    assert unsupported(escape) == "gains.escape_after_s > 0"


def test_flights_through_fewer_lanes_fly_the_same() -> None:
    """Two lanes for six flights of different lengths (a flight that ends gives its lane to the next): the rows and
    the summaries are those of all six at once, to the bit."""
    scs = [replace(random_field(7, i), duration_s=6.0 + 3.0 * i) for i in range(6)]
    a, b = fly_batch(scs, record=True), fly_batch(scs, record=True, lanes=2)
    for ra, rb in zip(a.rows, b.rows):
        assert np.array_equal(ra, rb)
    for name in ("steps", "waypoints_reached", "path_length_m", "min_alt_m", "min_clearance_m", "success"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.closest_m, b.closest_m) and np.array_equal(a.reached_t_s, b.reached_t_s, equal_nan=True)


def test_the_last_few_flights_handed_on_to_the_scalar_core_fly_the_same(monkeypatch) -> None:
    """``tail``: once at most that many fly, the scalar core flies them on from their plant and guidance states and
    the summary's running values go on: the same flights as the scalar core's own. The hand-over is checked to
    carry an escape running and latched senses (obstacle fields of 18-25 s, 4 of 8 handed on at 21 s), and the
    filtered velocity and the speed integral (figure-eights with drawn settings)."""
    import apf_mav.batch.engine as engine

    handed = []

    def spy(scenarios, st, *args):  # type: ignore[no-untyped-def]
        a = st["active"]
        handed.append((int(a.sum()), (st["esc"][a] != 0).sum(), (st["senses"][a] != 0).any(axis=1).sum(),
                       st["have_u"][a].sum(), (st["speed_i"][a] != 0).sum()))  # fmt: skip
        return hand_on(scenarios, st, *args)

    hand_on = engine.hand_on
    monkeypatch.setattr(engine, "hand_on", spy)
    fields = [replace(sc, duration_s=18.0 + 1.0 * i) for i, sc in enumerate(obstacle_flights()[:8])]
    free = [replace(sc, duration_s=20.0 + 2.0 * i) for i, sc in enumerate(varied(15, 8))]
    for scs in (fields, free):
        flies_as_the_scalar_core(scs, fly_batch(scs, record=True, tail=len(scs) // 2))
    (n, escapes, senses, _, _), (m, _, _, filtered, integral) = handed
    assert n == 4 and escapes >= 1 and senses >= 1
    assert m == 4 and filtered == 4 and integral >= 1
