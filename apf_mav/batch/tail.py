"""The batch engine's last few flights, flown on by the scalar core.

The engine pays a fixed cost per step whatever the number of flights it holds (about 3 ms with obstacles here,
``MIN_BATCH``'s note), while the scalar core costs some 40-70 us per flight-step: with a few flights left, the
engine steps at a few per cent of its throughput for as long as the longest of them flies (the 300-field
benchmark's longest flight is two and a half times its median). Once no flight is queued and at most ``tail``
still fly, :func:`hand_on` gives each to :func:`apf_mav.drivers.sim.fly` at the step it is at, with its plant
state and guidance state, and the summary's running values go on from the rows the scalar core flies, counted as
the engine counts them (``tests/test_batch.py`` checks the handed-on flights against the scalar core's).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..formats.scenario import Scenario
from ..formats.trajectory import LIMIT_TOL as TOL
from .field import Obstacles, surfaces

TAIL = 32
"""The flights from which on the scalar core flies the last of a batch (:mod:`.tail`): the engine's cost per step
falls little with the flights it holds, and at 32 the scalar core takes about as long. Measured on the 300-field
benchmark (2 processes of 150 flights, wall seconds, two runs): 0 (never) 15.6 and 18.2 s; 16: 13.9 s; 24: 12.6 s;
32: 12.3 and 13.1 s; 48: 13.3 s; 64: 13.5 s; 96: 13.1 s."""


def hand_on(scenarios: list[Scenario], st: dict[str, Any], p: Any, ob_all: Obstacles, final: dict[str, Any],
            rows: list[list[Any]] | None) -> None:  # fmt: skip
    """Fly every active lane of ``st`` (lane parameters ``p``) to its end in the scalar core, and write its results
    into ``final`` (and its rows into ``rows``, when recording)."""
    from sitl_plant.dynamics import PlantState

    from ..core.types import GuardState, GuidanceState
    from ..drivers.sim import fly

    for i in np.nonzero(st["active"])[0]:
        gid = int(st["gid"][i])
        sc = scenarios[gid]
        m = len(sc.obstacles)
        esc = int(st["esc"][i])
        gs = GuidanceState(
            int(st["idx"][i]), float(st["best"][i]),
            tuple(float(x) for x in st["u_prev"][i]) if st["have_u"][i] else None,
            None if math.isnan(st["t_prev"][i]) else float(st["t_prev"][i]),
            tuple(int(x) for x in st["senses"][i][:m]) if sc.gains.rotation_latch else (),
            None, None, GuardState(esc, float(st["esc_gam"][i]), float(st["esc_bank"][i])) if esc else None, None,
            float(st["speed_i"][i]),
        )  # fmt: skip
        flown = fly(sc, resume=(int(st["k"][i]), PlantState(*(float(x) for x in st["s"][i])), gs))
        a = np.array(flown, dtype=float)
        t, n, e, d, v = a[:, 0], a[:, 1], a[:, 2], -a[:, 3], a[:, 5]
        # the waypoints reached, and the closest approach to the one each row flies to (after its sequencing)
        reached_t, closest = st["reached_t"][i].copy(), st["closest"][i].copy()
        idx, n_wp, wps = int(st["idx"][i]), int(p.n_wp[i]), p.wps[i]
        for r in flown:
            for j in range(idx, r.wp_index):
                reached_t[j] = r.t_s
            idx = r.wp_index
            if idx < n_wp:
                gn, ge, gd = wps[idx]
                dist = math.sqrt((r.north_m - gn) ** 2 + (r.east_m - ge) ** 2 + (-r.alt_m - gd) ** 2)
                closest[idx] = min(closest[idx], dist)
        path = float(st["path"][i])
        for x in np.sqrt(((np.diff(np.stack([n, e, d], axis=1), axis=0)) ** 2).sum(axis=1)):
            path += x
        fast = v[t >= st["check_after"][i]]
        bmin, bmax, gmin, gmax, tmin, tmax = p.bmin[i], p.bmax[i], p.gmin[i], p.gmax[i], p.tmin[i], p.tmax[i]
        out = False
        for col, lo, hi in ((7, bmin, bmax), (11, bmin, bmax), (6, gmin, gmax), (10, gmin, gmax), (8, tmin, tmax),
                            (12, tmin, tmax)):  # fmt: skip
            out = out or bool(((a[:, col] < lo - TOL) | (a[:, col] > hi + TOL)).any())
        min_clear = st["min_clear"][i]
        if ob_all.m:
            min_clear = np.minimum(min_clear, surfaces(ob_all.take(np.full(len(a), gid)), n, e, d)[0].min(axis=0))
        final["steps"][gid] = st["steps"][i] + len(a)
        final["reached_t"][gid], final["closest"][gid], final["path"][gid] = reached_t, closest, path
        final["min_v"][gid] = min(float(st["min_v"][i]), float(fast.min())) if fast.size else st["min_v"][i]
        final["min_alt"][gid] = min(float(st["min_alt"][i]), float((-d).min()))
        final["outside"][gid] = bool(st["outside"][i]) or out
        final["min_clear"][gid] = min_clear
        if rows is not None:
            rows[gid].extend(tuple(r) for r in flown)
