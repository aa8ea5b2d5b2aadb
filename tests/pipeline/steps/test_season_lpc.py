"""The newest date's L-PC queries judged against the merged map (pipeline.steps.season_eval.season_lpc, issue 5).

A version being published holds the date's G-PC moved into the season's common frame. Here the common frame is
the truth turned by 25 deg and shifted by metres (a known M), the G-PC is the synthetic field's (farm_field), the
two dates' keyframes lie in the common frame exactly where M puts their true positions, and the queries are
stations of six sweeps cut from a lidar pass over the field that is not the G-PC's. The L-PCs must come out where the truth lies in
the common frame, within the seed's figures. A G-PC the merge left 3 cm off the keyframes must show as a 3 cm
error: that disagreement is what this figure is there to see.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "stages" / "gpc"))  # the synthetic field
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "stages" / "lpc"))

import farm_field as ff  # noqa: E402
from farm_fixtures import gpc  # noqa: E402,F401  (the synthetic field's G-PC, once per session)
from lpc_pose import level_pose  # noqa: E402

from pipeline.artefacts import StageResult  # noqa: E402
from pipeline.config import FarmmapConfig  # noqa: E402
from pipeline.steps.season_eval import DateTruth, season_lpc  # noqa: E402
from pipeline.types import QuerySweep  # noqa: E402
from stages.gpc.io import write_ply  # noqa: E402

M = level_pose(25.0, np.array([3.0, -2.0, 0.4]))  # truth -> the season's common frame
STATIONS = (1.5, 4.0)  # along the row, m: where each query's six sweeps start


class _Survey:  # what lpc_queries reads of an opened survey
    def __init__(self, sweeps: list[QuerySweep]) -> None:
        self._sweeps = sweeps

    def query_sweeps(self) -> list[QuerySweep]:
        return self._sweeps


def _station(folder: Path, name: str, u0: float, p: ff.Pass) -> list[QuerySweep]:
    """Six sweeps 20 cm apart along the first row, cut from the pass p (not the G-PC's), each in its own frame, with
    its true pose."""
    out = []
    for k in range(6):
        u = u0 + 0.2 * k
        T = level_pose(ff.YAW_DEG + 0.5 * k, np.r_[ff.to_enu(np.array([[u, 1.0]]))[0], ff.SENSOR_HEIGHT])
        uv = ff.to_uv(p.points[:, :2])
        keep = (np.abs(uv[:, 0] - u) < 0.6) & (uv[:, 1] > -0.5) & (uv[:, 1] < 2.5) & (p.kind != ff.OUTLIER)
        Ti = np.linalg.inv(T)
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p.points[keep] @ Ti[:3, :3].T + Ti[:3, 3]))
        path = folder / (f"{name}.pcd" if k == 0 else f"{name}_{k}.pcd")
        o3d.io.write_point_cloud(str(path), pcd)
        out.append(QuerySweep(float(len(out)), path, "lidar_top", T))
    return out


@pytest.fixture(scope="module")
def season(tmp_path_factory: pytest.TempPathFactory, gpc) -> tuple[Path, dict[str, DateTruth], StageResult]:
    root = tmp_path_factory.mktemp("season-lpc")
    (root / "queries").mkdir()
    p = ff.sample_pass(ff.make_field(), seed=300)  # its own sampling and noise
    sweeps = [q for i, u in enumerate(STATIONS) for q in _station(root / "queries", f"S{i + 1:02d}", u, p)]
    (root / "ingest").mkdir()
    (root / "ingest" / "rig.json").write_text('{"lidar_top": ' + str(np.eye(4).tolist()) + "}")
    ingest = StageResult("ingest", "test", root / "ingest")
    truths = {}
    for date, dv in (("2018-05-04", 0.0), ("2018-06-15", 0.5)):
        true = np.vstack([np.column_stack([ff.to_enu(np.column_stack([u, np.full_like(u, r - 0.5 + dv)])),
                                           np.full(len(u), 0.3)])
                          for r in range(ff.N_ROWS + 1) for u in [np.arange(-0.5, 8.0, 0.25)]])
        truths[date] = DateTruth(true @ M[:3, :3].T + M[:3, 3], true, None, _Survey(sweeps))
    return root, truths, ingest


def _version(root: Path, gpc, shift_m: float) -> Path:
    """A version folder holding the G-PC moved by M, then shift_m further east (a merge's disagreement)."""
    folder = root / f"version-{shift_m}"
    folder.mkdir(exist_ok=True)
    moved = replace(gpc, points=gpc.points @ M[:3, :3].T + M[:3, 3] + [shift_m, 0.0, 0.0],
                    normals=gpc.normals @ M[:3, :3].T)
    write_ply(moved, folder / "gpc.ply")
    return folder


def test_the_newest_dates_lpcs_land_on_the_truth_in_the_common_frame(season, gpc) -> None:
    root, truths, ingest = season
    out = season_lpc(_version(root, gpc, 0.0), "2018-06-15", truths, ingest, FarmmapConfig())
    print({k: v for k, v in out.items() if k != "queries"})
    assert out["gpc_date"] == "2018-06-15" and out["n_queries"] == len(STATIONS) == out["n_ok"]
    assert [q["file"] for q in out["queries"]] == ["S01.pcd", "S02.pcd"]
    assert all(q["n_sweeps"] == 6 for q in out["queries"])
    assert out["lpc_error_median_mm"] <= 5.0 and out["lpc_error_max_mm"] <= 13.0  # issue 4's targets
    # the keyframes lie exactly where M puts their truth: where they put the date locally is the same frame
    assert abs(out["lpc_error_median_local_mm"] - out["lpc_error_median_mm"]) < 0.5


def test_a_gpc_the_merge_left_off_the_keyframes_shows_its_offset(season, gpc) -> None:
    root, truths, ingest = season
    out = season_lpc(_version(root, gpc, 0.03), "2018-06-15", truths, ingest, FarmmapConfig())
    assert out["n_ok"] == len(STATIONS)
    assert all(25.0 <= q["error_mm"] <= 35.0 for q in out["queries"])  # the 30 mm the merged frame disagrees by


def test_the_first_date_alone_is_judged_too(season, gpc) -> None:
    root, truths, ingest = season
    out = season_lpc(_version(root, gpc, 0.0), "2018-06-15", {"2018-06-15": truths["2018-06-15"]}, ingest,
                     FarmmapConfig())
    assert out["n_ok"] == len(STATIONS) and out["lpc_error_max_mm"] <= 13.0


def test_nothing_to_judge_gives_no_figure(season, gpc) -> None:
    root, truths, ingest = season
    folder = _version(root, gpc, 0.0)
    assert season_lpc(folder, "2018-07-08", truths, ingest, FarmmapConfig()) == {}  # no truth for that date
    assert season_lpc(root / "ingest", "2018-06-15", truths, ingest, FarmmapConfig()) == {}  # no gpc.ply
