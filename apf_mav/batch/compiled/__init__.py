"""The compiled engine (issue 15): the batch engine's flights in machine code, one flight at a time.

The numpy engine (:mod:`apf_mav.batch.engine`) pays a fixed cost per step for every array operation, whatever the
number of flights it holds: the 300-field benchmark's bar (3 s on 2 cores, about 5 us per flight-step) is beyond
it. Here each flight is a plain loop over its steps, the arithmetic of :func:`apf_mav.batch.engine.fly_batch`
(which is the scalar core's, ``tests/test_batch.py``) written per flight and compiled by
`numba <https://numba.pydata.org>`_, the flights spread over the cores (``prange``). It flies what the numpy engine
flies, and an airframe with a cruise speed too (the leg speeds and the fly-by turns), and refuses the rest
(:func:`apf_mav.batch.unsupported`); ``tests/test_compiled.py`` checks it against the scalar core step for step.

* :mod:`.step`: the guidance step (sequencing, attraction, descent orbit, pursuit arc, turn-circle hold, eq. (16)'s
  filter, altitude floor, command law, speed integral), which the bridge's ``--guidance compiled`` runs too
  (:mod:`.guidance`);
  :mod:`.cruise`: the fly-by turn and the cruise velocity;
* :mod:`.flight`: the plant (eqs. 1-11, RK4) and each flight's loop over its steps, the summary's running values;
* :mod:`.field`: the obstacles' surfaces, the look-ahead and the swirl repulsion;
* :mod:`.guard`: the last-resort safety layer.

numba is an optional extra (``pip install 'apf-mav[fast]'``), imported with this package only; it compiles the
kernels once per machine (cached beside them: the first call takes some seconds).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...errors import InputError
from ...formats.scenario import Scenario
from ..engine import BatchResult, refuse_unsupported, result
from ..params import Params
from .common import INSTALL, njit, parameters

__all__ = ["available", "fly_compiled", "kernel_args", "parameters", "warm"]


def available() -> bool:
    """Whether numba is installed (the compiled engine can fly)."""
    return njit is not None


def fly_compiled(scenarios: list[Scenario], *, record: bool = False, interpreted: bool = False) -> BatchResult:
    """Fly every scenario in the compiled engine: :func:`apf_mav.batch.engine.fly_batch`'s result;
    :class:`BatchUnsupported` for one it does not fly, and an InputError (exit 2) without numba. ``interpreted``:
    without numba, run the kernels as plain Python instead (hundreds of times slower: the test suite checks their
    arithmetic so where numba is not installed); with numba they run compiled all the same."""
    if njit is None and not interpreted:
        raise InputError("engine", INSTALL)
    from .flight import fly_all

    refuse_unsupported(scenarios, "the compiled engine", compiled=True)
    args = kernel_args(scenarios, record)
    fly_all(*args)
    _, _, _, _, n_wp, _, _, _, _, _, _, _, reached_t, closest, min_clear, rows, _, steps, out_f, outside, _ = args
    return result(scenarios, n_wp, steps, reached_t, closest, out_f[:, 0], out_f[:, 1], out_f[:, 2], outside,
                  min_clear, [rows[i, : steps[i]].copy() for i in range(len(scenarios))] if record else None)


def kernel_args(scenarios: list[Scenario], record: bool = False) -> tuple[Any, ...]:
    """:func:`.flight.fly_all`'s arguments for ``scenarios`` (checked by the caller): their parameters, starts and
    obstacles, and the arrays the kernel fills in place (the plant states, the waypoints' reach times and closest
    approaches, each obstacle's least clearance, the rows when recording, the steps, path, speed, altitude and
    limits)."""
    from sitl_plant.dynamics import Dynamics

    from ...drivers.sim import initial_plant_state
    from .field import pack_obstacles

    p = Params(scenarios)
    N, W = p.n, p.wps.shape[1]
    par = parameters(p)
    s = np.array([list(initial_plant_state(sc, Dynamics(sc.airframe, sc.wind_ned_mps))) for sc in scenarios])
    dt = np.array([1.0 / sc.control_rate_hz for sc in scenarios])
    sub = np.array([sc.plant_substeps for sc in scenarios], dtype=np.int64)
    steps_max = np.array([int(math.floor(sc.duration_s * sc.control_rate_hz + 1e-9)) for sc in scenarios])
    check_after = np.array([sc.success.speed_check_after_s for sc in scenarios], dtype=float)
    obs = pack_obstacles([sc.obstacles for sc in scenarios])
    m = np.array([len(sc.obstacles) for sc in scenarios], dtype=np.int64)
    reached_t, closest = np.full((N, W), np.nan), np.full((N, W), math.inf)
    min_clear = np.full((N, obs.shape[1]), math.inf)
    rows = np.zeros((N, int(steps_max.max()) + 1, 17) if record else (1, 1, 17))
    steps, out_f, outside = np.zeros(N, dtype=np.int64), np.zeros((N, 3)), np.zeros(N, dtype=bool)
    return (par, p.wps, p.radii, p.leg_v, p.n_wp.astype(np.int64), s, dt, sub, steps_max.astype(np.int64),
            check_after, obs, m, reached_t, closest, min_clear, rows, record, steps, out_f, outside,
            int(p.g_n.max()))  # fmt: skip


def warm() -> None:
    """Compile the kernels (or load them from numba's cache) by flying one short flight beside an obstacle: a
    sweep does it before its processes start, so that they load the kernels rather than each compile them at once
    on a machine's first sweep (numba's cache has no lock)."""
    from dataclasses import replace

    from ...formats.scenario import load_scenario

    sc = load_scenario("paper-figure8-hemisphere")
    fly_compiled([replace(sc, duration_s=0.2)])
