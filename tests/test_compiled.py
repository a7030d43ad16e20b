"""The compiled engine (issue 15: apf_mav.batch.compiled, numba) against the scalar core: every step of every
flight, and the same summary.

With numba (``pip install -e '.[test,fast]'``) the kernels run compiled, in one test, so that one process compiles
them (some seconds, then cached). Without it (the test extra, as CI installs it) they run as plain Python on a
smaller sample: their arithmetic is still checked against the scalar core's, the compiling is not."""

from __future__ import annotations

from dataclasses import replace

import pytest
from test_batch import flies_as_the_scalar_core, obstacle_flights, varied

from apf_mav.batch import BatchUnsupported, fly_groups
from apf_mav.batch.compiled import available, fly_compiled
from apf_mav.core.field import polygon_obstacle
from apf_mav.formats.scenario import load_scenario

NUMBA = available()


@pytest.mark.skipif(NUMBA, reason="numba is installed: the kernels run compiled (the test below)")
def test_the_kernels_as_plain_python_fly_as_the_scalar_core() -> None:
    """Without numba: four obstacle fields (a start by a tower, whose escape the safety layer flies; a waypoint
    by a sphere; on-leg; varied field and guard settings) for 25 s, two obstacle-free figure-eights with drawn
    settings, run as Python: every row within 1e-6 of the scalar core's, the same summary."""
    scs = [replace(sc, duration_s=25.0) for sc in (obstacle_flights()[k] for k in (0, 2, 4, 9))] + varied(15, 2)
    res = fly_compiled(scs, record=True, interpreted=True)
    assert flies_as_the_scalar_core(scs, res) > 0


@pytest.mark.skipif(not NUMBA, reason="the compiled engine is an optional extra (pip install 'apf-mav[fast]')")
def test_every_step_of_every_flight_is_the_scalar_cores_and_what_it_cannot_fly_is_refused() -> None:
    """The numpy engine's samples (14 obstacle fields: 8 geometries, 6 with varied field and guard settings; 12
    obstacle-free figure-eights with every setting drawn at random) and the paper's hemisphere, flown in one call:
    every row within 1e-6 of the scalar core's, the same steps and verdicts, the summary's values; the safety layer
    acts in the sample (full-bank escapes flown). A sweep's task flies in it what the batch engine flies. A prism
    is refused naming it, as the numpy engine refuses it."""
    scs = obstacle_flights() + varied(15, 12) + [load_scenario("paper-figure8-hemisphere")]
    res = fly_compiled(scs, record=True)
    escapes = flies_as_the_scalar_core(scs, res)
    assert escapes > 0 and res.success.any() and not res.success.all()
    # a sweep's task with engine = "compiled": the batch engine's flights in it, in one call, the rest left to sim
    both = [scs[0], load_scenario("arduplane-figure8"), scs[-1]]
    groups = fly_groups(both, "compiled")
    assert [(g, name) for g, _, name in groups] == [([0, 2], "compiled")]
    assert list(groups[0][1].steps) == [res.steps[0], res.steps[-1]]
    hemi = load_scenario("paper-figure8-hemisphere")
    prism = replace(hemi, obstacles=(polygon_obstacle("prism", ((0, 0), (30, 0), (0, 30)), height_m=40.0),))
    with pytest.raises(BatchUnsupported, match="paper-figure8-hemisphere.*compiled engine.*prism"):
        fly_compiled([load_scenario("paper-figure8"), prism])
