"""Shared test set-up.

* ``tools/`` on the path: the encounter generator (``tools/encounters.py``) lives there.
* The ``slow`` marker (registered in ``pyproject.toml``): tests that take minutes, such as the full
  300-field benchmark, are left out of the default run (``addopts = -m 'not slow'``); ``pytest -m slow``
  runs them. Everything else bounds its own time.
* ``tests/conftest_plant.py`` (imported by the plant tests) starts ``sitl-plant`` as a real subprocess.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
