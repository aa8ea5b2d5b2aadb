"""Route planning on the mesh grid (seed 000 §III.C, Fig. 5: shortest OD path on the mesh graph).

The seed treats the boolean mesh as an undirected weighted graph and names
Dijkstra or Bellman-Ford; we run A* with the octile heuristic, which returns
the same optimal length with far fewer expansions. The graph:

- nodes are the accessible cells; edges join each to its 8 neighbours
  (the directions of directions.py);
- a straight step costs one cell size, a diagonal step sqrt(2) cell sizes;
- no corner cutting: a diagonal step is allowed only when both cells beside it
  (the two 4-neighbours it passes between) are accessible too, so a route never
  squeezes a robot through the corner point of two inaccessible cells.

The octile distance size * (max(dr, dc) + (sqrt(2) - 1) * min(dr, dc)) is the
exact cost on an empty grid, so it is admissible and consistent (corner rules
only remove edges), and A* with a closed set is optimal. An unreachable goal,
or an endpoint off the grid or not accessible, is a Route with ok False and
the reason, never an exception.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from stages.grid.directions import NEIGHBOUR_OFFSETS
from stages.grid.grid import OccupancyGrid

SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class Route:
    """A route from a start cell to a goal cell, both included, as (row, col) cells."""

    cells: list[tuple[int, int]] = field(default_factory=list)
    length_m: float = float("nan")  # sum of the step lengths; NaN when not ok
    ok: bool = False
    reason: str | None = None  # why there is no route, when not ok
    expanded: int = 0  # cells taken off the open list (search effort)


def _endpoint_problem(grid: OccupancyGrid, rc: tuple[int, int], what: str) -> str | None:
    r, c = rc
    if not grid.in_grid(r, c):
        return f"{what} cell {(r, c)} is outside the {grid.rows} x {grid.cols} grid"
    if not grid.accessible[r, c]:
        return f"{what} cell {(r, c)} is not accessible"
    return None


def route_length_m(grid: OccupancyGrid, cells: list[tuple[int, int]]) -> float:
    """Length (m) of a chain of neighbouring cells: size per straight step, sqrt(2) size per diagonal."""
    steps = np.abs(np.diff(np.asarray(cells, dtype=np.int64).reshape(-1, 2), axis=0))  # (K, 2)
    diagonal = int(np.count_nonzero(steps.sum(axis=1) == 2))
    return grid.cell_size_m * ((len(steps) - diagonal) + SQRT2 * diagonal)


def shortest_route(grid: OccupancyGrid, start_rc: tuple[int, int], goal_rc: tuple[int, int]) -> Route:
    """Shortest 8-connected route over accessible cells, A* with the octile heuristic, no corner cutting."""
    start = (int(start_rc[0]), int(start_rc[1]))
    goal = (int(goal_rc[0]), int(goal_rc[1]))
    for rc, what in ((start, "start"), (goal, "goal")):
        problem = _endpoint_problem(grid, rc, what)
        if problem is not None:
            return Route(ok=False, reason=problem)
    if start == goal:
        return Route(cells=[start], length_m=0.0, ok=True)

    acc = grid.accessible
    rows, cols = grid.rows, grid.cols
    size = grid.cell_size_m
    gr, gc = goal

    def h(r: int, c: int) -> float:
        dr, dc = abs(r - gr), abs(c - gc)
        return size * (max(dr, dc) + (SQRT2 - 1.0) * min(dr, dc))

    g: dict[tuple[int, int], float] = {start: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    closed: set[tuple[int, int]] = set()
    # ties on f go to the larger g (nearer the goal); the counter keeps the order deterministic
    heap: list[tuple[float, float, int, tuple[int, int]]] = [(h(*start), 0.0, 0, start)]
    counter = 1
    while heap:
        node = heapq.heappop(heap)[3]
        if node in closed:
            continue
        closed.add(node)
        if node == goal:
            break
        r, c = node
        g_node = g[node]  # the first pop of a node carries its final (smallest) g
        for dr, dc in NEIGHBOUR_OFFSETS:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < rows and 0 <= nc < cols) or not acc[nr, nc] or (nr, nc) in closed:
                continue
            if dr != 0 and dc != 0:
                if not (acc[r + dr, c] and acc[r, c + dc]):
                    continue  # no corner cutting
                step = SQRT2 * size
            else:
                step = size
            g_new = g_node + step
            if g_new < g.get((nr, nc), math.inf):
                g[(nr, nc)] = g_new
                parent[(nr, nc)] = node
                heapq.heappush(heap, (g_new + h(nr, nc), -g_new, counter, (nr, nc)))
                counter += 1
    if goal not in closed:
        return Route(
            ok=False, reason=f"goal cell {goal} is not reachable from start cell {start}", expanded=len(closed)
        )
    cells = [goal]
    while cells[-1] != start:
        cells.append(parent[cells[-1]])
    cells.reverse()
    return Route(cells=cells, length_m=route_length_m(grid, cells), ok=True, expanded=len(closed))
