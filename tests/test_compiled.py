"""The compiled engine (issue 15: apf_mav.batch.compiled, numba) against the scalar core: every step of every
flight, and the same summary.

With numba (``pip install -e '.[test,fast]'``) the kernels run compiled, in one test, so that one process compiles
them (some seconds, then cached). Without it (the test extra, as CI installs it) they run as plain Python on a
smaller sample: their arithmetic is still checked against the scalar core's, the compiling is not."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_batch import flies_as_the_scalar_core, obstacle_flights, varied

from apf_mav.batch import BatchUnsupported, fly_batch, fly_groups
from apf_mav.batch.compiled import available, fly_compiled
from apf_mav.batch.compiled.guidance import CompiledGuidance
from apf_mav.core.atmosphere import eas_to_tas
from apf_mav.core.field import Obstacle, polygon_obstacle
from apf_mav.core.gains import Gains
from apf_mav.core.guidance import Guidance
from apf_mav.core.mission import Mission
from apf_mav.core.traffic import Track
from apf_mav.core.types import GuidanceState, LegProgress, VehicleEstimate
from apf_mav.drivers.sim import fly
from apf_mav.errors import InputError
from apf_mav.formats.scenario import Scenario, load_scenario

NUMBA = available()


@pytest.mark.skipif(NUMBA, reason="numba is installed: the kernels run compiled (the test below)")
def test_the_kernels_as_plain_python_fly_as_the_scalar_core() -> None:
    """Without numba: four obstacle fields (a start by a tower, whose escape the safety layer flies; a waypoint
    by a sphere; on-leg; varied field and guard settings) for 25 s, two obstacle-free figure-eights with drawn
    settings, run as Python: every row within 1e-6 of the scalar core's, the same summary."""
    scs = [replace(sc, duration_s=25.0) for sc in (obstacle_flights()[k] for k in (0, 2, 4, 9))] + varied(15, 2)
    scs += cruise_flights(False)[1:]
    res = fly_compiled(scs, record=True, interpreted=True)
    assert flies_as_the_scalar_core(scs, res) > 0


@pytest.mark.skipif(not NUMBA, reason="the compiled engine is an optional extra (pip install 'apf-mav[fast]')")
def test_every_step_of_every_flight_is_the_scalar_cores_and_what_it_cannot_fly_is_refused() -> None:
    """The numpy engine's samples (14 obstacle fields: 8 geometries, 6 with varied field and guard settings; 12
    obstacle-free figure-eights with every setting drawn at random), the paper's hemisphere and airframes with a
    cruise speed (ArduPlane's figure-eight with a speed change, obstacle fields flown by PX4's airplane), flown in one
    call: every row within 1e-6 of the scalar core's, the same steps and verdicts, the summary's values; the safety
    layer acts in the sample (full-bank escapes flown). A sweep's task flies in it what the compiled engine flies
    (not the intruders). A prism is refused naming it, as the numpy engine refuses it."""
    scs = obstacle_flights() + varied(15, 12) + [load_scenario("paper-figure8-hemisphere")] + cruise_flights(True)
    res = fly_compiled(scs, record=True)
    escapes = flies_as_the_scalar_core(scs, res)
    assert escapes > 0 and res.success.any() and not res.success.all()
    # a sweep's task with engine = "compiled": the batch engine's flights in it, in one call, the rest left to sim
    both = [scs[0], load_scenario("traffic-crossing"), scs[-1]]
    groups = fly_groups(both, "compiled")
    assert [(g, name) for g, _, name in groups] == [([0, 2], "compiled")]
    assert list(groups[0][1].steps) == [res.steps[0], res.steps[-1]]
    with pytest.raises(BatchUnsupported, match="cruise speed"):  # which the numpy engine does not fly
        fly_batch([scs[-1]])
    hemi = load_scenario("paper-figure8-hemisphere")
    prism = replace(hemi, obstacles=(polygon_obstacle("prism", ((0, 0), (30, 0), (0, 30)), height_m=40.0),))
    with pytest.raises(BatchUnsupported, match="paper-figure8-hemisphere.*compiled engine.*prism"):
        fly_compiled([load_scenario("paper-figure8"), prism])


def estimates(sc: Scenario, tas: Callable[[float], float]) -> list[VehicleEstimate]:
    """The estimates of the scalar core's own flight of ``sc`` (its rows' true states, the altitude made down),
    each with the true-airspeed factor ``tas(alt)``."""
    return [VehicleEstimate(r[0], r[1], r[2], -r[3], r[4], r[5], r[6], r[7], tas(r[3])) for r in fly(sc)]


