"""Plants from the G-PC (seed 001 §2.2.2, §3.1): clusters with k found from the data, then centre, R, h, cone.

The seed clusters the crop points with K-means for a known k (39 plants in
its Gazebo rows). Here k comes from the data:

0. the soil (soil_model): the ground model is a lower envelope (SMRF's DEM)
   under a soil band as thick as the range noise of the survey (a few cm with
   side-looking 2-D scanners, in layers a voxel grid spacing apart), and the
   band's upper half is not labelled ground: over the DEM it stands as high as
   a young plant. The soil level (median per `soil_cell_m` cell, the points a
   plant lifts left out) and the band's sigma (its lower half, which plants do
   not reach) are measured per cell; a point's height is taken over that level;
1. the non-ground points at least max(`min_height_m`, `noise_sigmas` sigma)
   above the soil are grouped by DBSCAN on their xy (scikit-learn): each group
   is one plant or a few touching ones;
2. a group's footprint (its xy rasterised, closed, holes filled) is turned
   into a distance transform (scipy.ndimage.distance_transform_edt); every
   plant is one of its peaks (the centre of the largest disc inside it), and
   two peaks are one plant unless the footprint narrows between them to less
   than `neck_ratio` of the smaller disc (touching plants meet at a neck). The
   canopy's height maxima at least `height_seed_spacing_m` from every such
   peak seed plants too: a plant between two larger ones that it overlaps has
   no inscribed-radius peak (2018-07-08: R 22, 28 and 35 cm, the last two
   overlapping by 20 cm, came out as two), but its top stands over its stem;
3. the points are assigned to the peaks by the power diagram of the peak
   discs (|p - c|^2 - r^2: the radical axis between touching plants, through
   the points where their outlines meet), then re-assigned with the measured
   circles for `refine_iterations` rounds; two parts whose circles hold each
   other's centre are one plant (touching plants meet at their outlines).
   `split_method="kmeans"` runs the seed's K-means instead (scipy.cluster.vq.kmeans2 started at the peaks): its
   Voronoi cut between centroids hands the edge of the bigger of two touching
   plants to the smaller one (the test field measures both);
4. each plant grows by the weaker points (over `grow_sigmas` sigma, chained to
   it, within `grow_max_m` of its circle, in its power cell): its lower leaves
   under the detection threshold count for R;
5. what is not a plant is dropped: taller than `max_height_m`, or at least
   `slender_min_height_m` tall and taller than `max_height_to_radius` R (marker
   posts, walls: a young plant seen at its top alone is slender but short), no
   top out of the soil band round it or R under `min_radius_m` (specks of the
   band), or standing where the ground model is steeper than
   `max_ground_slope` (a ditch's bank), or off the crop rows (in a row of
   fewer than `min_row_plants` plants: _in_rows);
6. R is grown by `radius_voxel_fraction` of the G-PC's voxel: a voxel grid
   keeps centroids, inside the plant's outline.

Centre: a lidar on one side of the row samples the near side of a plant
densely and the far side sparsely, so the centroid of the points (the seed's
K-means centre) moves towards the sensor. The minimum enclosing circle of the
points' xy only needs the outline, and even with one half of the outline
missing it still holds the full widest chord, so its centre does not move;
it is also the seed's enveloping cylinder with the least radius R, and R and
the cone are always measured about it. But real plants are not round: the
circle's centre follows the irregular outline (the longest outer leaves),
which is what the demo season's cabbages and beans show. The default centre
(`upper`) is the mean xy of the plant's points at or above the median of
their heights: the upper part (a cabbage's head and inner leaves, a bean's
upper nodes) stands over the stem, while the outer leaves spread and droop
with random reach; seen mostly from above, it is also leaned less by the
sampling than the centroid of all the points (the test field, sampled from
one side: lean -0.85 cm against the centroid's -2.5; the simulator's cabbages:
median 0.79 cm against the circle's 2.13 and the centroid's 1.02). Full demo
season, median centre error against the global fit, 05-04 ... 07-08:
`upper` 0.80 / 1.00 / 0.88 / 0.91 / 1.02 cm; `balanced` (the centroid where
the path passes on both sides and the row is seen evenly, the circle
elsewhere; the default before) 0.82 / 1.10 / 1.24 / 1.48 / 1.36. On the test
field's idealised cones and domes the circle stays best (0.17 cm):
`centre_method` keeps `balanced`, the circle, the centroid and the top.
Lean correction (`lean_correction`, view_lean): the upper part still leans
towards the lane it was seen from, because the far side's lower leaves hide
behind the near ones. The demo field's outer rows, each beside one lane only,
came out 0.4-1.0 cm (row 1) and 0.9-1.5 cm (row 4) towards their lane on every
date, the inner rows 0-0.5 cm towards the side with more lanes in reach. The
G-PC keeps the view sectors each voxel was seen from (stages.gpc.view_sectors),
so a plant seen from both sides gives its centre as seen from each side alone:
their middle is its centre and half their gap the lean, whose median over the
map moves back the plants seen from one side. Median centre error against the
global fit, 05-04 ... 07-08, the same G-PCs: before 0.74 / 0.65 / 0.79 / 0.87 /
1.02 cm; see README for the figures with it.
Where the sides show no lean (`axis_fallback`, axis_lean): the demo rig's 3-D
lidar alone sees the plants only from 4 m or more; its sides measure none, yet
each row leans 0.3-1.4 cm towards its lanes. A surface of revolution fitted to
a plant's upper part has the same axis from whichever side it was seen: the
median over a row of the upper centre's offset from that axis is the row's
lean, and the centre is the mean of the axis and the upper centre less its
row's lean. 3-D lidar alone, 05-04 ... 07-08: 0.80 / 0.83 / 0.91 / 1.16 / 1.24
-> 0.80 / 0.83 / 0.91 / 0.79 / 0.78 cm (the first three dates' sides do show a
lean); the test field (no view sectors) 0.95 -> 0.37 cm.
Ground at the plant (z_ground): the soil level at
the centre plus the median offset of the soil in a ring round the plant
(`soil_ring_gap_m`, `soil_ring_width_m`; not the DEM, which lies under the
band). Height = `top_quantile` of z minus that ground; cone: geometry.fit_cone.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.ndimage as ndi
from numpy.typing import NDArray
from scipy.cluster.vq import kmeans2
from scipy.optimize import least_squares
from scipy.spatial import cKDTree
from sklearn.cluster import DBSCAN

from stages.gpc.build import N_SECTORS
from stages.plants.config import PlantsConfig
from stages.plants.geometry import Cone, fit_cone, row_axes, row_order, trimmed_enclosing_circle


class GpcLike(Protocol):
    """What plant detection needs of a G-PC; stages.gpc.Gpc has it (a stage imports no other stage)."""

    @property
    def points(self) -> NDArray[np.float64]: ...  # (N, 3) field ENU

    @property
    def is_ground(self) -> NDArray[np.bool_]: ...  # (N,)

    def ground_height_at(self, xy: NDArray[np.float64]) -> NDArray[np.float64]: ...  # (M, 2) -> (M,)

    # and optionally `sides` (N,) uint16: the view sectors each point was seen from (stages.gpc.view_sectors)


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


def _footprint(xy: NDArray[np.float64], config: PlantsConfig
               ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64]]:
    """One group's footprint raster: origin (2,), each point's cell (M, 2) col, row, the closed, filled footprint
    (rows, cols) and its distance transform (the inscribed radius at each cell, m)."""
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
    return origin, ij, occ, ndi.distance_transform_edt(occ) * cell


def _footprint_peaks(
    xy: NDArray[np.float64], config: PlantsConfig, height: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Plant seeds of one group's points xy (M, 2): centres (k, 2) and inscribed radii (k,) of its footprint's
    merged distance-transform peaks, and of its canopy's height maxima (height (M,): each point's over the soil;
    None: none) that stand apart from them (_height_peaks)."""
    cell = config.footprint_cell_m
    origin, ij, occ, edt = _footprint(xy, config)
    size = max(3, int(config.min_plant_spacing_m / cell) | 1)
    peak = (edt == ndi.maximum_filter(edt, size=size)) & (edt >= config.min_plant_radius_m)
    rr, cc = np.nonzero(peak)
    order = np.argsort(-edt[rr, cc], kind="stable")
    kept: list[tuple[int, int]] = []
    for r, c in zip(rr[order], cc[order]):
        if all(not _same_plant(edt, (int(r), int(c)), k, config) for k in kept):
            kept.append((int(r), int(c)))
    if kept and height is not None and config.height_seed_spacing_m > 0:
        kept += _height_peaks(ij, height, occ, edt, kept, config)
    if not kept:
        return np.zeros((0, 2)), np.zeros(0)
    rc = np.array(kept, dtype=np.int64)  # (k, 2) row, col
    return origin + (rc[:, ::-1] + 0.5) * cell, edt[rc[:, 0], rc[:, 1]]


