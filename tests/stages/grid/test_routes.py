"""A* routes on hand-made grids with known optimal lengths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from stages.grid import OccupancyGrid, Route, shortest_route
from stages.grid.directions import NEIGHBOUR_OFFSETS

S2 = math.sqrt(2)


def make_grid(acc: np.ndarray, size: float = 0.3) -> OccupancyGrid:
    return OccupancyGrid(size, acc.shape[0], acc.shape[1], np.zeros(2), np.array([1.0, 0]), np.array([0, 1.0]), acc)


def assert_valid(grid: OccupancyGrid, route: Route) -> None:
    for (r0, c0), (r1, c1) in zip(route.cells, route.cells[1:]):
        dr, dc = r1 - r0, c1 - c0
        assert max(abs(dr), abs(dc)) == 1
        assert grid.accessible[r1, c1]
        if dr and dc:
            assert grid.accessible[r0 + dr, c0] and grid.accessible[r0, c0 + dc], "corner cut"


def test_straight_and_diagonal_lengths():
    grid = make_grid(np.ones((10, 20), bool))
    r = shortest_route(grid, (5, 2), (5, 12))
    assert r.ok and r.length_m == pytest.approx(10 * 0.3) and len(r.cells) == 11
    assert all(rc[0] == 5 for rc in r.cells)
    d = shortest_route(grid, (0, 0), (4, 4))
    assert d.ok and d.length_m == pytest.approx(4 * S2 * 0.3)
    k = shortest_route(grid, (0, 0), (3, 9))  # octile: 3 diagonals + 6 straight
    assert k.length_m == pytest.approx((3 * S2 + 6) * 0.3)
    same = shortest_route(grid, (2, 2), (2, 2))
    assert same.ok and same.cells == [(2, 2)] and same.length_m == 0.0


def test_detour_around_a_wall_has_the_exact_optimal_length():
    acc = np.ones((10, 10), bool)
    acc[0:8, 5] = False  # wall in column 5, open at rows 8-9
    grid = make_grid(acc, size=1.0)
    r = shortest_route(grid, (2, 2), (2, 8))
    assert r.ok
    assert_valid(grid, r)
    # (2,2) -> (8,4): 4 + 2 sqrt2; (8,4) -> (8,5) -> (8,6): 2 straight (the diagonals past the wall's end
    # would cut its corner); (8,6) -> (2,8): 4 + 2 sqrt2
    assert r.length_m == pytest.approx(10 + 4 * S2)
    assert (8, 5) in r.cells


def test_no_corner_cutting():
    acc = np.array([[True, False], [False, True]])
    r = shortest_route(make_grid(acc), (0, 0), (1, 1))
    assert not r.ok and "not reachable" in r.reason
    acc[0, 1] = True
    r = shortest_route(make_grid(acc), (0, 0), (1, 1))
    assert r.ok and r.cells == [(0, 0), (0, 1), (1, 1)] and r.length_m == pytest.approx(0.6)


def test_unreachable_and_bad_endpoints_are_reported_not_raised():
    acc = np.ones((6, 6), bool)
    acc[:, 3] = False
    grid = make_grid(acc)
    r = shortest_route(grid, (0, 0), (0, 5))
    assert not r.ok and r.cells == [] and math.isnan(r.length_m) and "not reachable" in r.reason
    assert "not accessible" in shortest_route(grid, (0, 3), (0, 5)).reason
    assert "outside" in shortest_route(grid, (0, 0), (9, 0)).reason
    assert "outside" in shortest_route(grid, (-1, 0), (0, 0)).reason


def test_astar_matches_dijkstra_on_random_grids():
    rng = np.random.default_rng(11)
    for trial in range(5):
        acc = rng.random((25, 25)) > 0.3
        grid = make_grid(acc)
        idx = np.arange(acc.size).reshape(acc.shape)
        rows, cols, w = [], [], []
        for r, c in np.argwhere(acc):
            for dr, dc in NEIGHBOUR_OFFSETS:
                nr, nc = r + dr, c + dc
                if not (0 <= nr < 25 and 0 <= nc < 25) or not acc[nr, nc]:
                    continue
                if dr and dc and not (acc[r + dr, c] and acc[r, c + dc]):
                    continue
                rows.append(idx[r, c]), cols.append(idx[nr, nc]), w.append(0.3 * (S2 if dr and dc else 1.0))
        graph = coo_matrix((w, (rows, cols)), shape=(acc.size, acc.size)).tocsr()
        free = np.argwhere(acc)
        start = tuple(free[0])
        dist = dijkstra(graph, indices=idx[start])
        for goal in free[rng.choice(len(free), 10, replace=False)]:
            route = shortest_route(grid, start, tuple(goal))
            expect = dist[idx[tuple(goal)]]
            if np.isinf(expect):
                assert not route.ok
            else:
                assert route.ok and route.length_m == pytest.approx(expect), trial
                assert_valid(grid, route)
