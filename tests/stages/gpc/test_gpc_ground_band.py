"""The SMRF fills solved on the band of cells within reach of a point (stages.gpc.ground._reach)."""

from __future__ import annotations

import numpy as np
import pytest

from stages.gpc import GpcConfig, split_ground
from stages.gpc import ground


def _bowl(rows: int, cols: int) -> np.ndarray:
    r, c = np.mgrid[0:rows, 0:cols]
    return 0.01 * (r - rows / 2) ** 2 / rows + 0.02 * np.sin(c / 7.0)


def test_a_hole_inside_the_band_is_filled_as_on_the_whole_raster() -> None:
    z = _bowl(60, 80)
    points = np.zeros(z.shape, dtype=bool)  # the cells that hold points
    points[10:30, 10:40] = True
    known = points.copy()
    known[15:22, 18:30] = False  # objects (plants): a hole closed by known cells, its fill depends on its rim alone
    reach = ground._reach(~points, 3)
    assert reach is not None and not reach.inside.all()
    full = ground.inpaint(z, known)
    band = ground.inpaint(z, known, reach)
    np.testing.assert_allclose(band[15:22, 18:30], full[15:22, 18:30], atol=1e-12)
    np.testing.assert_array_equal(band[known], z[known])
    # a cell far outside the band takes the value of the band's nearest cell
    inside = reach.inside
    assert band[55, 75] == band[inside][np.argmin(np.hypot(*(np.argwhere(inside) - [55, 75]).T))]


def test_rings_of_points_split_as_with_the_whole_raster(monkeypatch: pytest.MonkeyPatch) -> None:
    """Sparse rings over a gentle slope with box plants: the band leaves the labels as the whole raster gives."""
    rng = np.random.default_rng(3)
    pts = []
    for radius in np.arange(2.0, 14.0, 0.9):  # a spinning lidar's rings: most 5 cm cells between them are empty
        a = rng.uniform(0, 2 * np.pi, int(900 * radius))
        pts.append(np.c_[radius * np.cos(a), radius * np.sin(a)])
    xy = np.concatenate(pts)
    z = 0.03 * xy[:, 0] + rng.normal(0, 0.004, len(xy))
    plants = rng.uniform(-10, 10, (25, 2))
    near = np.min(np.linalg.norm(xy[:, None, :] - plants[None], axis=2), axis=1) < 0.2
    z[near] += rng.uniform(0.1, 0.4, int(near.sum()))
    cloud = np.c_[xy, z]
    config = GpcConfig()
    labels, _, counts = split_ground(cloud, config)
    assert counts["ground_empty_cells"] > 0.5 * counts["ground_cells"]
    monkeypatch.setattr(ground, "_reach", lambda empty, cells: None)
    whole, _, _ = split_ground(cloud, config)
    assert (labels != whole).mean() < 0.002
    assert not labels[near].any() and labels[~near].mean() > 0.99