def _height_peaks(ij: NDArray[np.int64], height: NDArray[np.float64], occ: NDArray[np.bool_],
                  edt: NDArray[np.float64], kept: list[tuple[int, int]], config: PlantsConfig
                  ) -> list[tuple[int, int]]:
    """Cells (row, col) of the canopy's height maxima at least height_seed_spacing_m from every seed: a plant's top
    stands over its stem, and a plant between two larger ones that it overlaps has no inscribed-radius peak of its
    own (the footprint only widens toward the larger neighbour; 2018-07-08: R 22, 28 and 35 cm in a row, the last
    two overlapping by 20 cm). The canopy is each cell's highest point, spread over footprint_closing_m (the
    gaps between sparse points) and smoothed by a Gaussian of height_seed_sigma_m (the leaves' own relief); a
    maximum counts within height_seed_spacing_m and where the footprint holds a disc of min_plant_radius_m. A
    false top inside one plant splits it in two parts whose circles hold each other's centres: _merge_nested joins
    them."""
    cell = config.footprint_cell_m
    top = np.zeros(occ.shape)
    np.maximum.at(top, (ij[:, 1], ij[:, 0]), np.maximum(height, 0.0))
    rad = max(1, int(round(config.footprint_closing_m / cell)))
    yy, xx = np.mgrid[-rad : rad + 1, -rad : rad + 1]
    top = ndi.gaussian_filter(ndi.grey_dilation(top, footprint=(xx**2 + yy**2) <= rad * rad),
                              config.height_seed_sigma_m / cell)
    size = max(3, int(config.height_seed_spacing_m / cell) | 1)
    peak = (top == ndi.maximum_filter(top, size=size)) & occ & (edt >= config.min_plant_radius_m)
    rr, cc = np.nonzero(peak)
    seeds = np.array(kept, dtype=np.float64)
    out: list[tuple[int, int]] = []
    for i in np.argsort(-top[rr, cc], kind="stable"):
        here = np.array([rr[i], cc[i]], dtype=np.float64)
        if float(np.min(np.linalg.norm(seeds - here, axis=1))) * cell >= config.height_seed_spacing_m:
            out.append((int(rr[i]), int(cc[i])))
            seeds = np.vstack([seeds, here])
    return out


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
    if method in ("centroid", "top"):
        r = float(np.linalg.norm(xy - c, axis=1).max())
    return c, r


