"""The batch engine (issue 15): many independent ``apf-mav sim`` flights advanced together as numpy arrays.

:mod:`.engine` flies them (the plant, the waypoints, the command law), :mod:`.field` is the potential field
over arrays and :mod:`.guard` the safety layer; each is the scalar core's arithmetic, checked against it
(``tests/test_batch.py``).
"""

from .engine import BatchResult, BatchUnsupported, fly_batch, fly_batch_jobs, unsupported

__all__ = ["BatchResult", "BatchUnsupported", "fly_batch", "fly_batch_jobs", "unsupported"]