def same_state(a: GuidanceState, b: GuidanceState, m: int) -> bool:
    """Two guidance states alike within 1e-9 (the senses as latched per obstacle: none latched is () or zeros)."""
    def senses(s: tuple[int, ...]) -> tuple[int, ...]:
        return tuple(s) + (0,) * (m - len(s))

    ua, ub = a.desired_velocity_ned, b.desired_velocity_ned
    close = (ua is None and ub is None) or (ua is not None and ub is not None and np.allclose(ua, ub, 0.0, 1e-9))
    ga, gb = a.guard, b.guard
    guards = (ga is None and gb is None) or (ga is not None and gb is not None and ga.escape == gb.escape
                                             and np.allclose(ga[1:], gb[1:], 0.0, 1e-9))  # fmt: skip
    return (close and guards and a.wp_index == b.wp_index and a.t_last_s == b.t_last_s
            and senses(a.senses) == senses(b.senses) and a.best_dist_m == pytest.approx(b.best_dist_m, abs=1e-9)
            and a.speed_i_n == pytest.approx(b.speed_i_n, abs=1e-9))  # fmt: skip


def step_both(sc: Scenario, ests: list[VehicleEstimate], traffic_at: Callable[[int], tuple[Track, ...]] = lambda k: (),
              ) -> dict[str, int]:  # fmt: skip
    """The core and the compiled guidance stepped along ``ests``, each from its own state: every command and state
    alike within 1e-9. What the flight met: steps in an escape, with senses latched, with a waypoint reached."""
    core = Guidance(sc.airframe, sc.gains, sc.mission, sc.obstacles)
    fast = CompiledGuidance(sc.airframe, sc.gains, sc.mission, sc.obstacles, interpreted=not NUMBA)
    ga, gb = core.initial_state(), fast.initial_state()
    seen = {"escape": 0, "latched": 0, "reached": 0}
    for k, est in enumerate(ests):
        tr = traffic_at(k)
        ca, ga2 = core.step(ga, est, tr)
        cb, gb2 = fast.step(gb, est, tr)
        assert np.allclose(ca, cb, rtol=0.0, atol=1e-9), (sc.name, k, ca, cb)
        assert same_state(ga2, gb2, len(sc.obstacles)), (sc.name, k, ga2, gb2)
        seen["escape"] += ga2.guard is not None
        seen["latched"] += any(ga2.senses)
        seen["reached"] += ga2.wp_index > ga.wp_index
        seen["cruise"] = seen.get("cruise", 0) + (ga2.start_ned is not None)
        ga, gb = ga2, gb2
    return seen


def test_the_bridges_compiled_guidance_step_is_the_cores_in_the_isa() -> None:
    """CompiledGuidance (issue 12: the bridge's step compiled) along whole flights' estimates, each with the ISA's
    true-airspeed factor at 2000 m more than its altitude (1.10-1.12), or at sea level: every command and state
    within 1e-9 of the core's. The flights: obstacle fields of the hard geometries, with drawn field and guard
    settings; the safety layer's escapes, the latched senses and the waypoints all met. Without numba the kernels
    run as Python on fewer steps."""
    flights = obstacle_flights()
    picks = (2, 5, 8, 10, 12) if NUMBA else (5, 10)
    scs = [flights[i] if NUMBA else replace(flights[i], duration_s=25.0) for i in picks] + cruise_flights(NUMBA)
    seen = {"escape": 0, "latched": 0, "reached": 0, "cruise": 0}
    for sc in scs:
        for tas in ((lambda alt: eas_to_tas(alt + 2000.0)), (lambda alt: 1.0)):
            for key, n in step_both(sc, estimates(sc, tas)).items():
                seen[key] += n
    assert all(n > 0 for n in seen.values()), seen


def cruise_flights(long: bool) -> list[Scenario]:
    """Airframes with a cruise speed (the leg speeds and the fly-by turns): ArduPlane's figure-eight with the speed
    changed to 18 m/s from the fifth leg, and obstacle fields flown by PX4's SIH airplane (12 m/s cruise)."""
    ap = load_scenario("arduplane-figure8")
    speeds = tuple(None if k < 4 else 18.0 for k in range(len(ap.mission)))
    ap = replace(ap, mission=replace(ap.mission, speeds_mps=speeds), duration_s=ap.duration_s if long else 40.0)
    px4 = load_scenario("px4-figure8").airframe
    fields = [replace(obstacle_flights()[i], airframe=px4, duration_s=60.0 if long else 25.0) for i in (5, 10)]
    return [ap, *fields]


