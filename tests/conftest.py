"""Shared test set-up: ``tools/`` on the path (the benchmark-only random-field generator lives there)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
