"""Shared test set-up.

* ``tools/`` on the path: the encounter generator (``tools/encounters.py``) lives there.
* The ``slow`` marker (registered in ``pyproject.toml``): tests that take minutes, such as the full
  300-field benchmark, are left out of the default run (``addopts = -m 'not slow'``); ``pytest -m slow``
  runs them. Everything else bounds its own time.
* ``tests/conftest_plant.py`` (imported by the plant tests) starts ``sitl-plant`` as a real subprocess.
* Bytecode is written (``__pycache__``, ignored by git) even where the environment says not to
  (``PYTHONDONTWRITEBYTECODE``, set on the machines CI runs on): the suite starts about 150 Python processes (the
  plant, the CLI, MAVProxy, the test workers), and without the cache each compiles our modules from source and each
  worker rewrites every test module's asserts again. Measured on 2 cores: 91 s and 172 s of CPU with the cache,
  against 119-123 s and 248 s without. Set here, before the workers and subprocesses start, so they inherit it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))


# The longest tests first, one at the head of each worker's share (measured: seconds of wall time in a full run on 2
# cores): a worker that takes one of them late finishes after all the others. The first compiles the compiled
# engine's kernels on a clean clone (numba, about 13 s of CPU, then cached): taken late, under the other workers'
# load, it ran 69 s and ended the suite.
FIRST = (
    "tests/test_compiled.py::",
    "tests/test_mavproxy_router.py::test_a_router_tlog_of_three_bridge_sessions",  # 26-30 s
    "tests/test_mavproxy.py::test_behind_mavproxy_the_command_rate_survives",  # 27-28 s
    "tests/test_faults.py::test_20_percent_loss_each_way",  # 19-30 s
    "tests/test_batch.py::test_every_step_of_every_flight_is_the_scalar_cores",  # 15-19 s, with its fixture
    "tests/test_fields.py::test_a_seeded_sample_of_fields_meets_the_bar",  # 15 s
    "tests/test_batch.py::test_obstacle_fields_fly_as_the_scalar_core",  # 13 s, with its fixture
    "tests/test_fleet_sitl.py::test_the_four_way_swap",  # 11-15 s
    "tests/test_sitl.py::test_unsynchronised_at_speedup_5",  # 13 s
)


@pytest.hookimpl(trylast=True)  # after -m's deselection: the shares are of the tests that run
def pytest_collection_modifyitems(items: list) -> None:  # type: ignore[type-arg]
    """Deal the :data:`FIRST` tests out one to each worker's share, at its head. pytest-xdist's worksteal scheduler
    gives the N workers consecutive shares of the collection (N_k = what is left // the workers left) and lets
    them steal from each other's tails; without xdist, they simply go first."""
    def rank(item) -> int:  # type: ignore[no-untyped-def]
        return next((k for k, prefix in enumerate(FIRST) if item.nodeid.startswith(prefix)), len(FIRST))

    ranked = sorted(items, key=rank)  # stable: the rest in the order collected
    long = [it for it in ranked if rank(it) < len(FIRST)]
    rest = ranked[len(long):]
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    sizes, left = [], len(items)
    for k in range(workers):
        sizes.append(left // (workers - k))
        left -= sizes[-1]
    shares: list[list] = [[] for _ in range(workers)]  # type: ignore[type-arg]
    for j, it in enumerate(long):
        shares[j % workers].append(it)
    out = []
    for share, size in zip(shares, sizes):
        while len(share) < size and rest:
            share.append(rest.pop(0))
        out += share
    items[:] = out + rest
