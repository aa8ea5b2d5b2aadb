"""The L-PC accumulated as the platform moves (stages.lpc.accumulate_lpc), on the synthetic field with known poses.

Each sweep is an independent lidar pass over the field (its own sampling and noise, plants swayed by a breeze),
cut to the swath around the platform and seen from its own pose: 20 cm steps along the row with a small turn, as a
robot creeping past a station. Each sweep is tracked in the G-PC; the accumulated L-PC is localised in its first
sweep's frame.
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
        keep = (np.abs(uv[:, 0] - u) < 1.25) & (uv[:, 1] > -0.5) & (uv[:, 1] < 2.5) & (p.kind != ff.OUTLIER)
        Ti = np.linalg.inv(T)
        sweeps.append(p.points[keep] @ Ti[:3, :3].T + Ti[:3, 3])
        poses.append(T)
    return sweeps, np.array(poses)


def test_the_accumulated_lpc_is_placed_and_localised_from_its_first_sweep(gpc: Gpc) -> None:
    sweeps, T = _sequence(4)
    guess = T[0] @ _pose(3.0, np.array([0.15, -0.2, 0.0]))
    acc = accumulate_lpc(sweeps, gpc, guess, LpcConfig())
    true = np.linalg.inv(T[0]) @ T
    err_mm = np.linalg.norm(acc.poses[:, :3, 3] - true[:, :3, 3], axis=1) * 1000
    print(f"\nplacement error (mm): {np.round(err_mm, 2).tolist()}")
    assert acc.T_map_first is not None and np.allclose(acc.poses[0], np.eye(4))
    assert err_mm.max() < 5.0  # 60 cm of creeping, 200 mm a step
    assert acc.counts.tolist() == [len(s) for s in sweeps] and len(acc.points) == int(acc.counts.sum())
    res = localize_lpc(acc.points, gpc, acc.T_map_first, LpcConfig(), tracked=True)
    mm, deg = pose_error(res.T_map_local, T[0])
    print(f"accumulated L-PC: ok {res.ok}, {mm:.2f} mm, {deg:.3f} deg")
    assert res.ok and res.report["tracked"] and mm <= 5.0


def test_a_sweep_that_does_not_verify_is_left_out(gpc: Gpc) -> None:
    """A sweep of another place (the rows 3 m on) cannot be tracked from the prediction: left out, counted 0."""
    sweeps, T = _sequence(3)
    far = sweeps[1] + np.array([3.0, 0.0, 0.0])
    acc = accumulate_lpc([sweeps[0], far, sweeps[2]], gpc, T[0], LpcConfig())
    assert acc.counts[1] == 0 and np.isnan(acc.poses[1]).all()
    assert acc.counts[0] == len(sweeps[0])


def test_accumulate_bad_sweeps_are_clear_errors(gpc: Gpc) -> None:
    with pytest.raises(InputError, match="no sweeps"):
        accumulate_lpc([], gpc, None, LpcConfig())
    with pytest.raises(InputError, match=r"sweep 1: expected \(M, 3\)"):
        accumulate_lpc([np.zeros((20, 3)), np.zeros((20, 2))], gpc, None, LpcConfig())
    with pytest.raises(InputError, match="tracked=True needs"):
        localize_lpc(np.zeros((20, 3)), gpc, None, LpcConfig(), tracked=True)
