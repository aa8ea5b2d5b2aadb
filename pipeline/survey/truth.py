"""odometry.csv, ground_truth/ and queries/ of a survey (SURVEY_FORMAT.md).

Ground truth is for evaluation only; nothing here feeds map building. Poses
are base_link in field ENU, quaternions [qw, qx, qy, qz] (scipy wants them
scalar last). A file of queries.csv is matched to queries/ by its path
relative to queries/ (images/q1.jpg) or by its bare name.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from pipeline.survey.clouds import read_sweep_listing
from pipeline.survey.layout import IMAGE_SUFFIXES, QUERY_CLOUD_FORMATS, index_csv
from pipeline.survey.problems import Problems
from pipeline.survey.tables import Table, check_increasing, read_table, resolve_listed
from pipeline.types import GroundTruth, GtPlant, GtQueryPose, GtStation, Odometry, QueryImage, QuerySweep, Trajectory

_POSE = {"x": "float", "y": "float", "z": "float", "qw": "float", "qx": "float", "qy": "float", "qz": "float"}


def read_odometry(path: Path, problems: Problems) -> Odometry | None:
    table = read_table(path, {"t": "float", "x": "float", "y": "float", "yaw_rad": "float"}, problems)
    if table is None:
        return None
    check_increasing(table, "t", problems)
    f = table.floats
    return Odometry(t=f["t"], x=f["x"], y=f["y"], yaw=f["yaw_rad"])


def _poses(table: Table, tol: float, problems: Problems) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Good-row mask (N,) and T_world_base (N, 4, 4) of a table with x,y,z,qw,qx,qy,qz."""
    f = table.floats
    q = np.stack([f["qw"], f["qx"], f["qy"], f["qz"]], axis=1)  # (N, 4)
    norm = np.linalg.norm(q, axis=1)  # (N,)
    good = np.abs(norm - 1.0) <= tol
    for i in np.flatnonzero(~good):
        problems.add(table.path, table.where(int(i)), f"quaternion {q[i].tolist()} is not unit (|q| = {norm[i]:.6g})")
    T = np.tile(np.eye(4), (len(table), 1, 1))  # (N, 4, 4)
    if good.any():
        qn = q[good] / norm[good, None]
        T[good, :3, :3] = Rotation.from_quat(qn[:, [1, 2, 3, 0]]).as_matrix()
    T[:, :3, 3] = np.stack([f["x"], f["y"], f["z"]], axis=1)
    return good, T


def _unique(table: Table, column: str, problems: Problems) -> None:
    seen: dict[str, int] = {}
    for i, v in enumerate(table.strs[column]):
        if v in seen:
            problems.add(table.path, table.where(i), f"{column} '{v}' repeats {table.where(seen[v])}")
        seen.setdefault(str(v), i)


def read_ground_truth(folder: Path, problems: Problems, tol: float) -> GroundTruth:
    trajectory = None
    if (folder / "trajectory.csv").exists():
        table = read_table(folder / "trajectory.csv", {"t": "float", **_POSE}, problems)  # type: ignore[dict-item]
        if table is not None:
            check_increasing(table, "t", problems)
            good, T = _poses(table, tol, problems)
            trajectory = Trajectory(t=table.floats["t"][good], T_world_base=T[good])
    plants: list[GtPlant] = []
    if (folder / "plants.csv").exists():
        spec = {"plant_id": "str", "x": "float", "y": "float", "radius_m": "float", "height_m": "float"}
        table = read_table(folder / "plants.csv", spec, problems, {"species": "str"})  # type: ignore[arg-type]
        if table is not None:
            _unique(table, "plant_id", problems)
            f = table.floats
            for i in range(len(table)):
                if f["radius_m"][i] < 0 or f["height_m"][i] < 0:
                    problems.add(table.path, table.where(i), "radius_m and height_m must not be negative")
                    continue
                plants.append(GtPlant(str(table.strs["plant_id"][i]), float(f["x"][i]), float(f["y"][i]), float(f["radius_m"][i]), float(f["height_m"][i]), table.strs["species"][i]))
    stations: list[GtStation] = []
    if (folder / "stations.csv").exists():
        table = read_table(folder / "stations.csv", {"name": "str", "x": "float", "y": "float", "heading_deg": "float"}, problems)
        if table is not None:
            _unique(table, "name", problems)
            f = table.floats
            stations = [GtStation(str(n), float(x), float(y), float(h)) for n, x, y, h in zip(table.strs["name"], f["x"], f["y"], f["heading_deg"])]
    queries: list[GtQueryPose] = []
    if (folder / "queries.csv").exists():
        table = read_table(folder / "queries.csv", {"file": "str", **_POSE}, problems)  # type: ignore[dict-item]
        if table is not None:
            good, T = _poses(table, tol, problems)
            queries = [GtQueryPose(str(table.strs["file"][i]), T[i]) for i in np.flatnonzero(good)]
    return GroundTruth(trajectory=trajectory, plants=plants, stations=stations, queries=queries)


def _pose_of(path: Path, queries_dir: Path, poses: dict[str, NDArray[np.float64]]) -> NDArray[np.float64] | None:
    rel = path.relative_to(queries_dir).as_posix() if path.is_relative_to(queries_dir) else path.name
    return poses.get(rel, poses.get(path.name))


def read_queries(
    folder: Path, gt: GroundTruth | None, problems: Problems, gt_file: Path | None = None
) -> tuple[list[QueryImage], list[QuerySweep]]:
    poses = {q.file: q.T_world_base for q in gt.queries} if gt is not None else {}
    images: list[QueryImage] = []
    sweeps: list[QuerySweep] = []
    used: set[str] = set()
    if (folder / "images").is_dir():
        csv = index_csv(folder, "images", "images.csv")
        table = read_table(csv, {"t": "float", "file": "str"}, problems)
        for i in range(len(table) if table is not None else 0):
            assert table is not None
            name = str(table.strs["file"][i])
            path = resolve_listed(folder / "images", csv.parent, name)
            if path.suffix.lower() not in IMAGE_SUFFIXES:
                problems.add(csv, table.where(i), f"{name} is not a .jpg or .png image")
            elif not path.is_file():
                problems.add(csv, table.where(i), f"query image {name} is listed but {path} does not exist")
            else:
                images.append(QueryImage(float(table.floats["t"][i]), path, _pose_of(path, folder, poses)))
    if (folder / "sweeps").is_dir():
        csv = index_csv(folder, "sweeps", "sweeps.csv")
        for row in read_sweep_listing(csv, folder / "sweeps", QUERY_CLOUD_FORMATS, problems, ordered=False):
            sweeps.append(QuerySweep(row.t, row.path, row.sensor, _pose_of(row.path, folder, poses)))
    for listed in [q.path for q in images] + [q.path for q in sweeps]:
        used.add(listed.relative_to(folder).as_posix() if listed.is_relative_to(folder) else listed.name)
        used.add(listed.name)
    if gt_file is not None:
        for name in poses:
            if name not in used:
                problems.add(gt_file, None, f"{name} has a true pose but is not a listed file of queries/")
    return images, sweeps
