"""The crop: who is planted where, how each plant grows, and its mesh on a date.

Follows seed 001 §2.4 (a Gazebo world of strip-cropped cabbage and bean rows
with varied spacing) and its §2.2.2 plant model (centre, radius R = maximal
horizontal extent, height h = maximal z). The season's history (deaths,
replants with new ids) is drawn once per seed from per-plant streams, so a
plant's fate and shape never depend on which dates are simulated. Growth is
logistic in days since planting; a date only scales the plant and adds a
little wind to its leaves.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stages.simulate.config import SimulateConfig
from stages.simulate.rng import key_of, stream

SEASON_END = dt.date(2018, 10, 31)  # plants that would die after this simply live
# Material ids of plant triangles (field.py owns the others).
CABBAGE_LEAF, CABBAGE_HEAD, BEAN_STEM, BEAN_LEAF = 5, 6, 7, 8

# (R0, Rmax, H0, Hmax, day_mid, tau_days): seedling size, asymptote, logistic midpoint and width.
GROWTH: dict[str, tuple[float, float, float, float, float, float]] = {
    "cabbage": (0.05, 0.30, 0.05, 0.30, 35.0, 8.0),  # seed 001 §2.1: 50 cm diameter, 25 cm tall at harvest
    "bean": (0.04, 0.22, 0.06, 0.48, 30.0, 7.0),
}


@dataclass(frozen=True)
class Plant:
    """One plant of the season; a replant of the same spot is a new Plant with a new id."""

    plant_id: str
    species: str
    x: float
    y: float
    planted: dt.date
    died: dt.date | None  # first date it is missing
    r_scale: float  # per-plant multiplier of the radius asymptote
    h_scale: float  # per-plant multiplier of the height asymptote
    day_shift: float  # per-plant shift of the logistic midpoint, days
    shape_key: int  # seeds the plant's own leaf layout

    def present_on(self, date: dt.date) -> bool:
        return self.planted <= date and (self.died is None or date < self.died)


def population(config: SimulateConfig) -> list[Plant]:
    """Every plant of the season in row order (originals and replants)."""
    lay = config.layout
    n = int(np.floor(lay.row_length_m / lay.plant_spacing_m + 1e-9)) + 1
    plants: list[Plant] = []
    for r, species in enumerate(lay.rows):
        y_row = lay.first_row_y_m + r * lay.row_spacing_m
        planting = config.cabbage_planting_date if species == "cabbage" else config.bean_planting_date
        for k in range(n):
            rng = stream(config.seed, "plant-spot", r, k)
            x = lay.row_start_x_m + k * lay.plant_spacing_m + rng.normal(0.0, lay.plant_jitter_m)
            y = y_row + rng.normal(0.0, lay.plant_jitter_m)
            base_id = f"R{r + 1}-{k + 1:02d}"
            start, gen = planting, 0
            while start <= SEASON_END and gen < 4:
                pid = base_id + ("" if gen == 0 else "abc"[gen - 1])
                died = _death_day(start, config, rng)
                plants.append(
                    Plant(
                        plant_id=pid,
                        species=species,
                        x=float(x),
                        y=float(y),
                        planted=start,
                        died=died,
                        r_scale=float(np.clip(rng.normal(1.0, 0.12), 0.7, 1.3)),
                        h_scale=float(np.clip(rng.normal(1.0, 0.10), 0.75, 1.25)),
                        day_shift=float(rng.normal(0.0, 3.0)),
                        shape_key=key_of(f"{config.seed}/{pid}"),
                    )
                )
                if died is None or rng.random() >= config.replant_fraction:
                    break
                lo, hi = config.replant_after_days
                start = died + dt.timedelta(days=int(rng.integers(lo, hi + 1)))
                # a replant sits a few cm from where the old one stood
                x, y = x + rng.normal(0.0, 0.02), y + rng.normal(0.0, 0.02)
                gen += 1
    return plants


def _death_day(start: dt.date, config: SimulateConfig, rng: np.random.Generator) -> dt.date | None:
    rate = config.plant_death_rate_per_day
    if rate <= 0.0:
        rng.random()  # keep the stream's draw count independent of the rate
        return None
    days = rng.exponential(1.0 / rate)
    death = start + dt.timedelta(days=int(days) + 1)
    return death if death <= SEASON_END else None


def target_size(plant: Plant, date: dt.date) -> tuple[float, float]:
    """(radius, height) in metres the plant is grown to on `date` (logistic in days since planting)."""
    r0, rmax, h0, hmax, mid, tau = GROWTH[plant.species]
    days = (date - plant.planted).days
    g = 1.0 / (1.0 + np.exp(-(days - mid - plant.day_shift) / tau))
    return float(r0 + (rmax * plant.r_scale - r0) * g), float(h0 + (hmax * plant.h_scale - h0) * g)


@dataclass(frozen=True, eq=False)
class PlantMesh:
    vertices: NDArray[np.float64]  # (V, 3) field ENU
    triangles: NDArray[np.int64]  # (T, 3)
    material: NDArray[np.int32]  # (T,)
    colour: NDArray[np.float32]  # (T, 3) linear RGB albedo
    radius_m: float  # true max horizontal extent from (x, y)
    height_m: float  # true max height above the plant's base


def plant_mesh(plant: Plant, date: dt.date, base_z: float, seed: int) -> PlantMesh:
    """The plant's mesh on `date`, standing on ground height `base_z`."""
    radius, height = target_size(plant, date)
    shape = np.random.default_rng(plant.shape_key)  # the same layout on every date
    wind = stream(seed, "wind", key_of(date.isoformat()), plant.shape_key % (2**31))
    if plant.species == "cabbage":
        v, f, m, c = _cabbage(radius, height, shape, wind)
    else:
        v, f, m, c = _bean(radius, height, shape, wind)
    v = v + np.array([plant.x, plant.y, base_z])
    v[:, 2] = np.maximum(v[:, 2], base_z + 0.003)  # no leaf tip below the soil
    r_true = float(np.max(np.hypot(v[:, 0] - plant.x, v[:, 1] - plant.y)))
    h_true = float(np.max(v[:, 2]) - base_z)
    return PlantMesh(v, f, m, c.astype(np.float32), r_true, h_true)


