"""A synthetic strip-cropped field with known answers, for the G-PC, plants and L-PC tests.

Layout (drawn once per seed): `N_ROWS` rows `ROW_SPACING` apart on raised beds
(flat bed top, cosine flanks down to a furrow between rows), the whole field
tilted a few percent and turned by `YAW_DEG` in ENU. Plants of three shapes:
domes (upper half-ellipsoid), ellipsoids (widest at mid height) and inverted
cones (the seed's §2.2.2 envelope: narrow at the stem, widest at the top), on
a short bare stem (`lift`, 4-6 cm: the canopy of a cabbage or a lettuce does
not rest on the soil), some pairs TOUCHING or overlapping by up to 4 cm.

Sampling (drawn per pass seed) imitates a side-looking lidar 0.9 m up,
driving the furrow on each row's -v side: a plant point is kept with
probability 0.9 cos(near) + 0.12 cos(far) (the cosines of its normal with the
directions to the near sensor and to the one in the next furrow, clipped at 0),
so the near side is dense, the far side sparse and surfaces facing down (the
underside of a canopy, self-occluded from above) unseen; the soil under canopies is
occluded; Gaussian noise `noise_m` on every point, plus isolated outliers in
the air and below ground. Truth: each point's kind (-1 ground, -2 outlier,
i >= 0 plant i), each plant's centre, radius (max horizontal extent of the
noise-free surface), height (top minus ground at the centre) and cone base radius.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from pipeline.types import GtPlant
from stages.gpc import Gpc, GpcConfig, build_gpc

N_ROWS = 4
PLANTS_PER_ROW = 15
ROW_SPACING = 1.0  # m, across the rows
BED_HALF_WIDTH = 0.33  # m, flat top of a bed
FURROW_DEPTH = 0.07  # m
YAW_DEG = 20.0  # the row direction, counter-clockwise from ENU east
OFFSET = np.array([3.0, -1.0])  # ENU of the layout origin
SENSOR_HEIGHT = 0.9
FAR_SIDE = 0.12  # relative density of the far side, seen from the next furrow
GROUND_DENSITY = 10_000.0  # candidate points per m^2 (1 cm spacing)
PLANT_DENSITY = 30_000.0  # candidate points per m^2 of plant surface, before visibility thinning
GROUND = -1
OUTLIER = -2


@dataclass(frozen=True)
class PlantSpec:
    u: float  # along the row, m
    v: float  # across, m
    radius: float  # max horizontal extent
    shape_height: float  # canopy height above the stem top
    lift: float  # bare stem: canopy bottom above the ground at the centre
    shape: str  # dome | ellipsoid | cone
    base_radius: float  # cone: radius at the canopy bottom; else = radius at the bottom rim


@dataclass(frozen=True, eq=False)
class Field:
    plants: tuple[PlantSpec, ...]
    truth: tuple[GtPlant, ...]  # ENU
    touching: tuple[tuple[int, int], ...]  # plant index pairs whose canopies touch or overlap
    cone_base: dict[str, float]  # plant_id -> base radius (cone-shaped plants)


@dataclass(frozen=True, eq=False)
class Pass:
    points: NDArray[np.float64]  # (N, 3) ENU
    kind: NDArray[np.int64]  # (N,) GROUND, OUTLIER or plant index
    isolated: NDArray[np.bool_]  # (N,) outliers further than 5 cm from every surface point


def _rot() -> NDArray[np.float64]:
    a = np.radians(YAW_DEG)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def to_enu(uv: NDArray[np.float64]) -> NDArray[np.float64]:
    """Layout (u along the row, v across) -> ENU xy, (M, 2)."""
    return uv @ _rot().T + OFFSET


def to_uv(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    return (xy - OFFSET) @ _rot()


def ground_z_uv(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Ground height: 2 % along, 1 % across, raised beds on the rows and furrows between them."""
    d = np.abs(v - np.round(v / ROW_SPACING) * ROW_SPACING)  # distance to the nearest row centre line
    t = np.clip((d - BED_HALF_WIDTH) / (ROW_SPACING / 2 - BED_HALF_WIDTH), 0.0, 1.0)
    return 0.02 * u + 0.01 * v - FURROW_DEPTH * 0.5 * (1.0 - np.cos(np.pi * t))


