"""The demo field as a ray-castable scene: ground relief, shed, ditch, posts, plants.

The world of seed 001 §2.4 (its Gazebo strip-cropping field) in field ENU
metres (origin from configs/fields/demo.yaml). Everything is merged into ONE
open3d RaycastingScene geometry, so a hit's primitive id indexes per-triangle
arrays directly: material (procedural texture to evaluate), albedo and plant
index. Only the plants change between dates; ground, shed, ditch and posts are
static, as the cross-date registration of ARCHITECTURE.md expects.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from stages.simulate.config import SimulateConfig
from stages.simulate.plants import Plant, PlantMesh, plant_mesh, population
from stages.simulate.texture import ValueNoise

SOIL, WALL, ROOF, POST = 1, 2, 3, 4  # materials of static triangles (plants.py has the plants')
F64 = NDArray[np.float64]


def _smoothstep(e0: float, e1: float, x: F64) -> F64:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


class Terrain:
    """Ground height of the field: gentle relief, raised beds under the rows, the ditch."""

    def __init__(self, config: SimulateConfig) -> None:
        self.lay = config.layout
        self.noise = ValueNoise(config.seed, "relief", 2)
        lay = self.lay
        self.row_y = lay.first_row_y_m + lay.row_spacing_m * np.arange(len(lay.rows))  # (R,)
        self.row_x = (lay.row_start_x_m, lay.row_start_x_m + lay.row_length_m)

    def height(self, x: F64, y: F64) -> F64:
        """Ground z (N,) at points (N,)."""
        lay = self.lay
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        z = 0.05 * self.noise.value_noise(x, y, 9.0, 0) + 0.015 * self.noise.value_noise(x, y, 2.5, 1)
        # raised beds under the rows: the lanes between them are the furrows the wheels run in
        d = np.min(np.abs(y[..., None] - self.row_y), axis=-1)
        bed = 0.5 * (1 + np.cos(np.pi * np.clip(d / (0.45 * lay.row_spacing_m), 0, 1)))
        along = _smoothstep(self.row_x[0] - 2.0, self.row_x[0] - 0.5, x) * (
            1 - _smoothstep(self.row_x[1] + 0.5, self.row_x[1] + 2.0, x))
        z = z + 0.05 * bed * along
        return z - lay.ditch_depth_m * self.ditch(x, y)

    def ditch(self, x: F64, y: F64) -> F64:
        """1 on the ditch floor, 0 outside, smooth banks 0.35 m wide (N,)."""
        (y0, y1), (x0, x1) = self.lay.ditch_y_m, self.lay.ditch_x_m
        across = _smoothstep(y0 - 0.35, y0, y) * (1 - _smoothstep(y1, y1 + 0.35, y))
        return across * _smoothstep(x0 - 0.35, x0, x) * (1 - _smoothstep(x1, x1 + 0.35, x))

    def field_box(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the cultivated rectangle (where the soil has tine marks)."""
        lay = self.lay
        return (self.row_x[0] - 2.5, self.row_x[1] + 2.5,
                float(self.row_y[0]) - lay.row_spacing_m * 1.1, float(self.row_y[-1]) + lay.row_spacing_m * 1.1)


def _axis(lo: float, f0: float, f1: float, hi: float, fine: float) -> F64:
    """Grid coordinates: 1 m steps outside [f0, f1], `fine` steps inside (a tensor grid: no cracks)."""
    return np.unique(np.round(np.concatenate([np.arange(lo, f0, 1.0), np.arange(f0, f1, fine),
                                              np.arange(f1, hi + 1e-9, 1.0)]), 6))


def _ground(terrain: Terrain) -> tuple[F64, NDArray[np.int64]]:
    """Ground mesh vertices (V, 3), triangles (T, 3): far enough for a 30 m lidar range."""
    xs = _axis(-40.0, -10.0, 28.0, 52.0, 0.2)
    ys = _axis(-36.0, -7.0, 11.0, 42.0, 0.2)
    gx, gy = np.meshgrid(xs, ys)
    v = np.stack([gx, gy, terrain.height(gx, gy)], -1).reshape(-1, 3)
    nx, ny = len(xs), len(ys)
    i = (np.arange(ny - 1)[:, None] * nx + np.arange(nx - 1)[None, :]).ravel()
    f = np.concatenate([np.stack([i, i + 1, i + nx + 1], 1), np.stack([i, i + nx + 1, i + nx], 1)])
    return v, f


