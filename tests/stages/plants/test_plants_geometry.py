"""Enclosing circle, cone fit, row axes and the evaluation, on small cases with known answers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pipeline.types import GtPlant
from stages.plants import Cone, Plant, evaluate_plants, fit_cone, min_enclosing_circle, row_order
from stages.plants import trimmed_enclosing_circle


def _brute_force(xy: np.ndarray) -> float:
    best = np.inf
    for a, b in itertools.combinations(range(len(xy)), 2):
        c = (xy[a] + xy[b]) / 2
        r = np.linalg.norm(xy - c, axis=1).max()
        best = min(best, r)
    for a, b, d in itertools.combinations(range(len(xy)), 3):
        p, q, s = xy[a], xy[b], xy[d]
        m = np.array([[q[0] - p[0], q[1] - p[1]], [s[0] - p[0], s[1] - p[1]]]) * 2
        if abs(np.linalg.det(m)) < 1e-12:
            continue
        rhs = np.array([q @ q - p @ p, s @ s - p @ p])
        c = np.linalg.solve(m, rhs)
        best = min(best, np.linalg.norm(xy - c, axis=1).max())
    return float(best)


@pytest.mark.parametrize("seed", range(5))
def test_enclosing_circle_is_minimal(seed: int) -> None:
    xy = np.random.default_rng(seed).normal(size=(12, 2))
    c, r = min_enclosing_circle(xy)
    assert np.linalg.norm(xy - c, axis=1).max() <= r + 1e-9
    assert r == pytest.approx(_brute_force(xy), abs=1e-9)


def test_half_an_outline_still_gives_the_centre() -> None:
    """A plant seen from one side only: the near half of its outline and its widest chord."""
    phi = np.linspace(0.0, np.pi, 50)
    xy = np.column_stack([np.cos(phi), np.sin(phi)]) * 0.25 + [3.0, 4.0]
    c, r = min_enclosing_circle(xy)
    assert np.allclose(c, [3.0, 4.0], atol=1e-9) and r == pytest.approx(0.25)
    assert xy.mean(axis=0)[1] - 4.0 > 0.1  # the centroid is 0.16 m off


def test_trimming_drops_a_stray_point() -> None:
    phi = np.random.default_rng(1).uniform(0, 2 * np.pi, 400)
    xy = np.column_stack([np.cos(phi), np.sin(phi)]) * 0.2
    stray = np.vstack([xy, [[0.35, 0.0]]])
    c, r = trimmed_enclosing_circle(stray, trim_points=3, trim_m=0.005)
    assert r == pytest.approx(0.2, abs=0.002) and np.linalg.norm(c) < 0.002
    c0, r0 = min_enclosing_circle(stray)
    assert r0 > 0.27


def test_cone_fit_known_envelopes() -> None:
    h = np.linspace(0.0, 0.3, 200)
    d_cone = 0.1 + (0.25 - 0.1) * h / 0.3  # an inverted cone from 0.1 m at the ground to 0.25 m at the top
    cone = fit_cone(d_cone, h, 0.25, 0.3, min_points=5)
    assert cone.base_radius_m == pytest.approx(0.1, abs=2e-3)
    assert cone.inclination_deg == pytest.approx(np.degrees(np.arctan2(0.15, 0.3)), abs=0.5)
    assert cone.apex_depth_m == pytest.approx(0.1 * 0.3 / 0.15, rel=0.03)
    cyl = fit_cone(np.full(200, 0.25), h, 0.25, 0.3, min_points=5)
    assert cyl.base_radius_m == pytest.approx(0.25) and cyl.apex_depth_m == np.inf
    hidden = fit_cone(np.full(50, 0.2), np.full(50, 0.29), 0.25, 0.3)  # only the top was seen
    assert hidden.base_radius_m == 0.25


def test_row_order_on_a_field_wider_than_long() -> None:
    """20 short rows of 3 plants: the principal axis of the centres runs across the rows, the row axis does not."""
    u = np.array([1.0, 1.0]) / np.sqrt(2)
    v = np.array([-u[1], u[0]])
    centres = np.array([i * 0.5 * u + r * 1.0 * v for r in range(20) for i in range(3)])
    order, rows = row_order(centres, row_gap_m=0.25)
    assert list(order) == list(range(60))
    assert list(rows) == [r for r in range(20) for _ in range(3)]


def _plant(pid: str, x: float, y: float, r: float, h: float) -> Plant:
    return Plant(pid, x, y, 0.0, r, h, 100, Cone(r, r, h, 0.0))


def test_evaluate_known_answer() -> None:
    truth = [GtPlant("a", 0.0, 0.0, 0.2, 0.3, "c"), GtPlant("b", 1.0, 0.0, 0.25, 0.4, "c")]
    det = [_plant("p1", 0.01, 0.0, 0.21, 0.32), _plant("p2", 1.0, 0.5, 0.2, 0.3), _plant("p3", 1.0, 0.02, 0.22, 0.37)]
    m = evaluate_plants(det, truth, 0.1)
    assert m["n_matched"] == 2
    assert m["plant_precision"] == pytest.approx(2 / 3) and m["plant_recall"] == 1.0
    assert m["plant_f1"] == pytest.approx(0.8)
    assert m["centre_error_median_cm"] == pytest.approx(1.5)
    assert m["radius_error_median_cm"] == pytest.approx(2.0)
    assert m["height_error_median_cm"] == pytest.approx(2.5)
    none = evaluate_plants(det[1:2], truth, 0.1)
    assert none["plant_f1"] == 0.0 and "centre_error_median_cm" not in none  # absent, never zero
