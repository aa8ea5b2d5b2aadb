"""Localisation accuracy on the mesh grid, as seed 000 §V.A reports it (Table IV, Eq. (1)).

Per query i: the estimated position (from localisation; NaN where it failed)
and the true position, each put in its cell by the MAP_FORMAT.md formula.

- localised: the estimate exists (finite). Eq. (1)'s "successful localization
  records" are these: a record that produced mesh coordinates.
- correct: localised and the estimated cell equals the true cell; this is
  Table IV's "localization success frequency" ("the ratio of the recordings of
  a correct localization"), `success_rate` = correct / all queries, so a failed
  localisation counts against it.
- rmse_cm, Eq. (1): sqrt(mean((h (x_i - x_i^g))^2 + (w (y_i - y_i^g))^2)) over
  the m localised records, (x, y) = the mesh (row, col) coordinates, h = w =
  the cell size (square cells), in cm. Over the correct records alone it would
  be 0 by definition, which cannot give Table IV's 19.5 cm at 84.7 % success;
  hence over the localised ones.
- max_error_cm: the largest Euclidean distance from the centre of the output
  (estimated) cell to the true location, over the localised records (the
  paper's definition). `max_cell_error_cm`, centre of the estimated cell to
  centre of the true cell, is also given: it is the figure that can be 0 as
  Table IV's 60 cm column is.
- orientation_accuracy: fraction of localised records with a direction whose
  direction equals the true one (8 directions, directions.py).
- tie_m: a true position within tie_m of a cell border is as near the cell
  across it as its own, so an estimate in that neighbour counts as correct (and
  as no cell error in Eq. (1)). The truth is known only so well: the evaluation
  carries it into the map frame to about 1 mm (stages.evaluate.config,
  `cell_tie_mm`), and 2018-05-15 S17 stands 0.2 mm from a border. `tied` marks
  the records within the band, whatever their estimate.

Figures without records are None, and `cell_metrics` leaves them out
(MAP_FORMAT.md metrics.json: missing figures are absent, never zero).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from stages.grid.grid import OccupancyGrid, cell_centres, cells_of, to_axes

CM_PER_M = 100.0


def rmse_eq1_cm(
    est_rc: NDArray[np.int64], true_rc: NDArray[np.int64], h_m: float, w_m: float | None = None
) -> float | None:
    """Eq. (1) RMSE in cm of mesh coordinates est_rc (m, 2) against true_rc (m, 2), rows x h, cols x w; None if m = 0."""
    e = np.asarray(est_rc, dtype=np.float64).reshape(-1, 2)
    g = np.asarray(true_rc, dtype=np.float64).reshape(-1, 2)
    if e.shape != g.shape:
        raise InputError(f"rmse_eq1_cm: shapes {e.shape} and {g.shape} differ")
    if len(e) == 0:
        return None
    w = h_m if w_m is None else w_m
    sq = (h_m * (e[:, 0] - g[:, 0])) ** 2 + (w * (e[:, 1] - g[:, 1])) ** 2  # (m,)
    return float(np.sqrt(np.mean(sq)) * CM_PER_M)


@dataclass(frozen=True, eq=False)
class CellErrors:
    """Per-query cells and the Table IV figures of one grid."""

    cell_size_m: float
    est_rc: NDArray[np.int64]  # (M, 2) estimated cells, (-1, -1) where not localised
    true_rc: NDArray[np.int64]  # (M, 2)
    localised: NDArray[np.bool_]  # (M,)
    correct: NDArray[np.bool_]  # (M,) localised and est cell == true cell
    centre_error_m: NDArray[np.float64]  # (M,) estimated cell centre -> true position; NaN if not localised
    direction_ok: NDArray[np.bool_] | None  # (M,) est direction == true direction, None without directions
    rmse_cm: float | None
    max_error_cm: float | None
    max_cell_error_cm: float | None
    tied: NDArray[np.bool_]  # (M,) true position within tie_m of a cell border

    @property
    def success_rate(self) -> float | None:
        return float(self.correct.mean()) if self.correct.size else None

    @property
    def orientation_accuracy(self) -> float | None:
        if self.direction_ok is None or not self.localised.any():
            return None
        return float(self.direction_ok[self.localised].mean())


def cell_errors(
    grid: OccupancyGrid,
    est_xy: NDArray[np.float64],
    true_xy: NDArray[np.float64],
    est_dir: NDArray[np.int64] | None = None,
    true_dir: NDArray[np.int64] | None = None,
    tie_m: float = 0.0,
) -> CellErrors:
    """Cells and Table IV errors of M queries: est_xy (M, 2) ENU (NaN rows: not localised), true_xy (M, 2).

    est_dir, true_dir (M,) directions 0..7 (est may be -1 where unknown). tie_m: the border band within which
    either cell is the true one (module docstring).
    """
    est = np.asarray(est_xy, dtype=np.float64).reshape(-1, 2)
    true = np.asarray(true_xy, dtype=np.float64).reshape(-1, 2)
    if est.shape != true.shape:
        raise InputError(f"cell_errors: est_xy {est.shape} and true_xy {true.shape} differ in shape")
    if not np.all(np.isfinite(true)):
        raise InputError("cell_errors: true_xy contains NaN or infinity")
    if tie_m < 0 or tie_m >= grid.cell_size_m / 2:
        raise InputError(f"cell_errors: tie_m {tie_m} must be in [0, half the cell size {grid.cell_size_m / 2})")
    loc = np.all(np.isfinite(est), axis=1)  # (M,)
    true_axes = to_axes(grid, true)  # (M, 2) continuous (row, col)
    true_rc = np.floor(true_axes).astype(np.int64)  # cells_of's formula, keeping the continuous coordinates
    est_rc = np.full_like(true_rc, -1)
    est_rc[loc] = cells_of(grid, est[loc])
    frac = true_axes - true_rc  # (M, 2) in [0, 1)
    band = tie_m / grid.cell_size_m
    low, high = frac < band, frac >= 1.0 - band  # (M, 2) within the band of the lower / upper border
    across = loc[:, None] & ((low & (est_rc == true_rc - 1)) | (high & (est_rc == true_rc + 1)))
    true_rc = np.where(across, est_rc, true_rc)  # a tied axis takes the estimate's side of its border
    correct = loc & np.all(est_rc == true_rc, axis=1)
    centre_err = np.full(len(est), np.nan)
    centre_err[loc] = np.linalg.norm(cell_centres(grid, est_rc[loc]) - true[loc], axis=1)
    cell_err = np.linalg.norm((est_rc[loc] - true_rc[loc]).astype(np.float64), axis=1) * grid.cell_size_m  # (m,)
    direction_ok = None
    if est_dir is not None and true_dir is not None:
        ed, td = np.asarray(est_dir).reshape(-1), np.asarray(true_dir).reshape(-1)
        if ed.shape != (len(est),) or td.shape != (len(est),):
            raise InputError(f"cell_errors: directions must have shape ({len(est)},)")
        direction_ok = (ed == td) & (ed >= 0)
    any_loc = bool(loc.any())
    return CellErrors(
        cell_size_m=grid.cell_size_m,
        est_rc=est_rc,
        true_rc=true_rc,
        localised=loc,
        correct=correct,
        centre_error_m=centre_err,
        direction_ok=direction_ok,
        rmse_cm=rmse_eq1_cm(est_rc[loc], true_rc[loc], grid.cell_size_m),
        max_error_cm=float(np.nanmax(centre_err) * CM_PER_M) if any_loc else None,
        max_cell_error_cm=float(cell_err.max() * CM_PER_M) if any_loc else None,
        tied=np.any(low | high, axis=1) & (tie_m > 0),
    )


def cell_metrics(errors: CellErrors) -> dict[str, float]:
    """metrics.json's per-cell-size figures (success_rate, rmse_cm, max_error_cm, orientation_accuracy), absent if None."""
    figures = {
        "success_rate": errors.success_rate,
        "rmse_cm": errors.rmse_cm,
        "max_error_cm": errors.max_error_cm,
        "orientation_accuracy": errors.orientation_accuracy,
    }
    return {k: v for k, v in figures.items() if v is not None}
