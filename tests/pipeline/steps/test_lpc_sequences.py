"""Query sweeps grouped into sequences (pipeline.steps.lidar._sequences): the L-PC a station accumulates."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.steps import lidar
from pipeline.steps.lidar import _sequences
from pipeline.types import QuerySweep


def _q(name: str, t: float, sensor: str | None = "lidar_top") -> QuerySweep:
    return QuerySweep(t, Path(f"/s/queries/sweeps/{name}"), sensor, None)


def _names(groups: list[list[QuerySweep]]) -> list[list[str]]:
    return [[q.path.name for q in g] for g in groups]


def test_a_station_and_its_numbered_followers_are_one_sequence() -> None:
    sweeps = [_q("S01.pcd", 0), _q("S01_1.pcd", 1), _q("S01_2.pcd", 2), _q("S02.pcd", 3), _q("S02_1.pcd", 4)]
    assert _names(_sequences(sweeps)) == [["S01.pcd", "S01_1.pcd", "S01_2.pcd"], ["S02.pcd", "S02_1.pcd"]]


def test_anything_else_is_a_sequence_of_its_own() -> None:
    sweeps = [
        _q("S01.pcd", 0), _q("S01_2.pcd", 1),  # a gap in the numbering
        _q("S02.pcd", 2), _q("S03_1.pcd", 3),  # another station's number
        _q("S04.pcd", 4), _q("S04_1.pcd", 5, sensor="lidar_left"),  # another sensor
        _q("row_end.ply", 6), _q("query_7.pcd", 7),  # names that are not a station and a number after it
    ]
    assert _names(_sequences(sweeps)) == [["S01.pcd"], ["S01_2.pcd"], ["S02.pcd"], ["S03_1.pcd"], ["S04.pcd"],
                                          ["S04_1.pcd"], ["row_end.ply"], ["query_7.pcd"]]


def test_the_query_odometry_is_the_true_motion_with_a_small_drift(monkeypatch: pytest.MonkeyPatch) -> None:
    """lidar_eval's odometry over a sequence: the true steps, one scale error per sequence and a heading walk."""
    steps = np.tile(np.eye(4), (8, 1, 1))
    steps[:, 0, 3] = 0.2 * np.arange(8)  # 20 cm forward a sweep
    odo = lidar.query_odometry(steps, np.random.default_rng(0))
    assert np.allclose(odo[0], np.eye(4))
    end = np.linalg.norm(odo[-1][:3, 3] - steps[-1][:3, 3])
    assert 0 < end < 0.01  # 1.4 m of creeping: 0.2 % of scale is 2.8 mm at one sigma
    drift = [float(np.degrees(np.arctan2(T[1, 0], T[0, 0]))) for T in odo]
    assert 0 < max(map(abs, drift)) < 0.2
    monkeypatch.setattr(lidar, "LPC_ODOMETRY_SCALE_SIGMA", 0.0)
    monkeypatch.setattr(lidar, "LPC_ODOMETRY_YAW_SIGMA_DEG", 0.0)
    assert np.allclose(lidar.query_odometry(steps, np.random.default_rng(0)), steps)  # no error: the truth itself
