"""The L-PC registers on the G-PC's surface (LpcConfig.surface_radius_m, register.smooth_surface).

Each G-PC point carries millimetres of noise along its normal, so the plane of the nearest point jumps from one
point to the next. On bare soil, whose gentle relief is all that fixes the pose along the ground, those jumps make
local minima: the ICP ends in a different one from each start. On the surface (each point moved along its normal
onto the mean of its neighbours) it ends at one answer, nearer the truth.
"""

from __future__ import annotations

import numpy as np

from stages.lpc import LpcConfig, localize_lpc, pose_error, prepare_map
from stages.lpc.register import smooth_surface


def _relief(xy: np.ndarray) -> np.ndarray:
    """Gentle soil relief (m): 1-2 cm over wavelengths of 1.7-3.1 m."""
    x, y = xy[:, 0], xy[:, 1]
    return (0.012 * np.sin(2 * np.pi * x / 2.3 + 0.4) + 0.009 * np.sin(2 * np.pi * y / 1.7 + 1.1)
            + 0.006 * np.sin(2 * np.pi * (x + y) / 3.1))


def _normals(xy: np.ndarray, e: float = 1e-4) -> np.ndarray:
    gx = (_relief(xy + [e, 0.0]) - _relief(xy - [e, 0.0])) / (2 * e)
    gy = (_relief(xy + [0.0, e]) - _relief(xy - [0.0, e])) / (2 * e)
    n = np.column_stack([-gx, -gy, np.ones(len(xy))])
    return n / np.linalg.norm(n, axis=1)[:, None]


class _Soil:
    """A bare-soil G-PC (stages.lpc's GpcLike): jittered 2.5 cm samples of the relief, 4 mm of noise along the
    normal (what a G-PC point of the demo season carries), the exact normals and ground height."""

    def __init__(self, rng: np.random.Generator, half: float = 6.0, step: float = 0.025) -> None:
        g = np.arange(-half, half, step)
        X, Y = np.meshgrid(g, g)
        xy = np.column_stack([X.ravel(), Y.ravel()]) + rng.uniform(-step / 2, step / 2, (X.size, 2))
        self.normals = _normals(xy)
        self.points = np.column_stack([xy, _relief(xy)]) + self.normals * rng.normal(0.0, 0.004, (len(xy), 1))

    def __len__(self) -> int:
        return len(self.points)

    def ground_height_at(self, xy: np.ndarray) -> np.ndarray:
        return _relief(np.asarray(xy, dtype=np.float64))


def _rings(rng: np.random.Generator) -> np.ndarray:
    """One standing spinning-lidar sweep (1.45 m up) on the soil: ten rings 2-5 m out, 0.2 deg apart, 1.5 cm of
    range noise along each beam."""
    parts = []
    for r in np.linspace(2.0, 5.0, 10):
        az = np.deg2rad(np.arange(0.0, 360.0, 0.2)) + rng.uniform(0.0, 0.003)
        xy = np.column_stack([r * np.cos(az), r * np.sin(az)])
        p = np.column_stack([xy, _relief(xy)])
        beam = p - [0.0, 0.0, 1.45]
        beam /= np.linalg.norm(beam, axis=1)[:, None]
        parts.append(p + beam * rng.normal(0.0, 0.015, (len(p), 1)))
    return np.concatenate(parts)


def test_the_surface_takes_the_noise_off_along_the_normal_only() -> None:
    rng = np.random.default_rng(3)
    xy = rng.uniform(-1.0, 1.0, (40_000, 2))
    n = _normals(xy)
    noise = rng.normal(0.0, 0.004, len(xy))
    points = np.column_stack([xy, _relief(xy)]) + n * noise[:, None]
    surface = smooth_surface(points, n, 0.1, 64)
    moved = surface - points
    along = np.einsum("ij,ij->i", moved, n)
    assert np.allclose(moved, n * along[:, None], atol=1e-12)  # only along the normal: the spacing stays
    inner = np.all(np.abs(xy) < 0.9, axis=1)  # away from the cut edge
    before = np.std(points[inner, 2] - _relief(points[inner, :2]))
    after = np.std(surface[inner, 2] - _relief(surface[inner, :2]))
    print(f"\nheight noise {before * 1000:.2f} -> {after * 1000:.2f} mm")
    assert after < before / 4
    assert np.allclose(smooth_surface(points, n, 0.1, 64, chunk=7_000), surface, atol=1e-12)  # chunking changes nothing
    assert np.array_equal(smooth_surface(points, n, 0.0, 64), points)  # radius 0: the raw points


def test_on_bare_soil_the_icp_ends_at_one_answer_from_every_start() -> None:
    rng = np.random.default_rng(0)
    soil, sweep = _Soil(rng), _rings(rng)
    starts = [np.eye(4) for _ in range(4)]
    for T in starts:
        T[:2, 3] = rng.normal(0.0, 0.02, 2)  # a tracked guess 2 cm off
    errors = {}
    for radius in (0.0, 0.1):
        config = LpcConfig(max_range_m=5.5, surface_radius_m=radius)
        prepared = prepare_map(soil, config)
        answers = [localize_lpc(sweep, prepared, T, config, tracked=True) for T in starts]
        assert all(a.ok for a in answers), [a.reason for a in answers]
        errors[radius] = np.array([pose_error(a.T_map_local, np.eye(4))[0] for a in answers])
        print(f"\nsurface radius {radius}: errors {np.round(errors[radius], 2)} mm", end="")
    assert np.ptp(errors[0.1]) < 0.1  # one answer from every start
    assert errors[0.1].max() < errors[0.0].min()  # and nearer the truth than any on the raw points
    assert errors[0.1].max() <= 2.0