def ground_z(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    uv = to_uv(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    return ground_z_uv(uv[:, 0], uv[:, 1])


@lru_cache(maxsize=4)
def make_field(seed: int = 7) -> Field:
    rng = np.random.default_rng(seed)
    specs: list[PlantSpec] = []
    touching: list[tuple[int, int]] = []
    shapes = ("dome", "ellipsoid", "cone")
    for row in range(N_ROWS):
        u = 0.3
        prev_r = 0.0
        for k in range(PLANTS_PER_ROW):
            r = float(rng.uniform(0.15, 0.30))
            if k > 0:
                touch = k % 4 == 2  # every fourth plant touches (or overlaps) its predecessor
                gap = float(rng.uniform(-0.04, 0.0)) if touch else float(rng.uniform(0.04, 0.20))
                u += prev_r + r + gap
                if touch:
                    touching.append((len(specs) - 1, len(specs)))
            shape = shapes[int(rng.integers(3))]
            h = float(rng.uniform(0.15, 0.40))
            base = r if shape != "cone" else float(rng.uniform(0.3, 0.6)) * r
            v = row * ROW_SPACING + float(rng.normal(0.0, 0.02))
            specs.append(PlantSpec(u, v, r, h, float(rng.uniform(0.04, 0.06)), shape, base))
            prev_r = r
    truth: list[GtPlant] = []
    cone_base: dict[str, float] = {}
    for i, s in enumerate(specs):
        x, y = to_enu(np.array([[s.u, s.v]]))[0]
        pid = f"t{i:03d}"
        truth.append(GtPlant(pid, float(x), float(y), s.radius, s.lift + s.shape_height, s.shape))
        if s.shape == "cone":
            cone_base[pid] = s.base_radius
    return Field(tuple(specs), tuple(truth), tuple(touching), cone_base)


def _plant_surface(s: PlantSpec, rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points (M, 3) and outward normals (M, 3) on a plant's canopy in layout coordinates (z above the stem top)."""
    r, h = s.radius, s.shape_height
    if s.shape == "cone":
        slant = np.hypot(r - s.base_radius, h)
        area = np.pi * (r + s.base_radius) * slant + np.pi * r * r
        m = int(area * PLANT_DENSITY)
        side = rng.random(m) < np.pi * (r + s.base_radius) * slant / area
        t = np.sqrt(rng.uniform((s.base_radius / r) ** 2, 1.0, m))  # radius fraction, area-uniform on the side
        rad = np.where(side, t * r, r * np.sqrt(rng.random(m)))
        z = np.where(side, h * (rad - s.base_radius) / (r - s.base_radius), h)
        phi = rng.uniform(0, 2 * np.pi, m)
        tilt = np.arctan2(r - s.base_radius, h)
        nr = np.where(side, np.cos(tilt), 0.0)
        nz = np.where(side, -np.sin(tilt), 1.0)
    else:
        cz = 0.0 if s.shape == "dome" else h / 2
        c = h if s.shape == "dome" else h / 2
        area = (2 if s.shape == "dome" else 4) * np.pi * r * max(r, c) * 0.8
        m = int(area * PLANT_DENSITY)
        w = rng.normal(size=(m, 3))
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        if s.shape == "dome":
            w[:, 2] = np.abs(w[:, 2])
        phi = np.arctan2(w[:, 1], w[:, 0])
        rad = r * np.hypot(w[:, 0], w[:, 1])
        z = cz + c * w[:, 2]
        n = np.column_stack([w[:, 0] / r, w[:, 1] / r, w[:, 2] / c])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        nr, nz = np.hypot(n[:, 0], n[:, 1]), n[:, 2]
    pts = np.column_stack([s.u + rad * np.cos(phi), s.v + rad * np.sin(phi), z])
    nrm = np.column_stack([nr * np.cos(phi), nr * np.sin(phi), nz])
    return pts, nrm


def sample_pass(field: Field, seed: int, noise_m: float = 0.003, outlier_fraction: float = 0.003) -> Pass:
    """One lidar pass over the field (see the module docstring), points in ENU."""
    rng = np.random.default_rng(seed)
    specs = field.plants
    u_max = max(s.u + s.radius for s in specs) + 0.3
    v_lo, v_hi = -0.5 * ROW_SPACING, (N_ROWS - 0.5) * ROW_SPACING
    n_g = int(GROUND_DENSITY * u_max * (v_hi - v_lo))
    g_uv = np.column_stack([rng.uniform(0.0, u_max, n_g), rng.uniform(v_lo, v_hi, n_g)])
    centres = np.array([[s.u, s.v] for s in specs])
    radii = np.array([s.radius for s in specs])
    d = np.linalg.norm(g_uv[:, None, :] - centres[None], axis=2)  # (n_g, P)
    g_uv = g_uv[~(d < radii[None]).any(axis=1)]  # the soil under a canopy is occluded
    parts = [np.column_stack([g_uv, ground_z_uv(g_uv[:, 0], g_uv[:, 1])])]
    kinds = [np.full(len(g_uv), GROUND)]
    for i, s in enumerate(specs):
        p, n = _plant_surface(s, rng)
        zg = float(ground_z_uv(np.array([s.u]), np.array([s.v]))[0])
        p[:, 2] += zg + s.lift
        row_v = np.round(s.v / ROW_SPACING) * ROW_SPACING
        facing = []
        for side in (-0.5, 0.5):  # the near sensor (this row's pass) and the far one (the next row's pass)
            sensor = np.column_stack([p[:, 0], np.full(len(p), row_v + side * ROW_SPACING), np.full(len(p), SENSOR_HEIGHT)])
            view = sensor - p
            view /= np.linalg.norm(view, axis=1, keepdims=True)
            facing.append(np.clip(np.sum(view * n, axis=1), 0.0, 1.0))
        keep = rng.random(len(p)) < np.minimum(1.0, 0.9 * facing[0] + FAR_SIDE * facing[1])
        parts.append(p[keep])
        kinds.append(np.full(int(keep.sum()), i))
    clean = np.concatenate(parts)
    kind = np.concatenate(kinds)
    clean[:, :2] = to_enu(clean[:, :2])
    clean += rng.normal(0.0, noise_m, clean.shape)
    n_out = int(outlier_fraction * len(clean))
    n_low = n_out // 10
    o_uv = np.column_stack([rng.uniform(0, u_max, n_out), rng.uniform(v_lo, v_hi, n_out)])
    oz = ground_z_uv(o_uv[:, 0], o_uv[:, 1]) + np.concatenate(
        [rng.uniform(-0.8, -0.2, n_low), rng.uniform(0.1, 1.5, n_out - n_low)]
    )
    outliers = np.column_stack([to_enu(o_uv), oz])
    dist, _ = cKDTree(clean).query(outliers)
    points = np.concatenate([clean, outliers])
    kind = np.concatenate([kind, np.full(n_out, OUTLIER)])
    isolated = np.concatenate([np.zeros(len(clean), bool), dist > 0.05])
    return Pass(points, kind, isolated)


def windy(p: Pass, field: Field, sigma_m: float, seed: int) -> Pass:
    """The pass with each plant swayed by the wind: its top moved by N(0, sigma_m) in xy, the stem base fixed."""
    rng = np.random.default_rng(seed)
    pts = p.points.copy()
    for i, t in enumerate(field.truth):
        sel = p.kind == i
        frac = np.clip((pts[sel, 2] - ground_z(pts[sel, :2])) / t.height_m, 0.0, 1.0)
        pts[sel, :2] += frac[:, None] * rng.normal(0.0, sigma_m, 2)[None]
    return Pass(pts, p.kind, p.isolated)


@lru_cache(maxsize=2)
def survey_pass(seed: int = 11) -> Pass:
    """The mapping pass (cached so the G-PC, plants and L-PC tests share it)."""
    return sample_pass(make_field(), seed)


@lru_cache(maxsize=2)
def survey_gpc(seed: int = 11) -> Gpc:
    """The G-PC of the mapping pass with the default config (cached)."""
    return build_gpc(survey_pass(seed).points, GpcConfig())