def upper_part(xyz: NDArray[np.float64], quantile: float) -> NDArray[np.bool_]:
    """(M,) which of one plant's points (M, 3) are at or above the `quantile` of their heights."""
    return xyz[:, 2] >= np.quantile(xyz[:, 2], quantile)


def upper_centre(xyz: NDArray[np.float64], quantile: float) -> NDArray[np.float64]:
    """Centre (2,) of one plant's points (M, 3): the mean xy of its upper part (upper_part). A plant's upper part
    stands over its stem; its outer leaves spread and droop with random reach (centre_method 'upper')."""
    return xyz[upper_part(xyz, quantile), :2].mean(axis=0)


def no_lean() -> dict[str, Any]:
    """view_lean's report where nothing was measured."""
    return {"lean_cm": None, "applied": False, "n_two_sided": 0, "n_one_sided": 0}


def side_masks(n: NDArray[np.float64], n_sectors: int = N_SECTORS) -> tuple[int, int]:
    """Bit masks of the view azimuth sectors (stages.gpc.view_sectors) lying wholly on the +n and on the -n side of
    the line along the row: a sector the row's axis cuts holds views from both sides and counts for neither."""
    width = 2.0 * np.pi / n_sectors
    centre = (np.arange(n_sectors) + 0.5) * width
    c = np.cos(centre) * n[0] + np.sin(centre) * n[1]  # cos of the sector centre's angle to n
    edge = np.sin(width / 2)
    bits = np.left_shift(1, np.arange(n_sectors))
    return int(bits[c >= edge - 1e-9].sum()), int(bits[c <= -edge + 1e-9].sum())


def view_lean(pts: list[NDArray[np.float64]], sides: list[NDArray[np.uint16]], centres: NDArray[np.float64],
              config: PlantsConfig) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """Centres (P, 2) of the plants (points pts[i] (M_i, 3), their G-PC view sectors sides[i] (M_i,)) with the
    lean across the row towards the side they were seen from taken out, and a report.

    A plant's far side is partly hidden behind its near side, so the upper part seen from one lane leans towards
    it (2018-07-08: the outer rows, each seen from one lane, 0.8 and 1.4 cm). Among the upper points (those
    `upper_centre` averages), those seen from the +across side are the voxels with a view sector wholly on that
    side, whatever else saw them: what a lane on that side alone would have seen. A plant with at least
    `lean_min_two_sided` of its upper points seen from each side gets the middle of its two one-sided centres,
    and half their gap is its lean; a plant seen from one side only is moved back by the median lean of the
    two-sided ones. Only the across component changes: along the row the platform passes the plant and sees it
    from both ends.

    Occlusion leans a centre towards its viewer; a median lean of 0 or less means the sides show none, and
    nothing is moved. The demo rig's 3-D lidar alone (lowest beam -15 deg, 1.45 m up) sees the plants only from
    4 m or more, mostly along the row: its two sides measure -0.1 cm, and correcting by them made the centres
    worse (2018-06-15 1.16 -> 1.25 cm)."""
    report = no_lean()
    if not len(centres):
        return centres, report
    _, n = row_axes(centres)
    plus_bits, minus_bits = side_masks(n)
    found, leans = [], []
    for p, bits in zip(pts, sides):
        up = upper_part(p, config.upper_quantile)
        q, b = p[up, :2], np.asarray(bits)[up]
        plus, minus = (b & plus_bits) != 0, (b & minus_bits) != 0
        two = min(plus.mean(), minus.mean()) >= config.lean_min_two_sided
        c_plus = q[plus].mean(axis=0) if plus.any() else q.mean(axis=0)
        c_minus = q[minus].mean(axis=0) if minus.any() else q.mean(axis=0)
        found.append((bool(two), c_plus, c_minus, bool(plus.sum() >= minus.sum())))
        if two:
            leans.append(float((c_plus - c_minus) @ n) / 2.0)
    report["n_two_sided"] = len(leans)
    report["n_one_sided"] = len(found) - len(leans)
    if len(leans) < config.lean_min_plants:
        return centres, report
    lean = float(np.median(leans))
    report["lean_cm"] = 100.0 * lean
    if lean <= 0.0:  # no lean towards the viewer: the sides show no occlusion to correct (see the docstring)
        return centres, report
    report["applied"] = True
    out = centres.copy()
    for i, (two, c_plus, c_minus, from_plus) in enumerate(found):
        target = (c_plus + c_minus) / 2.0 if two else (c_plus - lean * n if from_plus else c_minus + lean * n)
        out[i] = centres[i] + float((target - centres[i]) @ n) * n
    return out, report


def revolution_axis(xyz: NDArray[np.float64], start: NDArray[np.float64], quantile: float) -> NDArray[np.float64]:
    """Axis (2,) of one plant's points (M, 3): the vertical line about which its points at or above the `quantile`
    of their heights best fit a surface of revolution z = a + b r + c r^2 (r: the distance from the axis), started
    at `start` (2,). A surface of revolution fits the same axis from whichever side it was seen, so the axis does
    not lean towards the viewer; the profile is solved linearly for each trial axis (variable projection), and
    the soft-L1 loss (1 cm) keeps stray leaves from pulling it."""
    q = xyz[upper_part(xyz, quantile)] if len(xyz) else xyz
    if len(q) < 4:  # three unknowns of the profile and two of the axis: too few points to fix them
        return np.asarray(start, dtype=np.float64)

    def residual(c: NDArray[np.float64]) -> NDArray[np.float64]:
        r = np.hypot(q[:, 0] - c[0], q[:, 1] - c[1])
        a = np.c_[r * r, r, np.ones_like(r)]
        coef, *_ = np.linalg.lstsq(a, q[:, 2], rcond=None)
        return q[:, 2] - a @ coef

    fit = least_squares(residual, np.asarray(start, dtype=np.float64), loss="soft_l1", f_scale=0.01, x_scale=0.01)
    return np.asarray(fit.x, dtype=np.float64) if fit.success else np.asarray(start, dtype=np.float64)


