"""Robot-facing localisation against a published map version (MAP_FORMAT.md "Localisation answer").

`localize_image(store, field, image, version="latest")` loads the version
through `pipeline.load_map` (checksums verified), relocalises the image with the
version's relocalisation index and returns the answer JSON that the CLI prints.
`localize_cloud(store, field, cloud, version="latest", guess=None)` does the same
for a local point cloud (L-PC) against the version's gpc.ply (stages.lpc).
A failed localisation is `{"ok": false, "reason": ...}`, never a position.

The answer is the robot's base_link, not the camera: the version's rig.json holds
the camera mount T_base_camera, and base_link = T_world_camera @ inv(T_base_camera)
(`"frame": "base_link"`). A version without rig.json (published before the rig was
kept) answers the camera centre and says so (`"frame": "camera"`). The cell is the
base_link's cell; the direction is the camera's forward axis binned as the grid
stage bins keyframes (MAP_FORMAT.md "Directions").

A cloud's answer is the pose of the frame its points are given in (`"frame": "local"`: base_link for a sweep
moved by its mount, the odometry frame for an accumulated L-PC), T_map_local of stages.lpc; its direction is that
frame's x axis (forward) binned the same way. `inliers` counts the down-sampled L-PC points within
lpc.verify_distance_m of the G-PC, `fitness` is their fraction. Decisions made here:
- the ground model that the L-PC verification needs (its structure test) comes from gpc.ply itself: the points
  stages.gpc.io colours as ground are the build's SMRF ground, and the ground height at a point is the median
  height of the ground points nearest to it horizontally (a plant's footprint takes its rim's height, as the
  build's inpainted DEM does). A gpc.ply without normals or class colours is refused.
- a guess is x, y and yaw only; the local frame is taken as level, and its height comes from the ground: the
  median, over 0.5 m cells of the L-PC, of the map's ground height where the guess puts the cell minus the cell's
  lowest points (its 5th height percentile).
- without a guess, the global registration runs over the whole G-PC: seconds on a small field, minutes on a full
  date's G-PC. With one, the G-PC is cropped around it (stages.lpc).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from pipeline.store import MapVersion, load_map

if TYPE_CHECKING:
    from stages.lpc import LpcConfig

CLOUD_SUFFIXES = (".ply", ".pcd", ".las", ".laz")
GROUND_NEIGHBOURS = 8  # ground points whose median height is the ground height at a place
HEIGHT_CELL_M, HEIGHT_PERCENTILE = 0.5, 5.0  # the guess's height: L-PC cells and the percentile of their lowest points


def _grids(version: MapVersion) -> dict[str, Any]:
    from stages.grid import io as grid_io

    out = {}
    for rel in sorted(version.files):
        if rel.startswith("grid/occupancy_") and rel.endswith("cm.json"):
            grid = grid_io.grid_from_json(version.read_json(rel), source=rel)
            out[grid.key] = grid
    return out


def answer_pose(T_world_cam: NDArray[np.float64], rig: dict[str, Any] | None) -> tuple[NDArray[np.float64], str, float]:
    """The pose an answer gives: base_link (4, 4) when the rig has the camera mount, else the camera; its frame name,
    and the heading of its forward axis (base_link x, or the camera's optical z) in degrees CCW from east."""
    if rig is not None and "camera" in rig:
        T = T_world_cam @ np.linalg.inv(np.asarray(rig["camera"], float))
        forward, frame = T[:3, 0], "base_link"
    else:
        T, forward, frame = T_world_cam, T_world_cam[:3, 2], "camera"
    return T, frame, float(np.degrees(np.arctan2(forward[1], forward[0])))


def reloc_indices(files: Iterable[str], dates: Sequence[str]) -> list[tuple[str, str]]:
    """(date, reloc_index.npz path inside the version) of each date that has one, newest first: reloc/ is the
    version's newest date (the map robots mostly see), dates/<date>/reloc/ each earlier date of the season."""
    names = set(files)
    out = [(dates[-1], "reloc/reloc_index.npz")] if dates and "reloc/reloc_index.npz" in names else []
    return out + [(d, f"dates/{d}/reloc/reloc_index.npz") for d in sorted(dates[:-1], reverse=True)
                  if f"dates/{d}/reloc/reloc_index.npz" in names]


def answer_for(version: MapVersion, image_rgb: NDArray[np.uint8]) -> dict[str, Any]:
    """The localisation answer of one image (H, W, 3) RGB in `version`: tried against the newest date's keyframes,
    then each earlier date's (stages.reloc.localize_in_order); `map_date` names the date that answered."""
    from stages.grid import cell_of, direction_of
    from stages.reloc import RelocConfig, Relocalizer, load_index, localize_in_order

    indices = reloc_indices(version.files, version.dates)
    if not indices:
        return {"ok": False, "reason": f"map version {version.name} has no relocalisation index",
                "map_version": version.name}
    config = RelocConfig()
    relocalizers = ((d, Relocalizer(load_index(version.local_path(rel).parent), config, None)) for d, rel in indices)
    date, result = localize_in_order(relocalizers, image_rgb)  # an earlier date's index loads only when needed
    if not result.ok:
        return {"ok": False, "reason": result.reason, "map_version": version.name}
    grids = _grids(version)
    T, frame, yaw = answer_pose(result.T_world_cam, version.read_json("rig.json") if "rig.json" in version.files else None)
    x, y, z = (float(v) for v in T[:3, 3])
    cells = {key: [int(v) for v in cell_of(grid, np.array([x, y]))] for key, grid in grids.items()}
    first = grids[min(grids)] if grids else None
    return {"ok": True, "x": round(x, 3), "y": round(y, 3), "z": round(z, 3), "yaw_deg": round(yaw, 2), "frame": frame,
            "cell": cells, "direction": direction_of(first, result.T_world_cam[:3, :3]) if first else None,
            "inliers": int(result.inliers), "map_version": version.name, "map_date": date}


def localize_image(store: str | Path, field: str, image: Path, version: str = "latest") -> dict[str, Any]:
    """Load the map version and localise the image file in it."""
    import cv2

    bgr = cv2.imread(str(image))
    if bgr is None:
        raise InputError(f"{image}: not a readable image")
    return answer_for(load_map(store, field, version), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def _open3d_errors_only() -> Any:
    import open3d as o3d

    return o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error)


def read_cloud(path: Path) -> NDArray[np.float64]:
    """The finite points (N, 3) of a .ply/.pcd (open3d) or .las/.laz (laspy) file; InputError naming the file."""
    from pipeline.survey.clouds import read_las_cloud, read_open3d_cloud

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise InputError(f"{path}: not a point cloud file ({', '.join(CLOUD_SUFFIXES)})")
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        with _open3d_errors_only():  # its warnings go to stdout, where the answer JSON goes
            points = (read_las_cloud if suffix in (".las", ".laz") else read_open3d_cloud)(path)
    except Exception as exc:  # open3d, laspy and lazrs each raise their own
        raise InputError(f"{path}: not a readable point cloud ({exc})") from None
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) < 10:
        raise InputError(f"{path}: {len(points)} finite points; localisation needs at least 10")
    return points


