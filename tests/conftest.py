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

os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