def _grid_faces(n_rows: int, n_cols: int, offset: int) -> NDArray[np.int64]:
    """Two triangles per cell of an (n_rows, n_cols) vertex grid -> (2*(n_rows-1)*(n_cols-1), 3)."""
    i = (np.arange(n_rows - 1)[:, None] * n_cols + np.arange(n_cols - 1)[None, :]).ravel() + offset
    return np.concatenate([np.stack([i, i + 1, i + n_cols + 1], 1), np.stack([i, i + n_cols + 1, i + n_cols], 1)])


def _blade(az: float, length: float, rise: float, width: float, elev0: float, bend: float,
           base: NDArray[np.float64], cup: float) -> NDArray[np.float64]:
    """Vertices (5*5, 3) of a curved leaf blade leaving `base` at azimuth `az`.

    The midrib starts at elevation `elev0` and bends down by `bend` radians; its
    horizontal reach is `length` and its rise is scaled to `rise`, so a leaf's
    tip lands where the growth curve puts it. Across the blade it is cupped.
    """
    s = np.linspace(0.0, 1.0, 5)  # along the midrib
    ang = elev0 - bend * s
    dxy, dz = np.cos(ang), np.sin(ang)
    rho = np.concatenate([[0.0], np.cumsum((dxy[1:] + dxy[:-1]) / 2)])
    z = np.concatenate([[0.0], np.cumsum((dz[1:] + dz[:-1]) / 2)])
    rho = rho / max(rho[-1], 1e-9) * length
    z = z / max(np.max(np.abs(z)), 1e-9) * rise
    w = width * np.sin(np.pi * (0.12 + 0.8 * s))  # narrow at the petiole, broad then round at the tip
    u = np.linspace(-1.0, 1.0, 5)  # across the blade
    fwd = np.array([np.cos(az), np.sin(az), 0.0])
    side = np.array([-np.sin(az), np.cos(az), 0.0])
    pts = (
        base
        + rho[:, None, None] * fwd
        + (w[:, None] * u[None, :])[..., None] * side
        + (z[:, None] + cup * w[:, None] * u[None, :] ** 2)[..., None] * np.array([0.0, 0.0, 1.0])
    )
    return pts.reshape(-1, 3)


MeshParts = tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int32], NDArray[np.float64]]