@dataclass(frozen=True, eq=False)
class VersionGpc:
    """A version's gpc.ply as stages.lpc reads a G-PC (its GpcLike): points, normals and the ground height."""

    points: NDArray[np.float64]  # (N, 3) field ENU
    normals: NDArray[np.float64]  # (N, 3)
    ground_xyz: NDArray[np.float64]  # (G, 3) the points gpc.ply colours as ground
    _tree: Any  # scipy cKDTree over ground_xyz[:, :2]

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def ground_height_at(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Ground height (M,) at xy (M, 2): the median height of the GROUND_NEIGHBOURS nearest ground points."""
        k = min(GROUND_NEIGHBOURS, len(self.ground_xyz))
        _, j = self._tree.query(np.asarray(xy, dtype=np.float64).reshape(-1, 2), k=k)
        return np.median(self.ground_xyz[np.asarray(j).reshape(-1, k), 2], axis=1)


def version_gpc(version: MapVersion) -> VersionGpc | str:
    """The version's G-PC, or why it cannot be used (a string)."""
    if "gpc.ply" not in version.files:
        return f"map version {version.name} has no gpc.ply (no lidar map was built for its newest date)"
    if version.is_local:
        return read_version_gpc(Path(version.local_path("gpc.ply")), f"map version {version.name}")
    with tempfile.TemporaryDirectory(prefix="farmmap-gpc-") as tmp:  # open3d reads paths only
        (Path(tmp) / "gpc.ply").write_bytes(version.read_bytes("gpc.ply"))
        return read_version_gpc(Path(tmp) / "gpc.ply", f"map version {version.name}")


def read_version_gpc(path: Path, name: str) -> VersionGpc | str:
    """A gpc.ply written by stages.gpc.io (a version's, or one being staged), or why it cannot be used (a string
    that starts with name)."""
    import open3d as o3d
    from scipy.spatial import cKDTree

    from stages.gpc.io import GROUND_RGB, OTHER_RGB

    with _open3d_errors_only():
        pcd = o3d.io.read_point_cloud(str(path))
    points = np.asarray(pcd.points, dtype=np.float64)
    if len(points) < 10:
        return f"{name}: gpc.ply has {len(points)} points"
    if not pcd.has_normals() or not pcd.has_colors():
        return f"{name}: gpc.ply has no normals or no class colours (not written by stages.gpc.io)"
    colours = np.asarray(pcd.colors, dtype=np.float64)
    ground = np.linalg.norm(colours - GROUND_RGB, axis=1) < np.linalg.norm(colours - OTHER_RGB, axis=1)
    if not ground.any():
        return f"{name}: gpc.ply has no ground points"
    return VersionGpc(points, np.asarray(pcd.normals, dtype=np.float64), points[ground], cKDTree(points[ground, :2]))


def guess_pose(guess: tuple[float, float, float], local_xyz: NDArray[np.float64], gpc: VersionGpc) -> NDArray[np.float64]:
    """T_map_local (4, 4) of a guess (x, y, yaw_deg): level, at the height that puts the L-PC's ground on the map's."""
    x, y, yaw_deg = (float(v) for v in guess)
    a = math.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]
    T[:2, 3] = x, y
    cells = np.floor(local_xyz[:, :2] / HEIGHT_CELL_M).astype(np.int64)
    uniq, cell, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    cell = cell.reshape(-1)
    order = np.lexsort((local_xyz[:, 2], cell))  # by cell, then height
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    low = local_xyz[order[starts + (HEIGHT_PERCENTILE / 100.0 * (counts - 1)).astype(np.int64)]]  # (C, 3)
    centres = (uniq + 0.5) * HEIGHT_CELL_M  # (C, 2)
    on_map = centres @ T[:2, :2].T + T[:2, 3]
    T[2, 3] = float(np.median(gpc.ground_height_at(on_map) - low[:, 2]))
    return T


