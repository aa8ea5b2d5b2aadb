"""Ground split of the G-PC: the Simple Morphological Filter (SMRF).

Pingel, Clarke & McBride (2013), "An improved simple morphological filter for
the terrain classification of airborne LIDAR data", ISPRS J. 77:21-30, as PDAL
`filters.smrf` runs it:

1. minimum surface ZImin on a raster (lowest z per cell), empty cells inpainted;
2. low outliers: the same progressive filter on -ZImin with a 1-cell window and
   a 500 % slope;
3. progressive opening with a disk of radius 1..ceil(window / cell) cells: a
   cell whose opened surface drops by more than slope * radius * cell at a step
   is an object (OBJ);
4. provisional DEM = ZImin without OBJ / low cells, inpainted;
5. a point is ground when |z - DEM(x, y)| <= threshold + scale * slope(DEM) * cell
   (the paper's threshold + scale * slope, written for its 1 m cells: here the
   slope term is the height change across `scale` cells, so the same scale
   serves a 5 cm raster; with 1 m cells the two are identical).

Why SMRF: a single RANSAC plane cannot follow the ISPRS terrain (hills, steps,
embankments) nor raised beds with furrows; SMRF's slope-aware opening keeps
terrain that rises slower than `slope` and removes anything narrower than
twice the window, with one parameter set per sensor type (see config.py).

Implementation choices: the disk is the usual octagon (alternating 3x3 square
and cross, scipy.ndimage), so a radius-r opening costs 2r cheap passes; the
inpainting is the harmonic ("spring", D'Errico) fill solved exactly with a
sparse linear system (scipy.sparse), as the paper recommends over plain
Laplacian smoothing of a nearest fill, on the cells within reach of a point
(twice the largest opening radius; farther cells take the nearest solved
value: `_reach`); the DEM is sampled bilinearly. The
ground model returned is the paper's final DEM (mean of the ground points per
cell, inpainted), not the provisional minimum surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.ndimage as ndi
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.gpc.config import GpcConfig

_SQUARE = np.ones((3, 3), dtype=bool)
_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)


@dataclass(frozen=True, eq=False)
class GroundModel:
    """The provisional DEM of SMRF: ground height on a regular raster, bilinear in between."""

    origin_xy: NDArray[np.float64]  # (2,) ENU of the outer corner of cell (row 0, col 0)
    cell_m: float
    dem: NDArray[np.float64]  # (rows, cols) ground height of each cell centre; row = y, col = x
    slope: NDArray[np.float64]  # (rows, cols) |grad DEM|, rise over run

    def _rc(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """(2, M) fractional (row, col) of the points, cell centres at integers."""
        f = (np.asarray(xy, dtype=np.float64).reshape(-1, 2) - self.origin_xy) / self.cell_m - 0.5  # (M, 2) col,row
        return np.stack([f[:, 1], f[:, 0]])

    def height_at(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Ground height (M,) at xy (M, 2), bilinear in the DEM; outside the raster the edge value."""
        return ndi.map_coordinates(self.dem, self._rc(xy), order=1, mode="nearest")

    def slope_at(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """DEM slope (M,) (rise over run) at xy (M, 2), bilinear."""
        return ndi.map_coordinates(self.slope, self._rc(xy), order=1, mode="nearest")


def _octagon(z: NDArray[np.float64], radius: int, op: str) -> NDArray[np.float64]:
    """Grey erosion ("min") or dilation ("max") of a raster by an octagonal disk of `radius` cells."""
    square = ndi.minimum_filter if op == "min" else ndi.maximum_filter
    cross = ndi.grey_erosion if op == "min" else ndi.grey_dilation
    out = z
    for k in range(radius):
        out = square(out, size=3, mode="nearest") if k % 2 == 0 else cross(out, footprint=_CROSS, mode="nearest")
    return out


def _progressive_filter(z: NDArray[np.float64], cell: float, slope: float, max_radius: int) -> NDArray[np.bool_]:
    """SMRF step 3: OBJ mask (rows, cols) of cells the growing openings lower by more than slope * r * cell."""
    obj = np.zeros(z.shape, dtype=bool)
    last = z
    for r in range(1, max_radius + 1):
        opened = _octagon(_octagon(last, r, "min"), r, "max")
        obj |= (last - opened) > slope * r * cell
        last = opened
    return obj


@dataclass(frozen=True, eq=False)
class Band:
    """The cells the fills are solved on (`_reach`), and for every cell the (row, col) of the nearest one inside."""

    inside: NDArray[np.bool_]  # (rows, cols)
    nearest: tuple[NDArray[np.int64], NDArray[np.int64]]  # each (rows, cols)


def inpaint(z: NDArray[np.float64], known: NDArray[np.bool_], band: Band | None = None) -> NDArray[np.float64]:
    """Harmonic fill of the unknown cells of z (rows, cols): each equals the mean of its 4 neighbours.

    Solved exactly (scipy.sparse.linalg.spsolve) on the unknown cells with the
    known ones as Dirichlet values; raster edges are free (Neumann).

    band, optional: solve only the unknown cells inside it, with its border free
    (Neumann) as the raster's edges are; a cell outside takes the value of the
    nearest cell inside (split_ground passes the cells within reach of a
    point: `_reach`).
    """
    if known.all():
        return z.copy()
    if not known.any():
        raise InputError("ground split: no cell of the minimum surface is known; the cloud is empty")
    rows, cols = z.shape
    out = np.where(known, z, 0.0)
    in_band = np.ones(rows * cols, dtype=bool) if band is None else band.inside.ravel()
    unk = np.flatnonzero(~known.ravel() & in_band)
    index = np.full(rows * cols, -1, dtype=np.int64)
    index[unk] = np.arange(unk.size)
    r, c = np.divmod(unk, cols)
    diag = np.zeros(unk.size)
    rhs = np.zeros(unk.size)
    ii: list[NDArray[np.int64]] = []
    jj: list[NDArray[np.int64]] = []
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        rr, cc = r + dr, c + dc
        inside = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        inside[inside] = in_band[rr[inside] * cols + cc[inside]]
        diag[inside] += 1.0
        nb = rr[inside] * cols + cc[inside]
        nb_unknown = index[nb] >= 0
        src = np.flatnonzero(inside)
        ii.append(src[nb_unknown])
        jj.append(index[nb[nb_unknown]])
        np.add.at(rhs, src[~nb_unknown], out.ravel()[nb[~nb_unknown]])
    i_all, j_all = np.concatenate(ii), np.concatenate(jj)
    a = sp.csr_matrix((np.full(i_all.size, -1.0), (i_all, j_all)), shape=(unk.size, unk.size)) + sp.diags(diag)
    flat = out.ravel()
    if unk.size:
        flat[unk] = spla.spsolve(a.tocsc(), rhs)
    filled = flat.reshape(rows, cols)
    return filled if band is None else filled[band.nearest]


def _reach(empty: NDArray[np.bool_], cells: int) -> Band | None:
    """The cells within `cells` (Euclidean) of a cell holding points, or None when that is every cell.

    The fills are solved on these alone. A cell farther than twice the largest
    opening radius from every point cannot reach a point's label through the
    openings (an erosion then a dilation of radius r reach 2r), and a sparse
    survey's raster is mostly such cells: a 3-D lidar's rings leave 84 % of the
    5 cm cells empty. Solved on the whole raster, the four fills were 90 % of
    the ground split. On the band, the bench's 20 s survey splits in 10.8 s
    instead of 23.3 s, and 0.06 % of its labels change, at the coverage's edges.
    """
    if not empty.any():
        return None
    inside = ndi.distance_transform_edt(empty) <= cells
    if inside.all():
        return None
    _, nearest = ndi.distance_transform_edt(~inside, return_indices=True)
    return Band(inside, (nearest[0], nearest[1]))


def _minimum_surface(
    xy: NDArray[np.float64], z: NDArray[np.float64], cell: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Origin (2,), ZImin (rows, cols) with NaN where empty, and each point's flat cell index (N,)."""
    origin = np.floor(xy.min(axis=0) / cell) * cell - cell  # one empty cell of margin
    ij = np.floor((xy - origin) / cell).astype(np.int64)  # (N, 2) col, row
    cols, rows = ij.max(axis=0) + 2
    flat = ij[:, 1] * cols + ij[:, 0]
    zmin = np.full(rows * cols, np.inf)
    np.minimum.at(zmin, flat, z)
    zmin[~np.isfinite(zmin)] = np.nan
    return origin, zmin.reshape(rows, cols), flat


def _final_model(
    z: NDArray[np.float64], flat: NDArray[np.int64], is_ground: NDArray[np.bool_], shape: tuple[int, ...],
    origin: NDArray[np.float64], cell: float, band: Band | None,
) -> GroundModel:
    """SMRF's final DEM (ZIfin): the mean height of the ground points per cell, inpainted.

    The provisional DEM is a minimum surface, biased low by the noise (the
    lowest of ~20 points) and by the slope within a cell; plant heights are
    measured from this one instead.
    """
    n = int(np.prod(shape))
    count = np.bincount(flat[is_ground], minlength=n).astype(np.float64)
    total = np.bincount(flat[is_ground], weights=z[is_ground], minlength=n)
    known = count > 0
    mean = np.divide(total, count, out=np.zeros(n), where=known).reshape(shape)
    dem = inpaint(mean, known.reshape(shape), band)
    gy, gx = np.gradient(dem, cell)
    return GroundModel(origin_xy=origin, cell_m=cell, dem=dem, slope=np.hypot(gx, gy))


def split_ground(
    points: NDArray[np.float64], config: GpcConfig
) -> tuple[NDArray[np.bool_], GroundModel, dict[str, int]]:
    """SMRF ground classification of points (N, 3): (is_ground (N,), the final ground model, counts).

    Points should be centred near the origin (ENU, or UTM minus a float64 centre)
    so that cell indices and differences stay exact.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 3:
        raise InputError(f"ground split: expected an (N >= 3, 3) point array, got shape {pts.shape}")
    cell = float(config.ground_cell_m)
    origin, zmin, flat = _minimum_surface(pts[:, :2], pts[:, 2], cell)
    empty = np.isnan(zmin)
    max_radius = int(np.ceil(config.ground_window_m / cell))
    band = _reach(empty, 2 * max_radius)
    filled = inpaint(np.nan_to_num(zmin), ~empty, band)
    low = _progressive_filter(-filled, cell, config.ground_low_outlier_slope, 1) & ~empty
    base = inpaint(filled, ~(empty | low), band) if low.any() else filled
    obj = _progressive_filter(base, cell, config.ground_slope, max_radius)
    known = ~(obj | low | empty)
    dem = inpaint(np.nan_to_num(zmin), known, band)
    gy, gx = np.gradient(dem, cell)
    model = GroundModel(origin_xy=origin, cell_m=cell, dem=dem, slope=np.hypot(gx, gy))
    dz = pts[:, 2] - model.height_at(pts[:, :2])
    is_ground = np.abs(dz) <= config.ground_threshold_m + config.ground_scale * cell * model.slope_at(pts[:, :2])
    # A low-outlier cell's lowest point is a blunder below the terrain, never ground.
    is_ground &= ~(low.ravel()[flat] & (pts[:, 2] < dem.ravel()[flat] - config.ground_threshold_m))
    model = _final_model(pts[:, 2], flat, is_ground, dem.shape, origin, cell, band)
    counts = {
        "ground_cells": int(dem.size),
        "ground_object_cells": int(obj.sum()),
        "ground_low_outlier_cells": int(low.sum()),
        "ground_empty_cells": int(empty.sum()),
        "ground_points": int(is_ground.sum()),
        "nonground_points": int((~is_ground).sum()),
    }
    return is_ground, model, counts