def test_what_the_compiled_guidance_does_not_fly_its_step_leaves_to_the_core() -> None:
    """A step with traffic, an estimate with NaN in it, or a state with the escape mode's progress is the core's
    step, and the compiled step goes on from the state the core left; a configuration it does not fly is refused in
    one line naming --guidance and the setting."""
    sc = replace(obstacle_flights()[2], duration_s=12.0 if NUMBA else 6.0)
    ests = estimates(sc, lambda alt: 1.0)
    ests[40] = ests[40]._replace(airspeed_mps=math.nan)
    e0 = ests[0]
    intruder = (Track("x", 0.0, e0.north_m + 60.0, e0.east_m, e0.down_m, -14.0, 0.0, 0.0),)
    seen = step_both(sc, ests, lambda k: intruder if 20 <= k < 30 else ())
    assert seen["reached"] >= 0
    fast = CompiledGuidance(sc.airframe, sc.gains, sc.mission, sc.obstacles, interpreted=not NUMBA)
    core = Guidance(sc.airframe, sc.gains, sc.mission, sc.obstacles)
    gs = core.initial_state()._replace(progress=LegProgress(50.0, 0.0))
    assert fast.step(gs, ests[0]) == core.step(gs, ests[0])
    with pytest.raises(InputError, match=r"--guidance.*capture_pass_radii"):
        CompiledGuidance(sc.airframe, replace(sc.gains, capture_pass_radii=3.0), sc.mission, sc.obstacles,
                         interpreted=True)  # fmt: skip
    prism = (polygon_obstacle("prism", ((0, 0), (30, 0), (0, 30)), height_m=40.0),)
    with pytest.raises(InputError, match=r"--guidance.*prism"):
        CompiledGuidance(sc.airframe, sc.gains, sc.mission, prism, interpreted=True)


def test_the_compiled_guidance_without_numba_says_how_to_install_it(monkeypatch) -> None:
    import apf_mav.batch.compiled.guidance as cg

    monkeypatch.setattr(cg, "njit", None)
    sc = load_scenario("paper-figure8")
    with pytest.raises(InputError, match=r"--guidance.*pip install 'apf-mav\[fast\]'"):
        cg.CompiledGuidance(sc.airframe, sc.gains, sc.mission)


@settings(max_examples=300 if NUMBA else 100, deadline=None)
@given(st.tuples(*[st.floats(allow_nan=False, allow_infinity=False)] * 7),
       st.lists(st.tuples(*[st.floats(-1e4, 1e4)] * 3), min_size=1, max_size=4), st.floats(0.0, 5.0),
       st.booleans(), st.floats(0.0, 3.0))  # fmt: skip
def test_the_compiled_guidance_commands_stay_within_limits_for_any_finite_state(state, wps, tau, cruise,
                                                                                ratio) -> None:  # type: ignore[no-untyped-def]  # fmt: skip
    """As the core's (tests/test_law.py): from any finite state, by any waypoints, with or without a cruise speed
    and any true-airspeed factor, every command of three steps is finite and within the airframe's limits (a state
    so far out that the kernel's arithmetic fails is the core's step)."""
    af = load_scenario("arduplane-figure8").airframe if cruise else load_scenario("paper-figure8").airframe
    obstacles = (Obstacle("hemisphere", 0.0, 0.0, 0.0, 15.0), Obstacle("cylinder", 50.0, -20.0, 0.0, 5.0, 60.0),
                 Obstacle("sphere", -30.0, 40.0, -25.0, 8.0))  # fmt: skip
    g = CompiledGuidance(af, Gains(velocity_tau_s=tau), Mission(tuple(wps)), obstacles, interpreted=not NUMBA)
    gs = g.initial_state()
    for k in range(3):
        with np.errstate(all="ignore"):  # as plain Python (no numba) the kernels' overflows are numpy's warnings
            cmd, gs = g.step(gs, VehicleEstimate(0.04 * k, *state, ratio))
        assert all(math.isfinite(x) for x in cmd), cmd
        assert af.thrust_min_n <= cmd.thrust_n <= af.thrust_max_n and af.bank_min_rad <= cmd.bank_rad <= af.bank_max_rad
        assert af.gamma_min_rad <= cmd.gamma_rad <= af.gamma_max_rad and 0.0 <= cmd.load_factor <= af.load_factor_max
        assert af.speed_min_mps <= cmd.speed_mps <= af.speed_max_mps
