"""Query sweeps grouped into sequences (pipeline.steps.lidar._sequences): the L-PC a station accumulates."""

from __future__ import annotations

from pathlib import Path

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