def _box(x0: float, y0: float, x1: float, y1: float, z0: float, z1: float, top: bool) -> tuple[F64, NDArray[np.int64]]:
    """An axis-aligned box's side walls (and top) as (8, 3) vertices, (8 or 10, 3) triangles."""
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    f = [[0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]
    if top:
        f += [[4, 5, 6], [4, 6, 7]]
    return v, np.array(f)


def _shed(config: SimulateConfig, terrain: Terrain) -> list[tuple[F64, NDArray[np.int64], int]]:
    """Walls (a box) and a gable roof (ridge along x) of the shed: (vertices, triangles, material)."""
    lay = config.layout
    (x0, y0), (x1, y1) = lay.shed_min_xy, lay.shed_max_xy
    zg = float(np.min(terrain.height(np.array([x0, x1, x0, x1]), np.array([y0, y0, y1, y1])))) - 0.1
    eave = zg + 0.1 + lay.shed_height_m
    ridge = eave + 0.35 * (y1 - y0)
    walls = _box(x0, y0, x1, y1, zg, eave, top=False)
    ym, o = 0.5 * (y0 + y1), 0.25  # roof overhang
    gv = np.array([[x0, y0, eave], [x0, y1, eave], [x0, ym, ridge], [x1, y0, eave], [x1, y1, eave], [x1, ym, ridge]])
    gables = (gv, np.array([[0, 1, 2], [3, 4, 5]]))
    slope = (ridge - eave) / (ym - y0)
    rv = np.array([[x0 - o, y0 - o, eave - o * slope], [x1 + o, y0 - o, eave - o * slope], [x1 + o, ym, ridge],
                   [x0 - o, ym, ridge], [x0 - o, y1 + o, eave - o * slope], [x1 + o, y1 + o, eave - o * slope]])
    roof = (rv, np.array([[0, 1, 2], [0, 2, 3], [3, 2, 5], [3, 5, 4]]))
    return [(*walls, WALL), (*gables, WALL), (*roof, ROOF)]


@dataclass(frozen=True, eq=False)
class Scene:
    """One date's field, ready to cast rays into."""

    raycaster: o3d.t.geometry.RaycastingScene
    material: NDArray[np.int32]  # (T,) per triangle
    albedo: NDArray[np.float32]  # (T, 3) per triangle (plants; procedural materials ignore it)
    plant_index: NDArray[np.int32]  # (T,) index into `plants`, -1 for static geometry
    plants: list[Plant]  # present on the date
    meshes: list[PlantMesh]  # same order as `plants`
    terrain: Terrain
    n_static: int  # triangles of the static geometry (they come first)

    def cast(self, rays: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.uint32], NDArray[np.float32]]:
        """Cast rays (N, 6) [origin, unit direction]: t_hit (N,) inf on a miss, primitive ids (N,),
        triangle normals (N, 3)."""
        out = self.raycaster.cast_rays(o3d.core.Tensor.from_numpy(np.ascontiguousarray(rays, np.float32)))
        return out["t_hit"].numpy(), out["primitive_ids"].numpy(), out["primitive_normals"].numpy()

    def occluded(self, rays: NDArray[np.float32], tfar: float = 100.0) -> NDArray[np.bool_]:
        """Whether each ray (N, 6) hits anything within `tfar` metres (shadow rays)."""
        t = o3d.core.Tensor.from_numpy(np.ascontiguousarray(rays, np.float32))
        return self.raycaster.test_occlusions(t, tfar=tfar).numpy().astype(bool)


def build_scene(config: SimulateConfig, date: dt.date) -> Scene:
    """The scene of `date`: static geometry plus the plants present on that date."""
    terrain = Terrain(config)
    parts: list[tuple[F64, NDArray[np.int64], int]] = []
    gv, gf = _ground(terrain)
    parts.append((gv, gf, SOIL))
    parts += _shed(config, terrain)
    for px, py in config.layout.posts_xy:
        zg = float(terrain.height(np.array([px]), np.array([py]))[0])
        parts.append((*_box(px - 0.04, py - 0.04, px + 0.04, py + 0.04, zg - 0.05, zg + config.layout.post_height_m,
                            top=True), POST))
    verts, tris, mats, cols, pidx = [], [], [], [], []
    count = 0
    for v, f, m in parts:
        verts.append(v)
        tris.append(f + count)
        mats.append(np.full(len(f), m, np.int32))
        cols.append(np.full((len(f), 3), 0.5, np.float32))
        pidx.append(np.full(len(f), -1, np.int32))
        count += len(v)
    n_static = int(sum(len(t) for t in tris))
    present = [p for p in population(config) if p.present_on(date)]
    bases = terrain.height(np.array([p.x for p in present]), np.array([p.y for p in present]))
    meshes = []
    for i, (plant, zb) in enumerate(zip(present, bases)):
        pm = plant_mesh(plant, date, float(zb), config.seed)
        meshes.append(pm)
        verts.append(pm.vertices)
        tris.append(pm.triangles + count)
        mats.append(pm.material)
        cols.append(pm.colour)
        pidx.append(np.full(len(pm.triangles), i, np.int32))
        count += len(pm.vertices)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(np.concatenate(verts).astype(np.float32)),
                     o3d.core.Tensor(np.concatenate(tris).astype(np.uint32)))
    return Scene(rc, np.concatenate(mats), np.concatenate(cols), np.concatenate(pidx), present, meshes,
                 terrain, n_static)
