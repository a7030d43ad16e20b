"""The bridge's guidance step compiled (issue 12): :class:`CompiledGuidance`, a
:class:`~apf_mav.core.guidance.Guidance` whose :meth:`~CompiledGuidance.step` runs the compiled engine's guidance
step (:func:`.step.step_once`) on the estimate, in some microseconds where the Python core takes hundreds with ten
obstacles in range (``tools/bench_sim.py``).

It is the same guidance, written once more for numba and held equal to the core by the tests
(``tests/test_compiled.py``: every command and state within 1e-9 over whole flights, the true-airspeed factor of
the ISA included). The two differ in the last bits of some commands, so a log replays bit for bit only in the
guidance it was flown with (the flight note says which: :mod:`apf_mav.drivers.setup`).

What the compiled step does not do:

* a configuration it does not fly (:func:`apf_mav.batch.field.unsupported_guidance`: prisms, the plain repulsion,
  the escape and capture modes) is refused when the guidance is made, in one line
  (:func:`apf_mav.drivers.engines.make_guidance` then gives the core, with the reason);
* a step with traffic, an estimate with a value that is not a finite number, a guidance state it did not make
  with modes it does not fly, an arithmetic error or a command that is not finite: that step is the core's
  (:meth:`Guidance.step`), whose state the compiled step takes up again at the next.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ...core.airframe import Airframe
from ...core.field import Obstacle
from ...core.gains import Gains
from ...core.guidance import Guidance
from ...core.mission import Mission
from ...core.traffic import Track, TrafficConfig
from ...core.types import Command, GuardState, GuidanceState, VehicleEstimate
from ...errors import InputError
from ..field import unsupported_guidance
from .common import needs_numba, njit
from .step import (
    BEST,
    G_BANK,
    G_ESC,
    G_GAM,
    HAVE_START,
    HAVE_U,
    IDX,
    N_STATE,
    SPEED_I,
    START_D,
    START_E,
    START_N,
    T_PREV,
    UD,
    UE,
    UN,
    step_once,
)

OPTION = "--guidance"


class CompiledGuidance(Guidance):
    """:class:`Guidance` with the step compiled (see the module docs); an :class:`InputError` naming ``--guidance``
    without numba or for a configuration the compiled step does not fly. ``interpreted``: without numba, run the
    kernels as plain Python (the tests' check of their arithmetic where numba is not installed)."""

    engine = "compiled"

    def __init__(
        self, airframe: Airframe, gains: Gains, mission: Mission, obstacles: tuple[Obstacle, ...] = (),
        traffic_cfg: TrafficConfig | None = None, *, interpreted: bool = False,
    ) -> None:  # fmt: skip
        if njit is None and not interpreted:
            raise InputError(OPTION, needs_numba("the compiled guidance"))
        super().__init__(airframe, gains, mission, obstacles, traffic_cfg)
        why = unsupported_guidance(airframe, gains, self.obstacles)
        if why is not None:
            raise InputError(OPTION, f"the compiled guidance does not fly {why}; --guidance python does")
        from ...formats.scenario import Scenario, StartState
        from ..params import Params
        from .common import parameters
        from .field import pack_obstacles

        start = StartState(0.0, 0.0, 0.0, 0.0, airframe.speed_min_mps)
        p = Params([Scenario("guidance", airframe, gains, mission, self.obstacles, start, 0.0)])
        self._par = parameters(p)[0]
        self._wps, self._radii, self._leg_v, self._n_wp = p.wps[0], p.radii[0], p.leg_v[0], int(p.n_wp[0])
        self._obs = pack_obstacles([self.obstacles])[0]
        self._m = len(self.obstacles)
        self._n_max = int(p.g_n[0])
        self._latch = gains.rotation_latch
        # the last state this step made, and its arrays: the next step starts from them without packing
        self._memo: tuple[GuidanceState, Any, Any] | None = None

    def step(self, gs: GuidanceState, est: VehicleEstimate,
             traffic: Sequence[Track] = ()) -> tuple[Command, GuidanceState]:  # fmt: skip
        if traffic or not math.isfinite(sum(est)):
            return super().step(gs, est, traffic)
        memo = self._memo
        if memo is not None and memo[0] is gs:
            st, lat = memo[1], memo[2]
        else:
            packed = self._pack(gs)
            if packed is None:  # a state with modes the compiled step does not fly
                return super().step(gs, est, traffic)
            st, lat = packed
        r = est.eas2tas
        tas = r if 0.5 <= r <= 5.0 else 1.0  # law.tas_factor
        st_out, lat_out = np.empty(N_STATE), np.empty_like(lat)
        try:
            c = step_once(self._par, self._wps, self._radii, self._leg_v, self._n_wp, self._obs, self._m, self._n_max,
                          est, tas, st, lat, st_out, lat_out)  # fmt: skip
        except ArithmeticError:
            return super().step(gs, est, traffic)
        if not math.isfinite(c[0] + c[1] + c[2] + c[3] + c[4] + c[5]):
            return super().step(gs, est, traffic)
        out = self._unpack(st_out, lat_out)
        self._memo = (out, st_out, lat_out)
        return Command(*c), out

    def _pack(self, gs: GuidanceState) -> tuple[Any, Any] | None:
        """``gs`` as the kernel's arrays; None where it holds what the compiled step does not fly."""
        if gs.progress is not None or gs.approach is not None:
            return None
        st = np.zeros(N_STATE)
        u, t, g = gs.desired_velocity_ned, gs.t_last_s, gs.guard
        st[IDX], st[BEST], st[SPEED_I] = gs.wp_index, gs.best_dist_m, gs.speed_i_n
        if u is not None:
            st[UN], st[UE], st[UD], st[HAVE_U] = u[0], u[1], u[2], 1.0
        st[T_PREV] = math.nan if t is None else t
        if g is not None:
            st[G_ESC], st[G_GAM], st[G_BANK] = g.escape, g.gamma_rad, g.bank_rad
        if gs.start_ned is not None:
            (st[START_N], st[START_E], st[START_D]), st[HAVE_START] = gs.start_ned, 1.0
        lat = np.zeros(max(self._m, 1), dtype=np.int64)
        senses = gs.senses[: self._m]
        lat[: len(senses)] = senses
        return st, lat

    def _unpack(self, st: Any, lat: Any) -> GuidanceState:
        idx, best, un, ue, ud, have_u, t_prev, speed_i, g_esc, g_gam, g_bank, sn, se, sd, have_start = st.tolist()
        senses: tuple[int, ...] = ()
        if self._latch and self._m:
            latched = lat.tolist()[: self._m]
            senses = tuple(latched) if any(latched) else ()
        return GuidanceState(
            int(idx), best, (un, ue, ud) if have_u else None, None if t_prev != t_prev else t_prev, senses, None,
            (sn, se, sd) if have_start else None, GuardState(int(g_esc), g_gam, g_bank) if g_esc else None, None,
            speed_i,
        )  # fmt: skip


def warm() -> None:
    """Compile the step's kernel, or load it from numba's cache, with one step beside an obstacle: the bridge does it
    before it connects (``--guidance compiled``), so that its first step is not the compile (some seconds on a
    machine's first use, 0.3-0.8 s from the cache), which a flight cannot wait for."""
    from ...core.field import Obstacle
    from ...formats.airframes import builtin_airframe

    g = CompiledGuidance(builtin_airframe(), Gains(), Mission(((100.0, 0.0, -50.0),)),
                         (Obstacle("sphere", 40.0, 5.0, -50.0, 10.0),))  # fmt: skip
    g.step(g.initial_state(), VehicleEstimate(0.0, 0.0, 0.0, -50.0, 0.0, 14.0, 0.0, 0.0))
