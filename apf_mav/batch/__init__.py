"""The batch engine (issue 15): many independent ``apf-mav sim`` flights advanced together as numpy arrays.

:mod:`.engine` flies them (the plant, the waypoints, the command law), :mod:`.field` is the potential field
over arrays and :mod:`.guard` the safety layer; each is the scalar core's arithmetic, checked against it
(``tests/test_batch.py``).
"""

from typing import Any

from .engine import BatchResult, BatchUnsupported, fly_batch, fly_batch_jobs, unsupported
from .tail import TAIL

__all__ = ["BatchResult", "BatchUnsupported", "MIN_BATCH", "TAIL", "batches", "fly_batch", "fly_batch_jobs",
           "fly_groups", "unsupported"]

MIN_BATCH = {"obstacles": 160, "free": 16}
"""Flights from which the batch engine beats the scalar one here (``engine = "auto"``): it pays a fixed cost per
step (~2.7 ms with obstacles, ~1 ms without, this machine) whatever the number of flights; measured break-even
(issue 15's note): 150 obstacle-field flights 1.16x the scalar loop, 64 of them 0.81x; 16 obstacle-free
figure-eights 1.08x."""


def batches(scenarios: list[Any], engine: str = "auto") -> list[list[int]]:
    """Which of ``scenarios`` to fly in the batch engine, in batches (indices): those with obstacles and those without
    apart (together, the obstacle-free ones would pay the field's cost per step). ``engine``: ``"batch"`` every one it
    flies, ``"scalar"`` none, ``"auto"`` a kind only from :data:`MIN_BATCH` flights on."""
    if engine == "scalar":
        return []
    fit = [i for i, sc in enumerate(scenarios) if unsupported(sc) is None]
    out = []
    for kind, group in (("obstacles", [i for i in fit if scenarios[i].obstacles]),
                        ("free", [i for i in fit if not scenarios[i].obstacles])):  # fmt: skip
        if group and (engine == "batch" or len(group) >= MIN_BATCH[kind]):
            out.append(group)
    return out


def fly_groups(scenarios: list[Any], engine: str = "auto") -> list[tuple[list[int], BatchResult, str]]:
    """Fly what the batch engines fly of ``scenarios`` as ``engine`` says: (the indices, their result, the engine's
    name) per group; the rest are the scalar core's to fly. ``"compiled"``: every flight the compiled engine flies
    (the batch engine's, and those of an airframe with a cruise speed), in one call of it (:mod:`.compiled`: no
    fixed cost per step, so no groups and no threshold); ``"auto"``: :func:`batches`, the last :data:`TAIL` flights
    of each in the scalar core; ``"batch"``: all of each group in the batch engine."""
    if engine == "compiled":
        from .compiled import fly_compiled

        fit = [i for i, sc in enumerate(scenarios) if unsupported(sc, compiled=True) is None]
        return [(fit, fly_compiled([scenarios[i] for i in fit]), "compiled")] if fit else []
    tail = TAIL if engine == "auto" else 0
    return [(group, fly_batch([scenarios[i] for i in group], tail=tail), "batch")
            for group in batches(scenarios, engine)]  # fmt: skip