def cloud_answer(version: MapVersion, local_xyz: NDArray[np.float64], guess: tuple[float, float, float] | None = None,
                 config: LpcConfig | None = None) -> dict[str, Any]:
    """The localisation answer of one L-PC (N, 3), in its local frame, in `version` (config: the lpc section)."""
    from stages.grid import cell_of, direction_of
    from stages.lpc import localize_lpc

    if config is None:
        from pipeline.config import load_config

        config = load_config().lpc
    gpc = version_gpc(version)
    if isinstance(gpc, str):
        return {"ok": False, "reason": gpc, "map_version": version.name}
    try:
        result = localize_lpc(local_xyz, gpc, None if guess is None else guess_pose(guess, local_xyz, gpc), config)
    except InputError as exc:  # e.g. no L-PC point within lpc.max_range_m of the local origin
        return {"ok": False, "reason": str(exc), "map_version": version.name}
    if not result.ok:
        return {"ok": False, "reason": result.reason, "map_version": version.name}
    T = result.T_map_local
    x, y, z = (float(v) for v in T[:3, 3])
    grids = _grids(version)
    cells = {key: [int(v) for v in cell_of(grid, np.array([x, y]))] for key, grid in grids.items()}
    first = grids[min(grids)] if grids else None
    direction = None
    if first is not None:
        try:  # direction_of bins a rotation's z axis: give it one whose z is the local x (forward)
            direction = direction_of(first, T[:3, :3][:, [1, 2, 0]])
        except InputError:  # the local x axis points along the ground normal: no heading
            direction = None
    n_down = int(result.report.get("n_local_down", 0))
    return {"ok": True, "x": round(x, 4), "y": round(y, 4), "z": round(z, 4),
            "yaw_deg": round(math.degrees(math.atan2(T[1, 0], T[0, 0])), 3), "frame": "local", "cell": cells,
            "direction": direction, "inliers": int(round(result.fitness * n_down)), "fitness": round(result.fitness, 4),
            "inlier_rmse_mm": round(result.inlier_rmse * 1000.0, 2), "map_version": version.name}


def localize_cloud(store: str | Path, field: str, cloud: Path, version: str = "latest",
                   guess: tuple[float, float, float] | None = None, config: LpcConfig | None = None) -> dict[str, Any]:
    """Load the map version and localise the point cloud file (.ply/.pcd/.las/.laz, local frame) in its G-PC.

    guess: (x, y, yaw_deg) of the local frame in the map (GNSS, odometry), or None for a global registration;
    config: the L-PC settings (default: the lpc section of the resolved default config)."""
    points = read_cloud(cloud)
    return cloud_answer(load_map(store, field, version), points, guess, config)
