"""`farmmap localize --cloud` and pipeline.localize_cloud: an L-PC localised against a published version's gpc.ply.

The known answer: a disc of the synthetic field's G-PC (tests/stages/gpc/farm_field.py) moved into a local frame
by a known rigid transform, written as PLY, PCD and LAZ. The version is published with the store API and holds
that G-PC (stages.gpc.io.write_ply, as publishing writes it) and 30/60 cm grids; a second version has no G-PC.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pipeline
from pipeline.errors import InputError
from pipeline.store import MapStore

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "stages" / "gpc"))  # the synthetic field
sys.path.insert(0, str(Path(__file__).resolve().parent / "store"))  # store_helpers

import farm_field  # noqa: E402
from store_helpers import manifest_fields  # noqa: E402

YAW_DEG, T_XYZ = 35.0, (6.2, 1.7, 0.25)  # the true pose of the local frame in the map
GUESS = (T_XYZ[0] + 0.2, T_XYZ[1] - 0.15, YAW_DEG + 3.0)  # a GNSS/odometry guess 25 cm and 3 deg off


def _pose(yaw_deg: float, t: tuple[float, float, float]) -> np.ndarray:
    a = math.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = t
    return T


def _grids(folder: Path) -> dict[str, object]:
    from stages.grid import OccupancyGrid
    from stages.grid import io as grid_io

    out = {}
    (folder / "grid").mkdir(parents=True)
    for size in (0.3, 0.6):
        rows, cols = round(9.0 / size), round(12.0 / size)
        grid = OccupancyGrid(size, rows, cols, np.array([0.0, -3.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]),
                             np.ones((rows, cols), dtype=bool))
        grid_io.write_grid_json(grid, folder / "grid" / f"occupancy_{round(size * 100)}cm.json")
        out[grid.key] = grid
    return out


def _write_laz(points: np.ndarray, path: Path) -> None:
    import laspy

    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.array([0.0001, 0.0001, 0.0001])
    header.offsets = np.floor(points.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = points[:, 0], points[:, 1], points[:, 2]
    las.write(str(path), do_compress=True, laz_backend=laspy.LazBackend.Lazrs)


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    import open3d as o3d

    from stages.gpc.io import write_ply

    root = tmp_path_factory.mktemp("localize-cloud")
    gpc = farm_field.survey_gpc()
    with_gpc, without = root / "staging-gpc", root / "staging-grid"
    grids = _grids(with_gpc)
    write_ply(gpc, with_gpc / "gpc.ply")
    _grids(without)
    store = MapStore(root / "maps")
    assert store.publish("demo", with_gpc, manifest_fields("gpc")) == "v0001"
    assert store.publish("demo", without, manifest_fields("grid")) == "v0002"  # LATEST: a camera-only version
    T = _pose(YAW_DEG, T_XYZ)
    disc = gpc.points[np.hypot(gpc.points[:, 0] - 6.5, gpc.points[:, 1] - 2.0) < 2.5]  # two rows of plants
    Ti = np.linalg.inv(T)
    local = disc @ Ti[:3, :3].T + Ti[:3, 3]
    clouds = {}
    for suffix in ("ply", "pcd"):
        clouds[suffix] = root / f"lpc.{suffix}"
        assert o3d.io.write_point_cloud(str(clouds[suffix]), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(local)))
    clouds["laz"] = root / "lpc.laz"
    _write_laz(local, clouds["laz"])
    return {"root": root, "store": str(root / "maps"), "T": T, "grids": grids, "clouds": clouds, "staging": with_gpc}


def _check_pose(answer: dict, scene: dict) -> None:
    from stages.grid import cell_of

    assert answer["ok"], answer
    assert answer["map_version"] == "v0001" and answer["frame"] == "local"
    T = scene["T"]
    error_mm = 1000 * np.array([answer["x"], answer["y"], answer["z"]]) - 1000 * T[:3, 3]
    assert np.abs(error_mm).max() < 3.0, error_mm  # measured below 0.5 mm
    assert abs(answer["yaw_deg"] - YAW_DEG) < 0.1
    assert answer["cell"] == {k: list(cell_of(g, T[:2, 3])) for k, g in scene["grids"].items()}
    assert answer["direction"] == 1  # 35 deg from the grid's col_axis (east): the 45 deg direction
    assert answer["fitness"] >= 0.8 and answer["inliers"] > 1000


@pytest.mark.parametrize("guess", [None, GUESS], ids=["global", "guess"])
def test_library_call_returns_the_known_pose(scene: dict, guess) -> None:
    answer = pipeline.localize_cloud(scene["store"], "demo", scene["clouds"]["ply"], version="v0001", guess=guess)
    _check_pose(answer, scene)
    assert json.loads(json.dumps(answer)) == answer  # the answer is JSON as it is


def test_a_store_on_fsspec_memory(scene: dict) -> None:
    import uuid

    import fsspec

    root = f"memory://maps-{uuid.uuid4().hex[:8]}"
    try:
        assert MapStore(root).publish("demo", scene["staging"], manifest_fields("gpc")) == "v0001"
        _check_pose(pipeline.localize_cloud(root, "demo", scene["clouds"]["ply"], guess=GUESS), scene)
    finally:
        fsspec.filesystem("memory").rm(root, recursive=True)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", "localize", *args], capture_output=True, text=True,
                          timeout=300)


def test_cli_localises_a_laz_cloud_from_a_guess(scene: dict) -> None:
    run = _cli("--store", scene["store"], "--version", "v0001", "--cloud", str(scene["clouds"]["laz"]),
               "--guess", ",".join(str(v) for v in GUESS))
    assert run.returncode == 0, run.stdout + run.stderr[-2000:]
    _check_pose(json.loads(run.stdout), scene)


def test_a_version_without_a_gpc_answers_not_ok(scene: dict) -> None:
    run = _cli("--store", scene["store"], "--cloud", str(scene["clouds"]["pcd"]))  # latest: v0002, no gpc.ply
    assert run.returncode == 1, run.stdout + run.stderr[-2000:]
    answer = json.loads(run.stdout)
    assert answer == {"ok": False, "map_version": "v0002", "reason": answer["reason"]}
    assert "no gpc.ply" in answer["reason"]


def test_a_guess_in_the_wrong_place_is_not_a_position(scene: dict) -> None:
    far = (GUESS[0] + 30.0, GUESS[1], GUESS[2])  # beyond the field's G-PC
    answer = pipeline.localize_cloud(scene["store"], "demo", scene["clouds"]["pcd"], version="v0001", guess=far)
    assert answer["ok"] is False and answer["reason"] and "x" not in answer


def test_unreadable_clouds_are_bad_input(scene: dict) -> None:
    root = scene["root"]
    garbage = root / "garbage.ply"
    garbage.write_bytes(b"not a point cloud\n" * 10)
    text = root / "cloud.xyz"
    text.write_text("0 0 0\n")
    for path, what in ((garbage, "not a readable point cloud"), (text, "not a point cloud file"),
                       (root / "missing.pcd", "no such file")):
        with pytest.raises(InputError, match=what):
            pipeline.localize_cloud(scene["store"], "demo", path, version="v0001")
    run = _cli("--store", scene["store"], "--version", "v0001", "--cloud", str(garbage))
    assert run.returncode == 2 and run.stdout == ""  # open3d's warnings do not reach stdout, the answer's stream
    last = run.stderr.strip().splitlines()[-1]  # open3d's PLY parser writes to stderr itself before it
    assert last.startswith("error: ") and str(garbage) in last and "not a readable point cloud" in last


@pytest.mark.parametrize("args", [[], ["--image", "q.png", "--cloud", "q.ply"], ["--image", "q.png", "--guess", "1,2,3"],
                                  ["--cloud", "q.ply", "--guess", "1,2"]],
                         ids=["neither", "both", "guess-without-cloud", "bad-guess"])
def test_wrong_options_stop_with_one_line(scene: dict, args: list[str]) -> None:
    run = _cli("--store", scene["store"], *args)
    assert run.returncode == 2 and run.stdout == ""
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), run.stderr
    assert ("--guess" if "--guess" in args else "exactly one of --image FILE or --cloud FILE") in lines[0]
