"""Posts of a G-PC as static structure for the cross-date registration (stages.season.structure), known answers."""

from __future__ import annotations

import numpy as np

from stages.season import StructureConfig, post_centres


def _ground(xy: np.ndarray) -> np.ndarray:
    return 0.02 * xy[:, 0] - 0.01 * xy[:, 1]


def _cloud(rng: np.random.Generator, posts: np.ndarray) -> np.ndarray:
    parts = []
    for c in posts:  # a post of radius 6 cm seen from one side only (the half facing -y), 1.4 m tall
        a = rng.uniform(np.pi, 2 * np.pi, 400)
        z = rng.uniform(0.0, 1.4, 400)
        xy = c + 0.06 * np.column_stack([np.cos(a), np.sin(a)])
        parts.append(np.column_stack([xy, _ground(xy) + z]))
    wall = np.column_stack([rng.uniform(18, 22, 3000), np.full(3000, 2.0), rng.uniform(0.0, 2.6, 3000)])
    wall[:, 2] += _ground(wall[:, :2])
    plants = np.column_stack([rng.uniform(0, 10, 3000), rng.uniform(0, 8, 3000), rng.uniform(0.0, 0.5, 3000)])
    plants[:, 2] += _ground(plants[:, :2])
    return np.vstack(parts + [wall, plants])


def test_posts_are_found_at_their_centres_and_walls_and_plants_are_not():
    rng = np.random.default_rng(0)
    posts = np.array([[-1.6, 0.2], [13.8, 7.8], [6.0, -1.4]])
    found = post_centres(_cloud(rng, posts), _ground, StructureConfig())
    assert found.shape == (3, 3)
    order = [int(np.argmin(np.linalg.norm(posts - f[:2], axis=1))) for f in found]
    assert sorted(order) == [0, 1, 2]
    # the minimum enclosing circle of the seen half: its centre does not move towards the sensor by the radius
    assert np.abs(found[:, :2] - posts[order]).max() < 0.01
    np.testing.assert_allclose(found[:, 2], _ground(found[:, :2]))


def test_no_posts_and_no_points_give_none():
    rng = np.random.default_rng(1)
    assert post_centres(_cloud(rng, np.zeros((0, 2))), _ground, StructureConfig()).shape == (0, 3)
    assert post_centres(np.zeros((0, 3)), _ground, StructureConfig()).shape == (0, 3)