def _cabbage(radius: float, height: float, shape: np.random.Generator, wind: np.random.Generator) -> MeshParts:
    """A rosette of curved leaves around a head (seed 001 Fig. 1)."""
    verts, faces, mats, cols = [], [], [], []
    n_leaves = int(shape.integers(10, 15))
    phase = shape.uniform(0, 2 * np.pi)
    hue = shape.normal(0.0, 0.04)
    count = 0
    for i in range(n_leaves):
        q = i / max(n_leaves - 1, 1)  # 0: outer, oldest leaf; 1: inner, young leaf
        az = phase + i * np.deg2rad(137.5) + shape.normal(0, 0.15) + wind.normal(0, 0.05)
        reach = radius * (1.0 - 0.55 * q) * shape.uniform(0.9, 1.0)
        rise = height * (0.55 + 0.4 * q) * shape.uniform(0.85, 1.0)
        elev0 = np.deg2rad(50 + 35 * q) + wind.normal(0, 0.05)
        # outer leaves arc back down to the soil, inner ones stay upright around the head
        bend = elev0 + (1.0 - q) * (elev0 - np.deg2rad(10))
        width = reach * shape.uniform(0.32, 0.42)
        base = np.array([0.0, 0.0, 0.01 + 0.15 * q * height])
        v = _blade(az, reach, rise, width, elev0, bend, base, cup=0.35)
        verts.append(v)
        f = _grid_faces(5, 5, count)
        faces.append(f)
        count += len(v)
        mats.append(np.full(len(f), CABBAGE_LEAF, np.int32))
        g = shape.uniform(0.85, 1.1)
        leaf = np.array([0.16 + hue, 0.34 + 0.06 * q, 0.14 + 0.05 * q]) * g
        cols.append(leaf[None, :] * shape.uniform(0.9, 1.1, (len(f), 1)))
    # the head: a squashed UV sphere, wrapped by the inner leaves
    n_az, n_el = 10, 6
    a = 0.32 * radius
    b = 0.42 * height
    th = np.linspace(0, 2 * np.pi, n_az, endpoint=False)
    el = np.linspace(-0.2, np.pi / 2, n_el)
    hv = np.stack(
        [a * np.cos(el)[:, None] * np.cos(th)[None, :], a * np.cos(el)[:, None] * np.sin(th)[None, :],
         b * (0.9 + np.sin(el))[:, None] * np.ones_like(th)[None, :]], -1
    ).reshape(-1, 3)
    idx = np.arange(n_el - 1)[:, None] * n_az + np.arange(n_az)[None, :]
    nxt = np.arange(n_el - 1)[:, None] * n_az + (np.arange(n_az)[None, :] + 1) % n_az
    idx, nxt = idx.ravel() + count, nxt.ravel() + count
    hf = np.concatenate([np.stack([idx, nxt, nxt + n_az], 1), np.stack([idx, nxt + n_az, idx + n_az], 1)])
    verts.append(hv)
    faces.append(hf)
    mats.append(np.full(len(hf), CABBAGE_HEAD, np.int32))
    head = np.array([0.42, 0.55, 0.30]) * (1 + hue)
    cols.append(head[None, :] * shape.uniform(0.92, 1.05, (len(hf), 1)))
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(mats), np.concatenate(cols)


def _bean(radius: float, height: float, shape: np.random.Generator, wind: np.random.Generator) -> MeshParts:
    """A stem with trifoliate leaves of small triangles at its nodes."""
    verts, faces, mats, cols = [], [], [], []
    r_stem = 0.006 + 0.01 * height
    th = np.array([0.0, 2.1, 4.2])
    ring = np.stack([r_stem * np.cos(th), r_stem * np.sin(th), np.zeros(3)], 1)
    top = 0.92 * height
    sv = np.concatenate([ring, ring + [0.0, 0.0, top]])
    sf = np.array([[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]])
    verts.append(sv)
    faces.append(sf)
    mats.append(np.full(6, BEAN_STEM, np.int32))
    cols.append(np.tile([[0.30, 0.40, 0.16]], (6, 1)))
    count = 6
    n_nodes = int(shape.integers(5, 9))
    hue = shape.normal(0.0, 0.03)
    for k in range(n_nodes):
        q = (k + 1) / n_nodes
        z = height * (0.22 + 0.7 * q)
        for side_k in range(2):  # a trifoliate leaf on each side of the node (opposite leaves)
            az = k * np.deg2rad(100) + side_k * np.pi + shape.normal(0, 0.3) + wind.normal(0, 0.08)
            reach = radius * (0.55 + 0.45 * np.sin(np.pi * min(q, 0.95))) * shape.uniform(0.85, 1.0)
            leaflet = max(0.42 * reach, 0.02)
            p0 = np.array([0.0, 0.0, z - 0.1 * height])
            p1 = np.array([np.cos(az) * (reach - leaflet), np.sin(az) * (reach - leaflet), z])
            side = np.array([-np.sin(az), np.cos(az), 0.0]) * 0.003
            v_list = [p0 - side, p0 + side, p1 + side, p1 - side]  # the petiole, a thin quad
            f_list = [[count, count + 1, count + 2], [count, count + 2, count + 3]]
            m_list = [BEAN_STEM, BEAN_STEM]
            for dang in (0.0, 1.0, -1.0):  # three leaflets from the petiole's end
                a2 = az + dang + wind.normal(0, 0.06)
                d = np.array([np.cos(a2), np.sin(a2), 0.0])
                ln = leaflet * (1.0 if dang == 0.0 else 0.8)
                droop = np.array([0.0, 0.0, -0.3 * ln + shape.normal(0, 0.1) * ln])
                s2 = np.array([-d[1], d[0], 0.0]) * 0.42 * ln
                tip = p1 + d * ln + droop
                mid = p1 + d * 0.45 * ln + 0.4 * droop + [0.0, 0.0, 0.1 * ln]
                b = count + len(v_list)
                v_list += [p1, mid + s2, tip, mid - s2]
                f_list += [[b, b + 1, b + 2], [b, b + 2, b + 3]]
                m_list += [BEAN_LEAF, BEAN_LEAF]
            verts.append(np.array(v_list))
            faces.append(np.array(f_list))
            mats.append(np.array(m_list, np.int32))
            leaf = np.array([0.12 + hue, 0.30 + 0.05 * q, 0.08])
            c = np.tile(leaf, (len(f_list), 1)) * shape.uniform(0.85, 1.12, (len(f_list), 1))
            c[:2] = [0.30, 0.40, 0.16]
            cols.append(c)
            count += len(v_list)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(mats), np.concatenate(cols)
