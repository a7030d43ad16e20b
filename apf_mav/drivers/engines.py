"""Which guidance flies: the Python core (:class:`apf_mav.core.guidance.Guidance`) or the same guidance compiled
(:class:`apf_mav.batch.compiled.guidance.CompiledGuidance`, numba: ``pip install 'apf-mav[fast]'``).

``--guidance python`` (the default) needs nothing more and replays bit for bit anywhere. ``--guidance compiled``
takes some microseconds a step where the core takes hundreds beside obstacles (``tools/bench_sim.py``); its commands
differ from the core's in their last bits. It flies what the batch engines fly; a mission or obstacle set it does
not fly (a prism or a fence's polygon, a cruise speed, the escape and capture modes) is flown by the core, with a
warning, and so is every step with traffic.
"""

from __future__ import annotations

import importlib.util

from ..core.airframe import Airframe
from ..core.field import Obstacle
from ..core.gains import Gains
from ..core.guidance import Guidance
from ..core.mission import Mission
from ..errors import InputError

ENGINES = ("python", "compiled")


def check_engine(name: str, warm: bool = False) -> str:
    """``name`` if it is a guidance engine this machine can fly; an :class:`InputError` naming ``--guidance``
    otherwise (numba missing: how to install it). numba is looked for, not imported (start-up stays fast), unless
    ``warm``: then the compiled guidance's kernel is compiled or loaded now (a flight's first step cannot wait for
    it: the link's failsafe would trip)."""
    if name not in ENGINES:
        raise InputError("--guidance", f"must be one of {', '.join(ENGINES)}, got {name!r}")
    if name == "compiled":
        if importlib.util.find_spec("numba") is None:
            raise InputError("--guidance", "the compiled guidance needs numba: pip install 'apf-mav[fast]'")
        if warm:
            from ..batch.compiled.guidance import warm as load

            load()
    return name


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
