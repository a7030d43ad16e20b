"""Which guidance flies: the Python core (:class:`apf_mav.core.guidance.Guidance`) or the same guidance compiled
(:class:`apf_mav.batch.compiled.guidance.CompiledGuidance`, numba: ``pip install 'apf-mav[fast]'``).

``--guidance python`` (the default) needs nothing more and replays bit for bit anywhere. ``--guidance compiled``
takes some microseconds a step where the core takes hundreds beside obstacles (``tools/bench_sim.py``); its commands
differ from the core's in their last bits. It flies what the compiled batch engine flies (cruise speeds and fly-by
turns included); a mission or obstacle set it does not fly (a prism or a fence's polygon, the plain repulsion, the
escape and capture modes) is flown by the core, with a warning, and so is every step with traffic.
"""

from __future__ import annotations

from ..core.airframe import Airframe
from ..core.field import Obstacle
from ..core.gains import Gains
from ..core.guidance import Guidance
from ..core.mission import Mission
from ..errors import InputError

ENGINES = ("python", "compiled")


def check_engine(name: str) -> str:
    """``name`` if it is a guidance engine this machine can fly; an :class:`InputError` naming ``--guidance``
    otherwise (numba missing: how to install it)."""
    if name not in ENGINES:
        raise InputError("--guidance", f"must be one of {', '.join(ENGINES)}, got {name!r}")
    if name == "compiled":
        from ..batch.compiled.common import needs_numba, njit  # (not the package: it imports the drivers)

        if njit is None:
            raise InputError("--guidance", needs_numba("the compiled guidance"))
    return name


def prepare(name: str) -> None:
    """Make ready what the ``name`` engine needs before a flight: the compiled guidance's kernel compiled (a
    machine's first use: some seconds) or loaded from numba's cache. A flight's first step cannot wait for it: the
    link's failsafe would trip."""
    if name == "compiled":
        from ..batch.compiled.guidance import warm

        warm()


def make_guidance(engine: str, airframe: Airframe, gains: Gains, mission: Mission,
                  obstacles: tuple[Obstacle, ...] = ()) -> tuple[Guidance, str | None]:  # fmt: skip
    """The guidance ``engine`` names for this flight, and why the core flies it instead (None: as asked)."""
    if engine == "compiled":
        from ..batch.compiled.guidance import CompiledGuidance
        from ..batch.field import unsupported_guidance

        why = unsupported_guidance(airframe, gains, obstacles)
        if why is None:
            return CompiledGuidance(airframe, gains, mission, obstacles), None
        return Guidance(airframe, gains, mission, obstacles), (f"--guidance compiled: the compiled guidance does not "
                                                               f"fly {why}; the Python guidance flies")  # fmt: skip
    return Guidance(airframe, gains, mission, obstacles), None
