"""Session fixtures of the synthetic field (farm_field.py), imported by the gpc, plants and lpc conftests."""

from __future__ import annotations

import farm_field
import pytest

from pipeline.geodesy import LocalFrame
from stages.gpc import Gpc


@pytest.fixture(scope="session")
def field() -> farm_field.Field:
    return farm_field.make_field()


@pytest.fixture(scope="session")
def survey() -> farm_field.Pass:
    return farm_field.survey_pass()


@pytest.fixture(scope="session")
def gpc() -> Gpc:
    return farm_field.survey_gpc()


@pytest.fixture(scope="session")
def frame() -> LocalFrame:
    return LocalFrame(43.0731, -89.5322, 270.0)  # MAP_FORMAT.md's example origin, UTM zone 16 N
