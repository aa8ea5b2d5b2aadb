"""Short simulated surveys shared by the simulator's tests (each is simulated once per session).

A short survey drives 8 s (the first second standing still) with a slow
camera, so that the whole module stays well under a minute, yet every file of
the survey folder is written through the same code as a full date.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sim_io import DATES, ROOT, SEED, short_config
from pipeline.field import FieldConfig
from stages.simulate import simulate_season, simulate_survey


@pytest.fixture(scope="session")
def field() -> FieldConfig:
    return FieldConfig.from_yaml(ROOT / "configs" / "fields" / "demo.yaml")


@pytest.fixture(scope="session")
def season(tmp_path_factory: pytest.TempPathFactory, field: FieldConfig) -> list[Path]:
    """Two dates of seed 3, simulated in this process."""
    return simulate_season(field, short_config(), tmp_path_factory.mktemp("season"))


@pytest.fixture(scope="session")
def survey(season: list[Path]) -> Path:
    return season[0]


@pytest.fixture(scope="session")
def rerun(tmp_path_factory: pytest.TempPathFactory, field: FieldConfig) -> Path:
    """The first date again, same seed, by two worker processes: must give the same bytes."""
    return simulate_survey(field, short_config(workers=2), DATES[0], tmp_path_factory.mktemp("rerun"))


@pytest.fixture(scope="session")
def other_seed(tmp_path_factory: pytest.TempPathFactory, field: FieldConfig) -> Path:
    return simulate_survey(field, short_config(seed=SEED + 1), DATES[0], tmp_path_factory.mktemp("other"))
