"""The batch engine (issue 15) against the scalar core: every step of every flight, and the same summary."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from apf_mav.batch import BatchUnsupported, fly_batch, unsupported
from apf_mav.drivers.sim import fly, scenario_summary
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


@pytest.fixture(scope="module")
def flown() -> tuple[list[Scenario], object]:
    scs = varied(15, 24) + [load_scenario("paper-figure8")]
    return scs, fly_batch(scs, record=True)


def test_every_step_of_every_flight_is_the_scalar_cores(flown) -> None:
    scs, res = flown
    worst = 0.0
    for sc, rows in zip(scs, res.rows):
        ref = np.array(fly(sc))
        assert rows.shape == ref.shape, sc.name  # the same steps: it ends where sim ends
        worst = max(worst, float(np.max(np.linalg.norm(rows[:, 1:4] - ref[:, 1:4], axis=1))))
        assert np.allclose(rows, ref, rtol=0.0, atol=1e-6), sc.name
        assert np.array_equal(rows[:, 13], ref[:, 13])  # the waypoint sequencing, step for step
    assert worst < 1e-6


def test_the_summary_is_the_scalar_cores(flown) -> None:
    scs, res = flown
    for i, (sc, rows) in enumerate(zip(scs, res.rows)):
        mine = scenario_summary(sc, [Row(*r) for r in rows], {})
        ref = scenario_summary(sc, fly(sc), {})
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
    wins = sum(scenario_summary(sc, [Row(*r) for r in rows], {})["success"] for sc, rows in zip(scs, res.rows))
    assert 3 <= wins < len(scs)  # both kinds of flight compared: 5 of the 25 succeed


def test_what_it_does_not_fly_it_refuses_naming_the_setting() -> None:
    hemi = load_scenario("paper-figure8-hemisphere")
    assert unsupported(hemi) == "obstacles"
    with pytest.raises(BatchUnsupported, match="paper-figure8-hemisphere.*obstacles"):
        fly_batch([load_scenario("paper-figure8"), hemi])
    cruise = replace(load_scenario("paper-figure8"), airframe=builtin_airframe("arduplane-sitl-plane"))
    assert "cruise speed" in (unsupported(cruise) or "")
    escape = load_scenario("paper-figure8")
    escape = replace(escape, gains=replace(escape.gains, escape_after_s=20.0))
    assert unsupported(escape) == "gains.escape_after_s > 0"
