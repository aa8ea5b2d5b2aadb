"""Fixtures of the seasonal-merge tests: the seeded synthetic season and its batch merge, built once per session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # season_sim under any pytest import mode

from season_sim import Season, make_season  # noqa: E402

from stages.season import SeasonConfig, SeasonResult, merge_season  # noqa: E402


@pytest.fixture(scope="session")
def season() -> Season:
    return make_season()


@pytest.fixture(scope="session")
def merged(season: Season) -> SeasonResult:
    """All five dates merged at once with the default config."""
    return merge_season(season.maps, SeasonConfig())
