"""Shared fixtures: survey folders written from scratch (builders in tests/support/)."""

from __future__ import annotations

import os

# OpenMP threads spin while they wait (GNU libgomp's default), so two pytest-xdist workers running pycolmap or
# open3d at once slowed each other 10-60x on two cores; passive waiting leaves the core to the other worker
# (docs/design.md, "The suite's time"). Set before anything loads an OpenMP runtime; workers inherit it.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import shutil  # noqa: E402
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


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (`make test` runs `-n 2 --dist loadgroup`), keep each module on one worker, so that its
    module-scoped fixtures are built once, and every test of the demo season on one worker, so that its
    session fixture (about 4 minutes) is built once, and first: the longest group, started last, would leave
    the other worker idle at the end. Without xdist this does nothing."""
    if not config.pluginmanager.hasplugin("xdist"):
        return
    season = [item for item in items if "demo_season" in getattr(item, "fixturenames", ())]
    in_season = {item.nodeid for item in season}
    for item in items:
        group = "demo_season" if item.nodeid in in_season else item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(group))
    items[:] = season + [item for item in items if item.nodeid not in in_season]
