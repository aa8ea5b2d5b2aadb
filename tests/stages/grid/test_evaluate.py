"""Table IV figures on hand-computed examples (seed 000 §V.A, Eq. (1))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.errors import InputError
from stages.grid import OccupancyGrid, cell_centre, cell_errors, cell_metrics, rmse_eq1_cm


def grid(size: float = 0.3) -> OccupancyGrid:
    return OccupancyGrid(size, 20, 20, np.zeros(2), np.array([1.0, 0]), np.array([0, 1.0]), np.ones((20, 20), bool))


def test_rmse_eq1_hand_example():
    est = np.array([[5, 5], [6, 5], [5, 6], [6, 6]])
    true = np.array([[5, 5]] * 4)
    # squared errors (cm^2): 0, 30^2, 30^2, 30^2 + 30^2 -> mean 900 -> 30 cm
    assert rmse_eq1_cm(est, true, 0.3) == pytest.approx(30.0)
    # h (rows) and w (cols) weigh their own axis: rows 0.3, cols 0.6 -> (0 + 900 + 3600 + 4500) / 4 = 2250
    assert rmse_eq1_cm(est, true, 0.3, 0.6) == pytest.approx(math.sqrt(2250.0))
    assert rmse_eq1_cm(np.zeros((0, 2)), np.zeros((0, 2)), 0.3) is None


def test_cell_errors_on_known_queries():
    g = grid()
    true_xy = np.array([[1.60, 1.55], [1.60, 1.55], [1.60, 1.55], [1.60, 1.55], [1.60, 1.55]])  # cell (5, 5)
    est_xy = np.array(
        [
            [1.62, 1.52],  # same cell
            [1.62, 1.85],  # one row up: (6, 5)
            [1.95, 1.52],  # one col right: (5, 6)
            [1.95, 1.85],  # (6, 6)
            [np.nan, np.nan],  # localisation failed
        ]
    )
    est_dir = np.array([2, 2, 3, 2, -1])
    true_dir = np.array([2, 2, 2, 2, 2])
    e = cell_errors(g, est_xy, true_xy, est_dir, true_dir)
    np.testing.assert_array_equal(e.true_rc, [[5, 5]] * 5)
    np.testing.assert_array_equal(e.est_rc, [[5, 5], [6, 5], [5, 6], [6, 6], [-1, -1]])
    np.testing.assert_array_equal(e.localised, [True, True, True, True, False])
    assert e.success_rate == pytest.approx(1 / 5)  # a failed localisation counts as not correct
    assert e.rmse_cm == pytest.approx(30.0)  # over the 4 localised records, as above
    # max error: centre of (6, 6) = (1.95, 1.95) to the true (1.60, 1.55)
    assert e.max_error_cm == pytest.approx(math.hypot(0.35, 0.40) * 100)
    assert e.max_cell_error_cm == pytest.approx(math.sqrt(2) * 30)
    assert e.orientation_accuracy == pytest.approx(3 / 4)
    np.testing.assert_allclose(cell_centre(g, 6, 6), [1.95, 1.95])
    m = cell_metrics(e)
    assert set(m) == {"success_rate", "rmse_cm", "max_error_cm", "orientation_accuracy"}


def test_all_correct_gives_zero_rmse_and_missing_figures_are_absent():
    g = grid(0.6)
    true_xy = np.array([[1.0, 1.0], [3.1, 2.1]])
    e = cell_errors(g, true_xy + 0.05, true_xy)
    assert e.success_rate == 1.0 and e.rmse_cm == 0.0 and e.max_cell_error_cm == 0.0
    assert e.orientation_accuracy is None
    assert "orientation_accuracy" not in cell_metrics(e)
    none = cell_errors(g, np.full((2, 2), np.nan), true_xy)
    assert cell_metrics(none) == {"success_rate": 0.0}


def test_a_true_position_on_a_cell_border_counts_either_cell():
    """Cell (5, 5) of 30 cm spans x, y 1.5-1.8 m. A truth 0.2 mm inside its lower y border (2018-05-15 S17 stood
    0.2 mm from one) with an answer 2 mm off across it: within a 1 mm tie band either cell is the query's, Eq. (1)
    counts no error; with no band it is a miss. An answer two cells off, or across the far border, stays a miss,
    and a truth 5 mm inside the border is not tied."""
    g = grid()
    true_xy = np.array([[1.60, 1.5002], [1.60, 1.5002], [1.60, 1.5002], [1.60, 1.505]])
    est_xy = np.array([[1.60, 1.4982], [1.60, 1.10], [1.60, 1.81], [1.60, 1.4990]])
    tied = cell_errors(g, est_xy, true_xy, tie_m=0.001)
    strict = cell_errors(g, est_xy, true_xy)
    np.testing.assert_array_equal(tied.correct, [True, False, False, False])
    np.testing.assert_array_equal(tied.tied, [True, True, True, False])
    np.testing.assert_array_equal(strict.correct, [False, False, False, False])
    assert not strict.tied.any()
    np.testing.assert_array_equal(tied.true_rc[0], tied.est_rc[0])  # the tied axis took the answer's side
    np.testing.assert_array_equal(tied.true_rc[1:], [[5, 5]] * 3)
    assert tied.rmse_cm == pytest.approx(math.sqrt((0 + 60**2 + 30**2 + 30**2) / 4))
    assert strict.rmse_cm == pytest.approx(math.sqrt((30**2 + 60**2 + 30**2 + 30**2) / 4))
    with pytest.raises(InputError, match="tie_m"):
        cell_errors(g, est_xy, true_xy, tie_m=0.15)
