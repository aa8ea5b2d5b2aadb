"""Shared fixtures: survey folders written from scratch (builders in tests/support/)."""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "support"))  # the builders, under any pytest import mode

from demo_season import DemoSeason, build_demo_season  # noqa: E402
from survey_builders import MakeSurvey, Variant, build_survey  # noqa: E402


@pytest.fixture(scope="session")
def _templates(tmp_path_factory: pytest.TempPathFactory) -> Callable[[Variant], Path]:
    """Each variant is built once per session; tests get copies."""
    cache: dict[Variant, Path] = {}

    def get(variant: Variant) -> Path:
        if variant not in cache:
            cache[variant] = build_survey(tmp_path_factory.mktemp("template"), variant)
        return cache[variant]

    return get


@pytest.fixture
def make_survey(tmp_path: Path, _templates: Callable[[Variant], Path]) -> MakeSurvey:
    """make_survey(**Variant fields) -> a fresh, valid survey folder of that variant in tmp_path."""
    count = [0]

    def make(**kwargs: object) -> Path:
        template = _templates(Variant(**kwargs))  # type: ignore[arg-type]
        count[0] += 1
        dest = tmp_path / f"s{count[0]}" / template.parent.name / template.name
        shutil.copytree(template, dest)
        return dest

    return make


@pytest.fixture
def valid_survey(make_survey: MakeSurvey) -> Path:
    """The standard survey: video, NMEA, ROS 1 bag, odometry, ground truth, queries."""
    return make_survey()


@pytest.fixture(scope="session")
def demo_season(tmp_path_factory: pytest.TempPathFactory) -> DemoSeason:
    """Three simulated dates: the first built with `farmmap map`, the next two by the READY sensor's runs (slow)."""
    return build_demo_season(tmp_path_factory.mktemp("demo-season"))
