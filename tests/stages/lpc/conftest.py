"""Fixtures shared with the G-PC tests: the synthetic field of tests/stages/gpc/farm_field.py."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "gpc"))

from farm_fixtures import field, frame, gpc, survey  # noqa: E402,F401
