"""What the compiled engine's modules share: the parameter matrix's columns, numba's njit (cached), and the small
formulas of the command law (the scalar core's, as :mod:`apf_mav.batch.engine` writes them over arrays)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...formats.trajectory import LIMIT_TOL

try:
    from numba import njit, prange
except ImportError:  # the extra is missing: fly_compiled says how to install it, or runs the kernels as Python
    njit = None
    prange = range



def needs_numba(what: str) -> str:
    """The one line that says ``what`` needs the extra, and how to install it."""
    return f"{what} needs numba: pip install 'apf-mav[fast]'"


INSTALL = needs_numba("the compiled engine")

# the columns of the parameter matrix: Params' arrays of the same names
PAR = ("mass", "weight", "grav", "rho", "area", "cd0", "k_ind", "gmin", "gmax", "bmin", "bmax", "vmin", "vmax", "tmin",
       "tmax", "nmax", "tau_t", "tau_b", "tau_g", "tan_bank", "k_att", "cap", "damping", "vtau", "hold", "orbit",
       "tan_desc", "arc", "om_v", "om_g", "om_p", "margin", "protect", "floor", "floor_tau", "ki", "i_max",
       "influence", "k_rep", "k_rep_decay", "goal_rep", "goal_rep_power", "swirl", "head_on", "latch", "sfa",
       "lookahead", "g_margin", "g_dt", "g_release", "g_wait", "g_n", "guard", "v_floor", "cruise", "fly_by",
       "fly_by_frac")  # fmt: skip
(MASS, WEIGHT, GRAV, RHO, AREA, CD0, K_IND, GMIN, GMAX, BMIN, BMAX, VMIN, VMAX, TMIN, TMAX, NMAX, TAU_T, TAU_B, TAU_G,
 TAN_BANK, K_ATT, CAP, DAMPING, VTAU, HOLD, ORBIT, TAN_DESC, ARC, OM_V, OM_G, OM_P, MARGIN, PROTECT, FLOOR, FLOOR_TAU,
 KI, I_MAX, INFLUENCE, K_REP, K_DECAY, GOAL_REP, GOAL_POW, SWIRL, HEAD_ON, LATCH, SFA, LOOKAHEAD, G_MARGIN, G_DT,
 G_RELEASE, G_WAIT, G_N, GUARD, V_FLOOR, CRUISE, FLY_BY, FLY_BY_FRAC) = range(len(PAR))  # fmt: skip
WIND = len(PAR)  # three columns: the wind (NED)
TWO_PI = 2.0 * math.pi
TOL = LIMIT_TOL  # trajectory.summarize's: the flown state and the commands within the airframe's limits


def jit(fn: Any = None, **kw: Any) -> Any:
    """numba's njit, cached; without numba the plain function (fly_compiled runs it only when asked to)."""
    if njit is None:
        return fn if fn is not None else (lambda f: f)
    return njit(cache=True, **kw)(fn) if fn is not None else njit(cache=True, **kw)


@jit
def wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


@jit
def drag(p: Any, v: float, n: float) -> float:
    q_s = 0.5 * p[RHO] * v * v * p[AREA]
    return q_s * p[CD0] + p[K_IND] * (n * p[WEIGHT]) ** 2 / q_s


@jit
def protection(p: Any, v: float) -> float:
    w = (v - p[VMIN]) / p[PROTECT] if p[PROTECT] > 0.0 else 1.0
    return 1.0 if w >= 1.0 else (w if w > 0.0 else 0.0)


@jit
def inside(p: Any, n: float, e: float, psi: float, gam: float, v: float, e_psi: float, gn: float, ge: float,
            margin: float) -> bool:  # fmt: skip
    """law.goal_inside_turn_circle."""
    vh = v * math.cos(gam)
    r = vh * vh / (p[GRAV] * p[TAN_BANK])
    dn, de = gn - n, ge - e
    if not dn * dn + de * de <= 4.0 * r * r:
        return False
    side = 1.0 if e_psi > 0.0 else -1.0
    cn, ce = -side * r * math.sin(psi), side * r * math.cos(psi)
    inner = r - margin
    return inner > 0.0 and (dn - cn) ** 2 + (de - ce) ** 2 < inner * inner


def parameters(p: Any) -> Any:
    """The kernels' parameter matrix of :class:`apf_mav.batch.params.Params` ``p``: one row per flight, the columns
    :data:`PAR` and the wind."""
    return np.column_stack([getattr(p, name).astype(float) for name in PAR] + [p.wind])
