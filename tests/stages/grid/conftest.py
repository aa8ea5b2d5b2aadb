"""Synthetic keyframe surveys with known answers for the grid stage tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import NDArray


@dataclass
class Survey:
    positions: NDArray[np.float64]  # (N, 3) camera positions, field ENU
    rotations: NDArray[np.float64]  # (N, 3, 3) camera-to-world, optical frame
    times: NDArray[np.float64]  # (N,)
    headings: NDArray[np.float64]  # (N, 2) true unit heading in map view
    normal: NDArray[np.float64]  # (3,) true ground normal
    lane_dir: NDArray[np.float64]  # (2,) unit, direction of lane 0 (the col axis expected)
    outliers: NDArray[np.int64]  # indices of keyframes lifted off the plane


def camera_rotation(forward: NDArray[np.float64], up: NDArray[np.float64]) -> NDArray[np.float64]:
    """Camera-to-world rotation (3, 3) with optical z = forward, x = right, y = down."""
    z = forward / np.linalg.norm(forward)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def make_serpentine(
    azimuth_deg: float = 90.0,
    lanes: int = 3,
    length_m: float = 20.0,
    spacing_m: float = 3.0,
    step_m: float = 0.5,
    tilt_deg: float = 4.0,
    tilt_azimuth_deg: float = 200.0,
    heading_noise_deg: float = 5.0,
    seed: int = 1,
) -> Survey:
    """Lanes along `azimuth_deg`, `spacing_m` apart, joined by semicircle headland turns, on a tilted plane."""
    rng = np.random.default_rng(seed)
    st: list[NDArray[np.float64]] = []  # (s along lane, t across) polylines
    for k in range(lanes):
        s = np.arange(0.0, length_m + 1e-9, step_m)
        seg = np.column_stack([s if k % 2 == 0 else length_m - s, np.full_like(s, k * spacing_m)])
        st.append(seg if not st else seg[1:])
        if k < lanes - 1:  # semicircle to the next lane, radius spacing/2, beyond the lane end
            r = spacing_m / 2
            n_arc = max(4, int(np.ceil(np.pi * r / step_m)))
            phi = np.linspace(0.0, np.pi, n_arc + 1)[1:-1]
            end = length_m if k % 2 == 0 else 0.0
            sign = 1.0 if k % 2 == 0 else -1.0
            st.append(np.column_stack([end + sign * r * np.sin(phi), k * spacing_m + r - r * np.cos(phi)]))
    st_all = np.vstack(st)  # (N, 2)
    a = np.radians(azimuth_deg)
    u = np.array([np.sin(a), np.cos(a)])  # lane direction
    v = np.array([-u[1], u[0]])  # across, +90 deg
    xy = np.array([10.0, -5.0]) + st_all[:, :1] * u + st_all[:, 1:] * v  # (N, 2)

    ta = np.radians(tilt_azimuth_deg)
    tt = np.radians(tilt_deg)
    normal = np.array([np.sin(tt) * np.sin(ta), np.sin(tt) * np.cos(ta), np.cos(tt)])
    z = 1.2 - (normal[0] * xy[:, 0] + normal[1] * xy[:, 1]) / normal[2] + rng.normal(0.0, 0.01, len(xy))
    pos = np.column_stack([xy, z])
    outliers = np.array([7, 30, 61])
    pos[outliers, 2] += np.array([1.5, -0.8, 2.0])

    d = np.gradient(xy, axis=0)
    head = d / np.linalg.norm(d, axis=1, keepdims=True)  # (N, 2)
    rots = []
    for h in head:
        hn = np.radians(rng.uniform(-heading_noise_deg, heading_noise_deg))
        c, s_ = np.cos(hn), np.sin(hn)
        h2 = np.array([c * h[0] - s_ * h[1], s_ * h[0] + c * h[1]])
        f3 = np.array([h2[0], h2[1], -(normal[0] * h2[0] + normal[1] * h2[1]) / normal[2]])
        f3 /= np.linalg.norm(f3)
        forward = np.cos(np.radians(10)) * f3 - np.sin(np.radians(10)) * normal  # pitched 10 deg down
        rots.append(camera_rotation(forward, normal))
    times = np.arange(len(pos)) * 0.4
    return Survey(pos, np.array(rots), times, head, normal, u, outliers)


@pytest.fixture(scope="module")
def serpentine() -> Survey:
    return make_serpentine()


def polyline_distance(points: NDArray[np.float64], line: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance (M,) from points (M, 2) to the polyline (K, 2)."""
    a, b = line[:-1], line[1:]  # (S, 2)
    ab = b - a
    ap = points[:, None, :] - a[None]  # (M, S, 2)
    t = np.clip(np.einsum("msk,sk->ms", ap, ab) / np.maximum(np.einsum("sk,sk->s", ab, ab), 1e-12), 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None, :] - q, axis=2), axis=1)


@pytest.fixture(scope="session")
def make_survey():
    """The make_serpentine factory, for tests that need another field layout."""
    return make_serpentine


@pytest.fixture(scope="session")
def path_distance():
    """polyline_distance, as a fixture."""
    return polyline_distance
