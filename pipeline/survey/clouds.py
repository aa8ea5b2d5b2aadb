"""Loose lidar sweeps: lidar/sweeps/*.pcd|*.ply|*.las|*.laz listed in sweeps.csv (t,file[,sensor]).

PCD and PLY are read by Open3D (`o3d.io.read_point_cloud`, NaN points kept so
that they are counted: organised PCDs pad missing returns with NaN), LAS and
LAZ by laspy (lazrs backend), with the scale and offset of the header applied.
Points are in the sensor frame. A sweep's `sensor` defaults to the rig's
lidar: the sensor named `lidar`, else the only sensor whose name starts with
`lidar`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.survey.config import ValidateConfig
from pipeline.survey.problems import Problems
from pipeline.survey.tables import check_increasing, read_table, resolve_listed
from pipeline.types import Rig, Sweep

CloudReader = Callable[[Path], NDArray[np.float64]]  # path -> (N, 3), NaN points included


def read_open3d_cloud(path: Path) -> NDArray[np.float64]:
    """x, y, z of a PCD or PLY file, NaN points kept."""
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(path, remove_nan_points=False, remove_infinite_points=False)
    points = np.asarray(cloud.points, dtype=np.float64)  # (N, 3)
    if points.size == 0:
        # Open3D warns and returns an empty cloud instead of raising
        raise ValueError("Open3D read no points (unreadable or empty file)")
    return points


def read_las_cloud(path: Path) -> NDArray[np.float64]:
    """x, y, z of a LAS or LAZ file (scaled coordinates)."""
    import laspy

    las = laspy.read(str(path))
    points = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1).astype(np.float64)  # (N, 3)
    if points.size == 0:
        raise ValueError("LAS file has no points")
    return points


def default_lidar_sensor(rig: Rig | None) -> str | None:
    if rig is None:
        return "lidar"
    if "lidar" in rig:
        return "lidar"
    lidars = [n for n in rig.sensors if n.startswith("lidar")]
    return lidars[0] if len(lidars) == 1 else None


@dataclass
class ListedSweep:
    t: float
    path: Path
    sensor: str | None
    format: str  # registry name: "pcd" | "ply" | "las" | "laz"
    where: str  # "line N" of the csv


def read_sweep_listing(
    csv: Path, folder: Path, formats: dict[str, str], problems: Problems, ordered: bool = True
) -> list[ListedSweep]:
    """The rows of a t,file[,sensor] table whose files exist and have one of `formats` (suffix -> name)."""
    table = read_table(csv, {"t": "float", "file": "str"}, problems, {"sensor": "str"})
    if table is None:
        return []
    if ordered:
        check_increasing(table, "t", problems)
    out: list[ListedSweep] = []
    for i, name in enumerate(table.strs["file"]):
        assert name is not None
        path = resolve_listed(folder, csv.parent, name)
        fmt = formats.get(path.suffix.lower())
        if fmt is None:
            problems.add(csv, table.where(i), f"{name} is not a {' / '.join(formats)} file")
        elif not path.is_file():
            problems.add(csv, table.where(i), f"sweep file {name} is listed but {path} does not exist")
        else:
            out.append(ListedSweep(float(table.floats["t"][i]), path, table.strs["sensor"][i], fmt, table.where(i)))
    return out


class SweepFiles:
    """lidar/sweeps/ with sweeps.csv, as a stream of sweeps."""

    def __init__(self, csv: Path, folder: Path, readers: dict[str, CloudReader], formats: dict[str, str], rig: Rig | None, rig_yaml: Path) -> None:
        self.csv = csv
        self.folder = folder
        self.readers = readers
        self.formats = formats
        self.rig = rig
        self.rig_yaml = rig_yaml

    def listing(self, problems: Problems) -> list[ListedSweep]:
        rows = read_sweep_listing(self.csv, self.folder, self.formats, problems)
        default = default_lidar_sensor(self.rig)
        out = []
        for row in rows:
            sensor = row.sensor or default
            if sensor is None:
                problems.add(self.csv, row.where, "no sensor given, and rig.yaml has no single lidar sensor to default to")
                continue
            if self.rig is not None and sensor not in self.rig:
                problems.add(self.csv, row.where, f"sensor '{sensor}' is not in rig.yaml")
                continue
            row.sensor = sensor
            out.append(row)
        return out

    def sweep_times(self, problems: Problems) -> list[tuple[float, str]]:
        return [(row.t, str(row.sensor)) for row in self.listing(problems)]

    def iter_sweeps(self, problems: Problems, config: ValidateConfig) -> Iterator[Sweep]:
        for row in self.listing(problems):
            try:
                raw = self.readers[row.format](row.path)
            except Exception as exc:  # each library raises its own; all mean unreadable
                problems.add(row.path, None, f"cannot read {row.format.upper()} sweep: {exc}")
                continue
            good = np.all(np.isfinite(raw), axis=1)  # (N,)
            n_nan = int((~good).sum())
            if n_nan == raw.shape[0]:
                problems.add(row.path, None, f"all {n_nan} points of the sweep are NaN ({self.csv.name} {row.where})")
                continue
            if n_nan / raw.shape[0] > config.max_nan_fraction:
                problems.add(row.path, None, f"{n_nan} of {raw.shape[0]} points are NaN ({n_nan / raw.shape[0]:.0%}, max_nan_fraction = {config.max_nan_fraction:g})")
                continue
            yield Sweep(t=row.t, sensor=str(row.sensor), kind="cloud", points_xyz=raw[good], point_dt=None, n_nan=n_nan)
