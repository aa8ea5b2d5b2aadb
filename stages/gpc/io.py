"""Files of the G-PC (MAP_FORMAT.md gpc.ply, gpc.laz) and its picture for reports.

Functions that take a path; the artefact layer calls them.

- gpc.ply: binary PLY through open3d (`write_point_cloud`), field ENU metres,
  with the normals and a colour per class (ground brown, the rest green).
- gpc.laz: LAS 1.4, point format 6, LAZ through laspy's lazrs backend, in the
  field's UTM zone (`LocalFrame.enu_to_utm`, ellipsoidal heights), millimetre
  scale, the CRS as a WKT VLR (`LasHeader.add_crs(pyproj.CRS.from_epsg(...))`),
  ASPRS classes 2 = ground, 1 = unclassified for everything else (plants and
  any other structure: a height cut would not tell a post from a plant).
- picture: an oblique view rendered off screen by pyvista (VTK's EGL/OSMesa
  window, `pyvista.OFF_SCREEN = True`); where no off-screen OpenGL context can
  be made, a matplotlib top view instead. The renderer used is returned so the
  caller can put it in the report (this machine renders with pyvista/EGL).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import laspy
import numpy as np
import open3d as o3d
import pyproj
from numpy.typing import NDArray

from pipeline.errors import FarmmapError
from pipeline.geodesy import LocalFrame
from stages.gpc.build import Gpc

GROUND_RGB = np.array([0.55, 0.40, 0.25])
OTHER_RGB = np.array([0.20, 0.65, 0.20])
LAS_GROUND, LAS_UNCLASSIFIED = 2, 1
PICTURE_MAX_POINTS = 300_000

__all__ = ["write_laz", "write_picture", "write_ply"]


def _colours(gpc: Gpc) -> NDArray[np.float64]:
    return np.where(gpc.is_ground[:, None], GROUND_RGB[None], OTHER_RGB[None])  # (N, 3)


def write_ply(gpc: Gpc, path: Path) -> None:
    """Binary PLY of the G-PC in field ENU with normals and class colours (open3d)."""
    pcd = gpc.to_open3d()
    pcd.colors = o3d.utility.Vector3dVector(_colours(gpc))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not o3d.io.write_point_cloud(path, pcd, write_ascii=False):
        raise FarmmapError(f"{path}: open3d could not write the G-PC PLY")


def write_laz(gpc: Gpc, path: Path, frame: LocalFrame) -> None:
    """LAZ of the G-PC in UTM (EPSG of the field's zone in the header CRS), ground class 2, others 1."""
    e, n, h = frame.enu_to_utm(gpc.points[:, 0], gpc.points[:, 1], gpc.points[:, 2])
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.floor(np.array([e.min(), n.min(), h.min()])) if len(e) else np.zeros(3)
    header.add_crs(pyproj.CRS.from_epsg(frame.utm_epsg))
    las = laspy.LasData(header)
    las.x, las.y, las.z = e, n, h
    las.classification = np.where(gpc.is_ground, LAS_GROUND, LAS_UNCLASSIFIED).astype(np.uint8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        las.write(str(path), do_compress=path.suffix.lower() == ".laz", laz_backend=laspy.LazBackend.Lazrs)
    except (laspy.errors.LaspyException, OSError) as exc:
        raise FarmmapError(f"{path}: could not write the G-PC LAZ ({exc})") from exc


def _subsample(gpc: Gpc) -> NDArray[np.int64]:
    n = len(gpc)
    return np.arange(n) if n <= PICTURE_MAX_POINTS else np.linspace(0, n - 1, PICTURE_MAX_POINTS).astype(np.int64)


def _pyvista_picture(gpc: Gpc, path: Path, idx: NDArray[np.int64]) -> None:
    import os

    # Headless: VTK would try an X display first and warn "bad X server connection"; ask for EGL directly.
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    pv.OFF_SCREEN = True
    plotter: Any = pv.Plotter(off_screen=True, window_size=[1600, 1000])  # Any: pyvista's decorated methods confuse mypy
    try:
        plotter.set_background("white")
        cloud = pv.PolyData(gpc.points[idx])
        cloud["rgb"] = (_colours(gpc)[idx] * 255).astype(np.uint8)
        plotter.add_points(cloud, scalars="rgb", rgb=True, point_size=2.0, render_points_as_spheres=False)
        plotter.view_isometric()
        plotter.reset_camera()
        plotter.camera.zoom(1.5)  # VTK's reset leaves a wide margin around a flat, wide field
        plotter.screenshot(str(path))
    finally:
        plotter.close()


def _matplotlib_picture(gpc: Gpc, path: Path, idx: NDArray[np.int64]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12, 8), dpi=130)
    p = gpc.points[idx]
    ax.scatter(p[:, 0], p[:, 1], c=_colours(gpc)[idx], s=0.2, linewidths=0)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("G-PC, top view (ground brown, other green)")
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def write_picture(gpc: Gpc, path: Path, renderer: str = "auto") -> str:
    """PNG of the G-PC; renderer "auto" (pyvista off screen, else matplotlib), "pyvista" or "matplotlib".

    Returns the renderer that drew it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    idx = _subsample(gpc)
    if renderer in ("auto", "pyvista"):
        try:
            _pyvista_picture(gpc, path, idx)
            return "pyvista"
        except Exception as exc:  # no EGL/OSMesa/X: VTK raises or fails to make a context
            if renderer == "pyvista":
                raise FarmmapError(f"{path}: pyvista could not render off screen ({exc})") from exc
    _matplotlib_picture(gpc, path, idx)
    return "matplotlib"
