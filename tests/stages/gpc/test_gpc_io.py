"""G-PC files: PLY in ENU, LAZ in UTM with the EPSG in its CRS, the picture."""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np
import open3d as o3d

from pipeline.geodesy import LocalFrame
from stages.gpc import Gpc
from stages.gpc.io import write_laz, write_picture, write_ply


def test_laz_is_utm_with_epsg_and_classes(gpc: Gpc, frame: LocalFrame, tmp_path: Path) -> None:
    path = tmp_path / "gpc.laz"
    write_laz(gpc, path, frame)
    las = laspy.read(path)
    assert las.header.are_points_compressed
    assert las.header.parse_crs().to_epsg() == frame.utm_epsg == 32616
    e, n, h = frame.enu_to_utm(gpc.points[:, 0], gpc.points[:, 1], gpc.points[:, 2])
    assert len(las.points) == len(gpc)
    assert 1e5 < las.x.min() and las.x.max() < 9e5 and 0 < las.y.min() < 1e7  # UTM easting/northing, metres
    np.testing.assert_allclose(np.asarray(las.x), e, atol=1e-3)
    np.testing.assert_allclose(np.asarray(las.y), n, atol=1e-3)
    np.testing.assert_allclose(np.asarray(las.z), h, atol=1e-3)
    cls = np.asarray(las.classification)
    assert set(np.unique(cls)) == {1, 2}
    assert int((cls == 2).sum()) == int(gpc.is_ground.sum())


def test_ply_round_trip(gpc: Gpc, tmp_path: Path) -> None:
    path = tmp_path / "gpc.ply"
    write_ply(gpc, path)
    back = o3d.io.read_point_cloud(path)
    np.testing.assert_allclose(np.asarray(back.points), gpc.points, atol=1e-6)
    np.testing.assert_allclose(np.asarray(back.normals), gpc.normals, atol=1e-6)
    assert back.has_colors()


def test_picture(gpc: Gpc, tmp_path: Path) -> None:
    auto = write_picture(gpc, tmp_path / "gpc.png")
    print(f"\nG-PC picture drawn by {auto}")
    assert auto in ("pyvista", "matplotlib")  # pyvista off screen (EGL) on this machine; matplotlib without OpenGL
    assert write_picture(gpc, tmp_path / "gpc_mpl.png", renderer="matplotlib") == "matplotlib"
    for name in ("gpc.png", "gpc_mpl.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