def axis_lean(pts: list[NDArray[np.float64]], centres: NDArray[np.float64], config: PlantsConfig
              ) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """Centres (P, 2) of the plants (points pts[i] (M_i, 3), upper centres `centres` (P, 2)) with the lean towards
    their viewer measured from their shape, for a map whose view sectors show none (view_lean), and a report.

    The demo rig's 3-D lidar alone sees the plants only from 4 m or more: its view sectors measure no lean, yet
    each row's upper centres lean 0.3-1.4 cm towards the lanes it was seen from (2018-06-15, 07-08). Each plant's
    revolution_axis does not lean; the median over a row of the upper centre's offset from it across the row is
    that row's lean, taken out of its upper centres, and the centre is then the `axis_weight` blend of the axis
    and that upper centre: two estimates of the stem whose errors (the upper part's random leaves, the profile
    fit) are partly independent. On a young plant of a few hundred points the axis is poorly fixed (2018-05-04
    fused: 0.48 -> 0.93 cm had it been used), so this runs only where the sides show no lean."""
    report: dict[str, Any] = {"row_lean_cm": []}
    if len(centres) < config.lean_min_plants:
        return centres, report
    _, n = row_axes(centres)
    axes = np.array([revolution_axis(p, c, config.axis_quantile) for p, c in zip(pts, centres)])
    offset = (centres - axes) @ n
    _, rows = row_order(centres, config.row_gap_m)
    out = centres.copy()
    for r in np.unique(rows):
        sel = rows == r
        lean = float(np.median(offset[sel])) if sel.sum() >= config.min_row_plants else 0.0
        report["row_lean_cm"].append(round(100.0 * lean, 3))
        out[sel] = centres[sel] - lean * n
    w = config.axis_weight
    return (1.0 - w) * out + w * axes, report


def seen_from_both_sides(centres: NDArray[np.float64], path_xy: NDArray[np.float64] | None, reach_m: float,
                         max_resultant: float) -> NDArray[np.bool_]:
    """(P,) whether the surveyed path (K, 2) passes on both sides of each centre (P, 2): the unit vectors from the
    centre to the path points within reach_m average to at most max_resultant (False without a path)."""
    out = np.zeros(len(centres), bool)
    if path_xy is None or not len(path_xy) or not len(centres):
        return out
    for i, near in enumerate(cKDTree(path_xy).query_ball_point(centres, reach_m)):
        v = path_xy[np.asarray(near, dtype=np.int64)] - centres[i]
        n = np.linalg.norm(v, axis=1)
        v = v[n > 1e-6] / n[n > 1e-6, None]
        out[i] = len(v) >= 2 and float(np.linalg.norm(v.mean(axis=0))) <= max_resultant
    return out


def evenly_seen(found: list[tuple[NDArray[np.float64], float, NDArray[np.float64]]], row_gap_m: float,
                max_imbalance: float, min_row_plants: int) -> NDArray[np.bool_]:
    """(P,) whether each plant (circle centre, R, points) stands in a row sampled evenly on both sides: the median,
    over the row's plants, of the fraction of a plant's points on the +across side of its circle centre lies within
    max_imbalance of one half (rows of fewer than min_row_plants plants: False). One plant's halves differ by its
    shape; a whole row's median only by how the row was seen."""
    out = np.zeros(len(found), bool)
    if len(found) < min_row_plants:
        return out
    centres = np.array([c for c, _, _ in found])
    _, v = row_axes(centres)
    frac = np.array([float(np.mean((pts[:, :2] - c) @ v > 0)) for c, _, pts in found])
    _, rows = row_order(centres, row_gap_m)
    for r in np.unique(rows):
        sel = rows == r
        if sel.sum() >= min_row_plants and abs(float(np.median(frac[sel])) - 0.5) <= max_imbalance:
            out[sel] = True
    return out


def _split_group(xyz: NDArray[np.float64], config: PlantsConfig, height: NDArray[np.float64] | None = None
                 ) -> list[NDArray[np.int64]]:
    """Indices into xyz (M, 3) of each plant of one DBSCAN group (height (M,): each point's over the soil)."""
    xy = xyz[:, :2]
    seeds, seed_r = _footprint_peaks(xy, config, height)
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


