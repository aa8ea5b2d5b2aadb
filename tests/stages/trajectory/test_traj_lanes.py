"""Cross-lane consistency (stages.trajectory.lanes): known offsets between two lanes' clouds are recovered, and the
loop closures they give bring an offset lane back in the fusion graph."""

from __future__ import annotations

import numpy as np
import pytest

from stages.trajectory import TrajectoryConfig, fuse_trajectory, se3
from stages.trajectory.config import LanesConfig
from stages.trajectory.lanes import LaneMatch, find_lanes, lane_factors, register_cloud

ROW_SPACING_M = 0.75


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()


def _field_points(rng: np.random.Generator, y_lo: float, y_hi: float, n: int = 60_000) -> np.ndarray:
    """A strip of field x in [0, 8], y in [y_lo, y_hi]: furrows along x, 'plants' (domes) in the rows, posts."""
    x, y = rng.uniform(0, 8, n), rng.uniform(y_lo, y_hi, n)
    z = 0.04 * np.sin(2 * np.pi * y / ROW_SPACING_M) + 0.003 * rng.normal(size=n)
    rows_y = np.arange(0.0, 6.0, ROW_SPACING_M)
    for cy in rows_y:
        for cx in np.arange(0.3, 8.0, 0.6) + 0.1 * cy:  # staggered plants, so that x is fixed too
            d2 = (x - cx) ** 2 + (y - cy) ** 2
            z = z + 0.12 * np.exp(-d2 / (2 * 0.06**2))
    pts = [np.column_stack([x, y, z])]
    for px in (1.0, 6.5):  # two posts at y = 3
        h = rng.uniform(0, 1.0, 2000)
        a = rng.uniform(0, 2 * np.pi, 2000)
        pts.append(np.column_stack([px + 0.05 * np.cos(a), 3.0 + 0.05 * np.sin(a), h]))
    return np.concatenate(pts)


def test_register_cloud_recovers_known_lane_offset() -> None:
    """Lane A (y 1..3.6) moved by a known rigid error against lane B (y 2.4..5): ICP gives back its inverse."""
    rng = np.random.default_rng(0)
    a_true, b = _field_points(rng, 1.0, 3.6), _field_points(rng, 2.4, 5.0)
    E = np.eye(4)  # the lane's error: 2 cm along, -3 cm across, 1.5 cm up, 0.3 deg roll, 0.2 deg yaw
    E[:3, :3] = _rpy(np.radians(0.3), np.radians(-0.1), np.radians(0.2))
    E[:3, 3] = [0.02, -0.03, 0.015]
    a = se3.transform(E, a_true)
    C, fitness, rmse, n = register_cloud(a, b, LanesConfig(voxel_m=0.04))
    assert n > 5000 and fitness > 0.5
    residual = C @ E  # identity when C undoes E
    centre = a_true[a_true[:, 1] > 2.4].mean(axis=0)
    moved = se3.transform(residual, centre[None])[0] - centre
    assert np.linalg.norm(moved) < 0.005, moved
    assert np.degrees(np.linalg.norm(se3.so3_log(residual[:3, :3][None])[0])) < 0.1


def _serpentine(lanes_y=(2.0, 4.0, 6.0), length=12.0, v=0.3, dt=0.1) -> tuple[np.ndarray, np.ndarray]:
    """base_link poses of a serpentine drive: straight lanes joined by half-circle U-turns."""
    P, yaw = [], []
    for k, y in enumerate(lanes_y):
        xs = np.arange(0, length, v * dt)
        heading = 0.0 if k % 2 == 0 else np.pi
        xs = xs if k % 2 == 0 else length - xs
        P += [(x, y) for x in xs]
        yaw += [heading] * len(xs)
        if k + 1 < len(lanes_y):  # U-turn of radius half the lane spacing
            r = (lanes_y[k + 1] - y) / 2
            cx = length if k % 2 == 0 else 0.0
            n = int(np.pi * r / (v * dt))
            for s in np.linspace(0, np.pi, n, endpoint=False):
                ang = -np.pi / 2 + s if k % 2 == 0 else -np.pi / 2 - s
                P.append((cx + r * np.cos(ang), y + r + r * np.sin(ang)))
                yaw.append(heading + s)
    P, yaw = np.asarray(P), np.asarray(yaw)
    T = se3.pose2(P[:, 0], P[:, 1], yaw)
    return np.arange(len(P)) * dt, T


def test_find_lanes_on_a_serpentine_drive() -> None:
    t, T = _serpentine()
    lanes = find_lanes(t, T, LanesConfig())
    assert len(lanes) == 3
    for L in lanes:
        assert L.length_m == pytest.approx(12.0, abs=1.0)
        assert len(L.chunk_t) - 1 == 3  # 4 m chunks
    ys = [float(np.median(T[(t >= L.t0) & (t <= L.t1), 1, 3])) for L in lanes]
    assert ys == pytest.approx([2.0, 4.0, 6.0], abs=0.01)


def test_loop_closures_bring_an_offset_lane_back() -> None:
    """Camera-map-like priors with lane 1 off by 4 cm across and 2 cm up, wheel odometry between the keys; the
    cross-lane correction (known here) as loop closures moves lane 1 back against lane 0 in the graph."""
    t, T_true = _serpentine(lanes_y=(2.0, 4.0), dt=0.5)  # every key a keyframe: the priors hold each key
    cfg = TrajectoryConfig()
    lanes = find_lanes(t, T_true, cfg.lanes)
    assert len(lanes) == 2
    off = np.eye(4)
    off[:3, 3] = [0.0, 0.04, 0.02]
    in_lane1 = (t >= lanes[1].t0 - 3) & (t <= lanes[1].t1)
    T_map = T_true.copy()
    T_map[in_lane1] = off @ T_true[in_lane1]  # the camera map's lane error
    from pipeline.types import Odometry, Trajectory

    camera = Trajectory(t=t.copy(), T_world_base=T_map.copy())
    wheel = Odometry(t=t.copy(), x=T_true[:, 0, 3].copy(), y=T_true[:, 1, 3].copy(), yaw=se3.yaw_of(T_true))
    before = fuse_trajectory(t, cfg, camera=camera, wheel=wheel)
    # registration of each chunk of lane 0 onto lane 1 gives C = off (lane 0's cloud must move like lane 1's)
    matches = [LaneMatch(0, c, 1, off, 1.0, 0.01, 10_000, True) for c in range(len(lanes[0].chunk_t) - 1)]
    factors = lane_factors(matches, lanes, t, before.T_world_base, cfg.lanes)
    assert len(factors) > 20
    after = fuse_trajectory(t, cfg, camera=camera, wheel=wheel, loop_closures=factors)

    def lane_gap(T: np.ndarray) -> np.ndarray:  # mean position error of lane 1 minus that of lane 0
        err = T[:, :3, 3] - T_true[:, :3, 3]
        m0 = (t >= lanes[0].t0) & (t <= lanes[0].t1)
        m1 = (t >= lanes[1].t0) & (t <= lanes[1].t1)
        return err[m1].mean(0) - err[m0].mean(0)

    assert np.linalg.norm(lane_gap(before.T_world_base) - off[:3, 3]) < 0.005
    assert np.linalg.norm(lane_gap(after.T_world_base)) < 0.01  # from 4.5 cm to under 1 cm
    assert after.report["n_loop_closures"] == len(factors)
