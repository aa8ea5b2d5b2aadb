"""Fixtures of the G-PC tests: the synthetic field (farm_field.py, shared with the plants and L-PC tests)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # farm_field, under any pytest import mode

from farm_fixtures import field, frame, gpc, survey  # noqa: E402,F401
