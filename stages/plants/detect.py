"""Plants from the G-PC (seed 001 §2.2.2, §3.1): clusters with k found from the data, then centre, R, h, cone.

The seed clusters the crop points with K-means for a known k (39 plants in
its Gazebo rows). Here k comes from the data:

1. the non-ground points at least `min_height_m` above the ground model are
   grouped by DBSCAN on their xy (scikit-learn): each group is one plant or a
   few touching ones;
2. a group's footprint (its xy rasterised, closed, holes filled) is turned
   into a distance transform (scipy.ndimage.distance_transform_edt); every
   plant is one of its peaks (the centre of the largest disc inside it), and
   two peaks are one plant unless the footprint narrows between them to less
   than `neck_ratio` of the smaller disc (touching plants meet at a neck);
3. the points are assigned to the peaks by the power diagram of the peak
   discs (|p - c|^2 - r^2: the radical axis between touching plants, through
   the points where their outlines meet), then re-assigned with the measured
   circles for `refine_iterations` rounds. `split_method="kmeans"` runs the
   seed's K-means instead (scipy.cluster.vq.kmeans2 started at the peaks): its
   Voronoi cut between centroids hands the edge of the bigger of two touching
   plants to the smaller one (the test field measures both).

Centre: a lidar on one side of the row samples the near side of a plant
densely and the far side sparsely, so the centroid of the points (the seed's
K-means centre) moves towards the sensor. The minimum enclosing circle of the
points' xy only needs the outline, and even with one half of the outline
missing it still holds the full widest chord, so its centre does not move;
it is also the seed's enveloping cylinder with the least radius R
(`centre_method` keeps the centroid and the top for comparison; the test
field measures all three). Height = `top_quantile` of z minus the ground
model at the centre; cone: geometry.fit_cone.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.ndimage as ndi
from numpy.typing import NDArray
from scipy.cluster.vq import kmeans2
from sklearn.cluster import DBSCAN

from stages.plants.config import PlantsConfig
from stages.plants.geometry import Cone, fit_cone, row_order, trimmed_enclosing_circle


class GpcLike(Protocol):
    """What plant detection needs of a G-PC; stages.gpc.Gpc has it (a stage imports no other stage)."""

    @property
    def points(self) -> NDArray[np.float64]: ...  # (N, 3) field ENU

    @property
    def is_ground(self) -> NDArray[np.bool_]: ...  # (N,)

    def ground_height_at(self, xy: NDArray[np.float64]) -> NDArray[np.float64]: ...  # (M, 2) -> (M,)


@dataclass(frozen=True)
class Plant:
    """One plant of the map, field ENU metres (MAP_FORMAT.md plants.csv)."""

    plant_id: str  # "p0001"..., in row order
    x: float
    y: float
    z_ground: float  # ground model height at the centre
    radius_m: float  # R: max horizontal extent from the centre (enveloping cylinder)
    height_m: float  # top minus z_ground
    n_points: int
    cone: Cone
    row: int = 0  # 0-based row index in the map's row order


def _footprint_peaks(
    xy: NDArray[np.float64], config: PlantsConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Plant seeds of one group's points xy (M, 2): centres (k, 2) and inscribed radii (k,) of its footprint's
    merged distance-transform peaks."""
    cell = config.footprint_cell_m
    pad = int(np.ceil(config.footprint_closing_m / cell)) + 2
    origin = xy.min(axis=0) - pad * cell
    ij = np.floor((xy - origin) / cell).astype(np.int64)  # (M, 2) col, row
    shape = (int(ij[:, 1].max()) + pad + 1, int(ij[:, 0].max()) + pad + 1)
    occ = np.zeros(shape, dtype=bool)
    occ[ij[:, 1], ij[:, 0]] = True
    rad = int(round(config.footprint_closing_m / cell))
    if rad > 0:
        yy, xx = np.mgrid[-rad : rad + 1, -rad : rad + 1]
        occ = ndi.binary_closing(occ, structure=(xx**2 + yy**2) <= rad * rad)
    occ = ndi.binary_fill_holes(occ)
    edt = ndi.distance_transform_edt(occ) * cell  # (rows, cols) inscribed radius at each cell
    size = max(3, int(config.min_plant_spacing_m / cell) | 1)
    peak = (edt == ndi.maximum_filter(edt, size=size)) & (edt >= config.min_plant_radius_m)
    rr, cc = np.nonzero(peak)
    order = np.argsort(-edt[rr, cc], kind="stable")
    kept: list[tuple[int, int]] = []
    for r, c in zip(rr[order], cc[order]):
        if all(not _same_plant(edt, (int(r), int(c)), k, config) for k in kept):
            kept.append((int(r), int(c)))
    if not kept:
        return np.zeros((0, 2)), np.zeros(0)
    rc = np.array(kept, dtype=np.int64)  # (k, 2) row, col
    return origin + (rc[:, ::-1] + 0.5) * cell, edt[rc[:, 0], rc[:, 1]]


def _power_labels(
    xy: NDArray[np.float64], centres: NDArray[np.float64], radii: NDArray[np.float64]
) -> NDArray[np.int64]:
    """Power-diagram cell (M,) of each point: argmin |p - c|^2 - r^2. Between two overlapping discs the
    boundary is their radical axis, through both intersection points, so neither disc's own part goes to
    the other (the overlap lens is inside both and harmless to either enclosing circle)."""
    power = np.sum((xy[:, None, :] - centres[None]) ** 2, axis=2) - radii[None] ** 2  # (M, k)
    return np.argmin(power, axis=1)


