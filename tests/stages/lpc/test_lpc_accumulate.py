"""The L-PC accumulated as the platform moves (stages.lpc.accumulate_lpc), on the synthetic field with known poses.

Each sweep is an independent lidar pass over the field (its own sampling and noise, plants swayed by a breeze),
cut to the swath around the platform and seen from its own pose: 20 cm steps along the row with a small turn, as a
robot creeping past a station. The sweeps are placed by the platform's odometry and the L-PC is localised in its
first sweep's frame.
"""

from __future__ import annotations

from functools import lru_cache

import farm_field as ff
import numpy as np
import pytest
from lpc_pose import level_pose as _pose

from pipeline.errors import InputError
from stages.gpc import Gpc
from stages.lpc import LpcConfig, accumulate_lpc, localize_lpc, pose_error


@lru_cache(maxsize=8)
def _pass(seed: int) -> ff.Pass:
    return ff.windy(ff.sample_pass(ff.make_field(), seed=seed), ff.make_field(), 0.01, seed=seed + 100)


def _sequence(n: int) -> tuple[list[np.ndarray], np.ndarray]:
    """n sweeps (each in its own frame) and the true poses T_world_k (n, 4, 4)."""
    poses, sweeps = [], []
    for k in range(n):
        p = _pass(40 + k)
        u = 1.5 + 0.2 * k
        T = _pose(ff.YAW_DEG + 0.5 * k, np.r_[ff.to_enu(np.array([[u, 1.0]]))[0], ff.SENSOR_HEIGHT])
        uv = ff.to_uv(p.points[:, :2])
        keep = (np.abs(uv[:, 0] - u) < 0.6) & (uv[:, 1] > -0.5) & (uv[:, 1] < 2.5) & (p.kind != ff.OUTLIER)
        Ti = np.linalg.inv(T)
        sweeps.append(p.points[keep] @ Ti[:3, :3].T + Ti[:3, 3])
        poses.append(T)
    return sweeps, np.array(poses)


def test_the_sweeps_are_placed_in_the_first_ones_frame_by_the_odometry() -> None:
    sweeps, T = _sequence(3)
    odometry = _pose(40.0, np.array([5.0, -2.0, 0.3])) @ T  # any odometry origin: only the relative motion counts
    acc = accumulate_lpc(sweeps, odometry)
    assert np.allclose(acc.poses, np.linalg.inv(T[0]) @ T)
    assert acc.counts.tolist() == [len(s) for s in sweeps] and len(acc.points) == int(acc.counts.sum())
    world = acc.points @ T[0, :3, :3].T + T[0, :3, 3]  # the L-PC at the first pose is the sweeps in the world
    expect = np.concatenate([s @ T[k, :3, :3].T + T[k, :3, 3] for k, s in enumerate(sweeps)])
    assert np.allclose(world, expect)
    assert [len(p) for p in acc.sweeps()] == [len(s) for s in sweeps]


def test_the_accumulated_lpc_localises_its_first_sweep(gpc: Gpc) -> None:
    """Short swaths (1.2 m of row each): the L-PC of six sweeps, 1 m of creeping, is localised within the seed's
    figures from a guess 25 cm and 3 deg off, its heading better than one sweep's."""
    sweeps, T = _sequence(6)
    guess = T[0] @ _pose(3.0, np.array([0.15, -0.2, 0.0]))
    turn = []
    for n in (1, 6):
        res = localize_lpc(accumulate_lpc(sweeps[:n], T[:n]).points, gpc, guess, LpcConfig())
        mm, deg = pose_error(res.T_map_local, T[0])
        turn.append(deg)
        print(f"\n{n} sweeps: ok {res.ok}, {mm:.2f} mm, {deg:.3f} deg")
        assert res.ok and mm <= 13.0
    assert turn[1] < turn[0] / 2  # a 1.2 m swath fixes the heading poorly, 2.2 m well: measured 0.31 -> 0.07 deg
    tracked = localize_lpc(accumulate_lpc(sweeps, T).points, gpc, guess, LpcConfig(), tracked=True)
    assert tracked.report["tracked"] and tracked.report["n_keypoints"] == [0, 0]


def test_accumulate_bad_input_is_a_clear_error(gpc: Gpc) -> None:
    with pytest.raises(InputError, match="no sweeps"):
        accumulate_lpc([], np.zeros((0, 4, 4)))
    with pytest.raises(InputError, match=r"2 sweeps need \(2, 4, 4\) finite odometry poses"):
        accumulate_lpc([np.zeros((20, 3))] * 2, np.eye(4)[None])
    with pytest.raises(InputError, match=r"sweep 1: expected \(M, 3\)"):
        accumulate_lpc([np.zeros((20, 3)), np.zeros((20, 2))], np.stack([np.eye(4)] * 2))
    with pytest.raises(InputError, match="tracked=True needs"):
        localize_lpc(np.zeros((20, 3)), gpc, None, LpcConfig(), tracked=True)