def _merge_nested(found: list[tuple[NDArray[np.float64], float, NDArray[np.float64]]], config: PlantsConfig
                  ) -> tuple[list[tuple[NDArray[np.float64], float, NDArray[np.float64]]], int]:
    """Plants (centre, R, points) whose circles hold each other's centre, merged (closest pair first), and how many
    merges: touching plants meet at their outlines, so neither centre lies inside the other's circle; a lobe of one
    plant that a noisy footprint or a DBSCAN gap split off does (demo date: a 5 cm plant as two, 4 cm apart).

    Plants closer than `merge_spacing_fraction` of the median distance from a plant to its nearest neighbour (at
    least MIN_SPACING_PLANTS plants) are merged too: the plants of a row stand at about one spacing, and a lobe cut
    off a large plant lies at a fraction of it even when its centre falls just outside the rest's circle (demo
    2018-06-15: a 22 cm plant as 17 cm + 6 cm, 17.8 cm apart, at a 45 cm spacing).

    A plant whose circle overlaps a neighbour's R times more than `merge_lobe_radius_fraction` its own joins it as
    well: a lobe seen apart from a large plant whose R came out short, its centre outside that circle and beyond
    the spacing rule's reach (2018-07-08, the 3-D lidar alone). Plants of a row touch at about their own size."""
    found = list(found)
    close = 0.0
    if config.merge_spacing_fraction > 0 and len(found) >= MIN_SPACING_PLANTS:
        c0 = np.array([f[0] for f in found])
        close = config.merge_spacing_fraction * float(np.median(cKDTree(c0).query(c0, k=2)[0][:, 1]))
    n = 0
    while len(found) > 1:
        c = np.array([f[0] for f in found])
        r = np.array([f[1] for f in found])
        pairs = cKDTree(c).query_pairs(max(float(r.max()), close), output_type="ndarray")  # within reach of another
        if not len(pairs):
            break
        d = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
        nested = (d < np.maximum(r[pairs[:, 0]], r[pairs[:, 1]])) | (d < close)
        if not nested.any():
            break
        i, j = (int(v) for v in sorted(pairs[int(np.argmin(np.where(nested, d, np.inf)))]))
        pts = np.concatenate([found[i][2], found[j][2]])
        centre, radius = _measure(pts[:, :2], pts[:, 2], config.centre_method, config.trim_points, config.trim_m)
        found[i] = (centre, radius, pts)
        del found[j]
        n += 1
    return _with_lobes(found, n, config)


def _with_lobes(found: list[tuple[NDArray[np.float64], float, NDArray[np.float64]]], n: int, config: PlantsConfig
                ) -> tuple[list[tuple[NDArray[np.float64], float, NDArray[np.float64]]], int]:
    """The plants with each lobe (under merge_lobe_radius_fraction of a touching neighbour's R: their circles overlap,
    or their points come within merge_lobe_contact_m) joined to its nearest such neighbour, in one pass: a plant that
    takes a lobe is measured again, but is not judged a lobe of another (a merged plant's R must not make its
    neighbours lobes in turn); n plus the lobes joined."""
    frac = config.merge_lobe_radius_fraction
    if frac <= 0 or len(found) < 2:
        return found, n
    c = np.array([f[0] for f in found])
    r = np.array([f[1] for f in found])
    dist, idx = cKDTree(c).query(c, k=min(len(found), 8))
    host = np.full(len(found), -1)
    is_host = np.zeros(len(found), bool)
    contact = config.merge_lobe_contact_m
    trees: dict[int, cKDTree] = {}  # a neighbour's points, built once however many lobes it is tested against

    def touching(i: int, j: int, d: float) -> bool:  # circles overlapping, or points within `contact`
        if d < r[i] + r[j]:
            return True
        if contact <= 0 or d >= r[i] + r[j] + contact:
            return False
        tree = trees.setdefault(i, cKDTree(found[i][2][:, :2]))
        return float(tree.query(found[j][2][:, :2], distance_upper_bound=contact)[0].min()) <= contact

    for j in np.argsort(r):  # the smallest first
        for d, i in zip(dist[j, 1:], idx[j, 1:]):
            if host[i] < 0 and r[j] < frac * r[i] and not is_host[j] and touching(int(i), int(j), float(d)):
                host[j], is_host[i] = i, True
                break
    if not (host >= 0).any():
        return found, n
    out = []
    for i, (ci, ri, pi) in enumerate(found):
        if host[i] >= 0:
            continue
        lobes = np.flatnonzero(host == i)
        if len(lobes):
            pi = np.concatenate([pi, *(found[j][2] for j in lobes)])
            ci, ri = _measure(pi[:, :2], pi[:, 2], config.centre_method, config.trim_points, config.trim_m)
        out.append((ci, ri, pi))
    return out, n + int((host >= 0).sum())