def _same_plant(edt: NDArray[np.float64], a: tuple[int, int], b: tuple[int, int], config: PlantsConfig) -> bool:
    """Whether two footprint peaks are one plant: close, or no neck narrower than neck_ratio between them."""
    cell = config.footprint_cell_m
    dist = float(np.hypot(a[0] - b[0], a[1] - b[1])) * cell
    if dist < config.min_plant_spacing_m:
        return True
    n = int(dist / cell) * 2 + 2
    line = np.linspace(a, b, n)
    neck = float(ndi.map_coordinates(edt, line.T, order=1).min())
    return neck >= config.neck_ratio * min(float(edt[a]), float(edt[b]))


def _measure(
    xy: NDArray[np.float64], z: NDArray[np.float64], method: str, trim_points: int, trim_m: float
) -> tuple[NDArray[np.float64], float]:
    """Centre (2,) and enveloping radius of one plant's points."""
    c, r = trimmed_enclosing_circle(xy, trim_points, trim_m)
    if method == "centroid":
        c = xy.mean(axis=0)
    elif method == "top":
        c = xy[z >= np.quantile(z, 0.9)].mean(axis=0)
    if method != "circle":
        r = float(np.linalg.norm(xy - c, axis=1).max())
    return c, r


def _split_group(xyz: NDArray[np.float64], config: PlantsConfig) -> list[NDArray[np.int64]]:
    """Indices into xyz (M, 3) of each plant of one DBSCAN group."""
    xy = xyz[:, :2]
    seeds, seed_r = _footprint_peaks(xy, config)
    if len(seeds) <= 1:
        return [np.arange(len(xyz))] if len(seeds) == 1 else []
    if config.split_method == "kmeans":  # the seed's K-means: a Voronoi cut between the cluster centroids
        _, labels = kmeans2(xy, seeds, iter=20, minit="matrix")
        return [np.flatnonzero(labels == i) for i in np.unique(labels)]
    labels = _power_labels(xy, seeds, seed_r)
    for _ in range(config.refine_iterations):
        ids = [i for i in np.unique(labels) if np.count_nonzero(labels == i) >= 3]
        circles = [
            _measure(xy[labels == i], xyz[labels == i, 2], "circle", config.trim_points, config.trim_m) for i in ids
        ]
        new = np.array(ids)[_power_labels(xy, np.array([c for c, _ in circles]), np.array([r for _, r in circles]))]
        if np.array_equal(new, labels):
            break
        labels = new
    return [np.flatnonzero(labels == i) for i in np.unique(labels)]


def _outside_neighbours(
    xy: NDArray[np.float64], i: int, centres: NDArray[np.float64], radii: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Mask (M,) of plant i's points xy (M, 2) outside the enclosing circle of every overlapping neighbour."""
    gap = np.linalg.norm(centres - centres[i], axis=1)
    mask = np.ones(len(xy), dtype=bool)
    for j in np.flatnonzero((gap < radii + radii[i]) & (np.arange(len(centres)) != i)):
        mask &= np.linalg.norm(xy - centres[j], axis=1) > radii[j]
    return mask


def detect_plants(gpc: GpcLike, config: PlantsConfig, report: dict[str, Any] | None = None) -> list[Plant]:
    """Plants of a G-PC, in row order with ids p0001...; fills `report` (counts, timings) when given."""
    t0 = time.perf_counter()
    pts = gpc.points[~gpc.is_ground]
    hag = pts[:, 2] - gpc.ground_height_at(pts[:, :2])
    pts = pts[hag >= config.min_height_m]
    groups = np.zeros(0, np.int64)
    if len(pts):
        groups = DBSCAN(eps=config.cluster_eps_m, min_samples=config.cluster_min_samples).fit(pts[:, :2]).labels_
    found: list[tuple[NDArray[np.float64], float, NDArray[np.float64]]] = []
    n_groups = n_split = 0
    for g in np.unique(groups[groups >= 0]):
        member = pts[groups == g]
        if len(member) < config.min_plant_points:
            continue
        n_groups += 1
        parts = _split_group(member, config)
        n_split += len(parts) > 1
        for idx in parts:
            if len(idx) >= config.min_plant_points:
                method = config.centre_method
                c, r = _measure(member[idx, :2], member[idx, 2], method, config.trim_points, config.trim_m)
                found.append((c, r, member[idx]))
    centres = np.array([c for c, _, _ in found]).reshape(-1, 2)
    z_ground = gpc.ground_height_at(centres) if len(found) else np.zeros(0)
    order, rows = row_order(centres, config.row_gap_m)
    radii = np.array([r for _, r, _ in found])
    plants: list[Plant] = []
    for rank, i in enumerate(order):
        c, r, p = found[i]
        d = np.linalg.norm(p[:, :2] - c, axis=1)
        radius = float(np.quantile(d, config.radius_quantile)) if config.radius_quantile < 1 else r
        core = d <= config.height_core_fraction * radius  # a touching neighbour's taller edge is not this top
        height = float(np.quantile(p[core, 2] if core.sum() >= 3 else p[:, 2], config.top_quantile) - z_ground[i])
        own = _outside_neighbours(p[:, :2], i, centres, radii)  # the overlap lens holds the neighbour's low edge
        cone = fit_cone(d[own], p[own, 2] - z_ground[i], radius, height)
        pid = f"p{rank + 1:04d}"
        plants.append(Plant(pid, float(c[0]), float(c[1]), float(z_ground[i]), radius, height, len(p), cone, int(rows[i])))
    if report is not None:
        report.update(
            {
                "n_candidate_points": int(len(pts)),
                "n_groups": n_groups,
                "n_groups_split": n_split,
                "n_plants": len(plants),
                "n_rows": int(rows.max()) + 1 if len(rows) else 0,
                "timings_s": {"detect": time.perf_counter() - t0},
            }
        )
    return plants