def _outside_neighbours(
    xy: NDArray[np.float64], i: int, centres: NDArray[np.float64], radii: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Mask (M,) of plant i's points xy (M, 2) outside the enclosing circle of every overlapping neighbour."""
    gap = np.linalg.norm(centres - centres[i], axis=1)
    mask = np.ones(len(xy), dtype=bool)
    for j in np.flatnonzero((gap < radii + radii[i]) & (np.arange(len(centres)) != i)):
        mask &= np.linalg.norm(xy - centres[j], axis=1) > radii[j]
    return mask


MIN_SOIL_POINTS = 20  # a soil cell's quantiles need this many points
MIN_SPACING_PLANTS = 5  # the spacing rule of _merge_nested needs this many plants to take a median
SLOPE_STEP_M = 0.1  # ground slope at a plant: central differences of the ground model this far apart


@dataclass(frozen=True)
class SoilModel:
    """The soil surface over the G-PC's ground model: a median per `cell_m` cell, and the band's noise sigma."""

    origin: NDArray[np.float64]  # (2,) xy of cell (0, 0)
    cell_m: float
    level: NDArray[np.float64]  # (rows, cols) soil height over the ground model; the overall median where empty
    sigma: NDArray[np.float64]  # (rows, cols) noise sigma of the soil band; the overall median where empty

    def _cells(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        ij = np.floor((np.asarray(xy, np.float64).reshape(-1, 2) - self.origin) / self.cell_m).astype(np.int64)
        return np.clip(ij[:, 1], 0, self.level.shape[0] - 1), np.clip(ij[:, 0], 0, self.level.shape[1] - 1)

    def at(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Soil height over the ground model at points (M, 2) -> (M,) (nearest cell, clamped to the raster)."""
        return self.level[self._cells(xy)]

    def sigma_at(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Noise sigma of the soil band at points (M, 2) -> (M,)."""
        return self.sigma[self._cells(xy)]


def _cell_stats(
    flat: NDArray[np.int64], hag: NDArray[np.float64], n_cells: int
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Per cell (n_cells,): point count, median of hag and its lower-half sigma (median minus the 15.87 %
    quantile: one sigma of a symmetric band, untouched by what stands above the soil)."""
    order = np.lexsort((hag, flat))
    counts = np.bincount(flat, minlength=n_cells)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    has = counts > 0

    def at(q: float) -> NDArray[np.float64]:
        if len(hag) == 0:
            return np.zeros(n_cells)
        return hag[order[np.where(has, start + np.floor((counts - 1) * q).astype(np.int64), 0)]]

    upper = hag[order[np.where(has, start + counts // 2, 0)]] if len(hag) else np.zeros(n_cells)
    median = (at(0.5) + upper) / 2
    return counts, median, np.maximum(median - at(0.15866), 0.0)


def soil_model(xy: NDArray[np.float64], hag: NDArray[np.float64], cell_m: float, cap_sigmas: float) -> SoilModel:
    """Soil model of points xy (N, 2) at heights hag (N,) over the ground model.

    A ground model that is a lower envelope (SMRF's DEM) lies under a noisy soil surface, and the soil
    points above it (range noise; the layers a voxel grid makes of a thick surface) are not all labelled
    ground. Per `cell_m` cell, the soil level is the median height over the ground model of the points
    (ground or not) and sigma the band's lower-half spread (_cell_stats), which plants, standing on the
    soil, do not reach. Two passes: the second leaves out the points higher than the first pass's level
    plus `cap_sigmas` sigma, taken as the median over the cell's 3 x 3 neighbourhood (the surrounding
    soil's), so that a plant covering most of a cell does not lift its level. Sigma is the largest of each
    cell's 3 x 3 neighbourhood: where the noise changes (the edge of the area the noisier sensors cover) a
    cell straddling it takes the noisier side.
    Cells with fewer than MIN_SOIL_POINTS points take the typical values.
    """
    if len(xy) == 0:
        return SoilModel(np.zeros(2), cell_m, np.zeros((1, 1)), np.zeros((1, 1)))
    origin = xy.min(axis=0)
    ij = np.floor((xy - origin) / cell_m).astype(np.int64)
    shape = (int(ij[:, 1].max()) + 1, int(ij[:, 0].max()) + 1)
    flat = ij[:, 1] * shape[1] + ij[:, 0]
    n_cells = shape[0] * shape[1]
    counts, median, spread = _cell_stats(flat, hag, n_cells)
    ok = counts >= MIN_SOIL_POINTS
    if ok.any():
        cap = np.where(ok, median + cap_sigmas * spread, np.inf).reshape(shape)
        cap = ndi.median_filter(cap, size=3, mode="nearest").ravel()  # the surrounding soil's, not a plant's
        low = hag <= cap[flat]
        counts, median, spread = _cell_stats(flat[low], hag[low], n_cells)
        ok = counts >= MIN_SOIL_POINTS
    level_all = float(np.median(median[ok])) if ok.any() else float(np.median(hag))
    sigma_all = float(np.median(spread[ok])) if ok.any() else 0.0
    level = np.where(ok, median, level_all).reshape(shape)
    sigma = ndi.maximum_filter(np.where(ok, spread, sigma_all).reshape(shape), size=3, mode="nearest")
    return SoilModel(origin, cell_m, level, sigma)


def _ring_offset(
    xy: NDArray[np.float64], rel: NDArray[np.float64], c: NDArray[np.float64], r: float,
    others: NDArray[np.float64], other_r: NDArray[np.float64], config: PlantsConfig,
) -> float:
    """The soil round one plant over the coarse soil level: the median of `rel` (heights over the soil level)
    of the points xy in the ring [r + soil_ring_gap_m, + soil_ring_width_m] and outside every other plant
    (0 when the ring holds fewer than 10 points: the coarse level stands)."""
    inner = r + config.soil_ring_gap_m
    d = np.linalg.norm(xy - c, axis=1)
    keep = (d >= inner) & (d <= inner + config.soil_ring_width_m)
    for o, ro in zip(others, other_r):
        keep &= np.linalg.norm(xy - o, axis=1) > ro + config.soil_ring_gap_m
    return float(np.median(rel[keep])) if keep.sum() >= 10 else 0.0


def _grown(
    found: list[tuple[NDArray[np.float64], float, NDArray[np.float64]]],
    weak: NDArray[np.float64],
    centres: NDArray[np.float64],
    radii: NDArray[np.float64],
    config: PlantsConfig,
) -> list[tuple[NDArray[np.float64], float, NDArray[np.float64]]]:
    """Each plant grown by the weaker points (M, 3) chained to it (steps of cluster_eps_m) within grow_max_m
    of its circle and in its power-diagram cell of the plants' circles; centre and radius measured again.
    The detection threshold keeps only a plant's upper part where the soil band is thick: its lower leaves
    lie between the two thresholds."""
    if len(weak) == 0:
        return found
    tree = cKDTree(weak[:, :2])
    out = []
    for i, (c, r, p) in enumerate(found):
        idx = np.asarray(tree.query_ball_point(c, r + config.grow_max_m), dtype=np.int64)
        if len(idx):
            near = np.flatnonzero(np.linalg.norm(centres - c, axis=1) < radii + r + config.grow_max_m)
            own = near[_power_labels(weak[idx, :2], centres[near], radii[near])] == i
            idx = idx[own]
        taken = np.zeros(len(idx), dtype=bool)
        if len(idx):
            sub = cKDTree(weak[idx, :2])
            frontier = p[:, :2]
            while len(frontier):
                near = sub.query_ball_point(frontier, config.cluster_eps_m)
                hit = np.unique(np.concatenate([np.asarray(h, dtype=np.int64) for h in near] + [np.zeros(0, np.int64)]))
                hit = hit[~taken[hit]]
                taken[hit] = True
                frontier = weak[idx[hit], :2]
        pts = np.concatenate([p, weak[idx[taken]]]) if taken.any() else p
        pts = np.unique(pts, axis=0)
        c2, r2 = _measure(pts[:, :2], pts[:, 2], config.centre_method, config.trim_points, config.trim_m)
        out.append((c2, r2, pts))
    return out


def _ground_slope(gpc: GpcLike, xy: NDArray[np.float64], step: float) -> NDArray[np.float64]:
    """Ground-model slope (rise over run) at xy (M, 2) by central differences `step` apart (M,)."""
    if len(xy) == 0:
        return np.zeros(0)
    dx, dy = np.array([step, 0.0]), np.array([0.0, step])
    gx = gpc.ground_height_at(xy + dx) - gpc.ground_height_at(xy - dx)
    gy = gpc.ground_height_at(xy + dy) - gpc.ground_height_at(xy - dy)
    return np.hypot(gx, gy) / (2 * step)


def _in_rows(kept: list, config: PlantsConfig) -> tuple[list, int]:
    """The plants (entries whose first item is the centre (2,)) that stand in a crop row, and how many did not: where
    the map holds at least two rows of `min_row_plants` plants, a row of fewer (geometry.row_order: a gap of more
    than row_gap_m across) is not a crop row (2018-06-15: the soil band's top, 10 cm from the driven path at a
    lane's end, 1 m from either row, R 5 cm and 7 cm tall, the map's only false plant). Fewer full rows: no rule."""
    if config.min_row_plants <= 1 or len(kept) < 2 * config.min_row_plants:
        return kept, 0
    _, rows = row_order(np.array([k[0] for k in kept]).reshape(-1, 2), config.row_gap_m)
    size = np.bincount(rows)
    if int((size >= config.min_row_plants).sum()) < 2:
        return kept, 0
    ok = size[rows] >= config.min_row_plants
    return [k for k, keep in zip(kept, ok) if keep], int((~ok).sum())


def detect_plants(gpc: GpcLike, config: PlantsConfig, report: dict[str, Any] | None = None,
                  path_xy: NDArray[np.float64] | None = None, voxel_m: float = 0.0) -> list[Plant]:
    """Plants of a G-PC, in row order with ids p0001...; fills `report` (counts, timings) when given.

    path_xy (K, 2): where the platform drove (field ENU); plants farther than `max_path_distance_m` from it are
    dropped (None: no such rule). voxel_m: the voxel the G-PC was down-sampled with (0: none); each R is grown
    by `radius_voxel_fraction` of it."""
    t0 = time.perf_counter()
    all_pts = gpc.points
    hag = all_pts[:, 2] - gpc.ground_height_at(all_pts[:, :2]) if len(all_pts) else np.zeros(0)
    soil = soil_model(all_pts[:, :2], hag, config.soil_cell_m, config.noise_sigmas)
    rel = hag - soil.at(all_pts[:, :2]) if len(all_pts) else hag  # height over the soil level (N,)
    threshold = np.maximum(config.min_height_m, config.noise_sigmas * soil.sigma_at(all_pts[:, :2]))  # (N,)
    candidate = ~gpc.is_ground & (rel >= threshold)
    pts, pts_rel = all_pts[candidate], rel[candidate]
    groups = np.zeros(0, np.int64)
    if len(pts):
        groups = DBSCAN(eps=config.cluster_eps_m, min_samples=config.cluster_min_samples).fit(pts[:, :2]).labels_
    found: list[tuple[NDArray[np.float64], float, NDArray[np.float64]]] = []
    n_groups = n_split = 0
    for g in np.unique(groups[groups >= 0]):
        in_group = groups == g
        member = pts[in_group]
        if len(member) < config.min_plant_points:
            continue
        n_groups += 1
        parts = _split_group(member, config, pts_rel[in_group])
        n_split += len(parts) > 1
        for idx in parts:
            if len(idx) >= config.min_plant_points:
                method = config.centre_method
                c, r = _measure(member[idx, :2], member[idx, 2], method, config.trim_points, config.trim_m)
                found.append((c, r, member[idx]))
    centres = np.array([c for c, _, _ in found]).reshape(-1, 2)
    radii = np.array([r for _, r, _ in found])
    if found and config.grow_sigmas < config.noise_sigmas and config.grow_max_m > 0:
        weak_threshold = np.maximum(config.min_height_m, config.grow_sigmas * soil.sigma_at(all_pts[:, :2]))
        weak = all_pts[~gpc.is_ground & (rel >= weak_threshold)]
        found = _grown(found, weak, centres, radii, config)
        centres = np.array([c for c, _, _ in found]).reshape(-1, 2)
        radii = np.array([r for _, r, _ in found])
    found, n_merged = _merge_nested(found, config)
    centres = np.array([c for c, _, _ in found]).reshape(-1, 2)
    radii = np.array([r for _, r, _ in found])
    z_base = gpc.ground_height_at(centres) + soil.at(centres) if len(found) else np.zeros(0)
    tree = cKDTree(all_pts[:, :2]) if len(found) else None
    reach = config.soil_ring_gap_m + config.soil_ring_width_m
    kept: list[tuple[NDArray[np.float64], float, float, float, NDArray[np.float64], NDArray[np.float64]]] = []
    n_slender = n_low = n_steep = n_far = n_centroid = 0
    path_tree = cKDTree(path_xy) if path_xy is not None and len(path_xy) else None
    thr_at = np.maximum(config.min_height_m, config.noise_sigmas * soil.sigma_at(centres))  # (P,)
    both = (seen_from_both_sides(centres, path_xy, config.balanced_reach_m, config.balanced_max_resultant)
            & evenly_seen(found, config.row_gap_m, config.balanced_max_imbalance, config.balanced_min_row_plants)
            if config.centre_method == "balanced" else np.zeros(len(found), bool))
    slope = _ground_slope(gpc, centres, SLOPE_STEP_M)
    for i, (c, r, p) in enumerate(found):
        assert tree is not None
        near = np.asarray(tree.query_ball_point(c, r + reach), dtype=np.int64)
        others = (np.arange(len(found)) != i) & (np.linalg.norm(centres - c, axis=1) < r + radii + reach)
        ring = (_ring_offset(all_pts[near, :2], rel[near], c, r, centres[others], radii[others], config)
                if len(near) else 0.0)
        zg = float(z_base[i]) + ring
        d = np.linalg.norm(p[:, :2] - c, axis=1)
        radius = float(np.quantile(d, config.radius_quantile)) if config.radius_quantile < 1 else r
        core = d <= config.height_core_fraction * radius  # a touching neighbour's taller edge is not this top
        height = float(np.quantile(p[core, 2] if core.sum() >= 3 else p[:, 2], config.top_quantile) - zg)
        slender = height >= config.slender_min_height_m and height > config.max_height_to_radius * radius
        if height > config.max_height_m or slender:  # posts, walls
            n_slender += 1
            continue
        if height < thr_at[i] or radius < config.min_radius_m:  # no top out of the soil band round it; a speck
            n_low += 1
            continue
        if slope[i] > config.max_ground_slope:  # a bank (the ditch's): the ground model is not the soil there
            n_steep += 1
            continue
        radius += config.radius_voxel_fraction * voxel_m  # the outline, not the outermost voxel centroids
        axis = c  # the enveloping cylinder's: R and the cone are measured about it
        if both[i]:  # its row seen evenly from both sides: the centroid, which an irregular outline does not move
            c = p[:, :2].mean(axis=0)
        elif config.centre_method == "upper":  # the part standing over the stem
            c = upper_centre(p, config.upper_quantile)
        if path_tree is not None and path_tree.query(c)[0] > config.max_path_distance_m:
            n_far += 1  # at the edge of the lidars' reach: seen only at grazing incidence, from afar
            continue
        n_centroid += int(both[i])
        kept.append((c, radius, height, zg, p, axis))
    kept, n_off_row = _in_rows(kept, config)
    lean_report = no_lean()
    gpc_sides = getattr(gpc, "sides", None)
    if config.centre_method == "upper" and config.lean_correction and kept:
        plant_pts, moved = [k[4] for k in kept], np.array([k[0] for k in kept])
        if gpc_sides is not None:
            off = np.flatnonzero(~gpc.is_ground)
            where = cKDTree(all_pts[off])  # each plant point is a G-PC point: its view sectors by exact lookup
            sides = [np.asarray(gpc_sides)[off[where.query(p)[1]]] for p in plant_pts]
            moved, lean_report = view_lean(plant_pts, sides, moved, config)
        if config.axis_fallback and not lean_report["applied"]:  # no lean in the sides, or none kept: the shape's
            moved, lean_report["axis"] = axis_lean(plant_pts, moved, config)
        kept = [(moved[i], *k[1:]) for i, k in enumerate(kept)]
    centres = np.array([k[0] for k in kept]).reshape(-1, 2)
    radii, axes = np.array([k[1] for k in kept]), np.array([k[5] for k in kept]).reshape(-1, 2)
    order, rows = row_order(centres, config.row_gap_m)
    plants: list[Plant] = []
    for rank, i in enumerate(order):
        c, radius, height, zg, p, axis = kept[i]
        d = np.linalg.norm(p[:, :2] - axis, axis=1)
        own = _outside_neighbours(p[:, :2], i, axes, radii)  # the overlap lens holds the neighbour's low edge
        cone = fit_cone(d[own], p[own, 2] - zg, radius, height)
        pid = f"p{rank + 1:04d}"
        plants.append(Plant(pid, float(c[0]), float(c[1]), zg, radius, height, len(p), cone, int(rows[i])))
    if report is not None:
        report.update(
            {
                "n_candidate_points": int(len(pts)),
                "soil_sigma_median_m": float(np.median(soil.sigma_at(all_pts[:, :2]))) if len(all_pts) else 0.0,
                "height_threshold_median_m": float(np.median(threshold)) if len(threshold) else config.min_height_m,
                "n_groups": n_groups,
                "n_groups_split": n_split,
                "n_parts_merged": n_merged,
                "n_slender_dropped": n_slender,
                "n_low_dropped": n_low,
                "n_steep_dropped": n_steep,
                "n_far_dropped": n_far,
                "n_off_row_dropped": n_off_row,
                "n_centroid_centres": n_centroid,
                "lean": lean_report,
                "n_plants": len(plants),
                "n_rows": int(rows.max()) + 1 if len(rows) else 0,
                "timings_s": {"detect": time.perf_counter() - t0},
            }
        )
    return plants
