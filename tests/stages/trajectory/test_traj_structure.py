"""refine_on_structure: a slow heading and cross-track wander the input trajectory carries (as the fused one does
on the demo dates, 0.15-0.3 deg within a lane) is taken out on the posts and plants the lidar sees from several
places; height, roll and pitch are left alone, and a right trajectory is left nearly as it is."""

from __future__ import annotations

import numpy as np
import pytest
from trajsim import Serpentine, farm_scene, rpy, spinning_sweep

from pipeline.types import Rig, SensorMount, Sweep
from stages.trajectory import se3
from stages.trajectory.config import StructureRefineConfig
from stages.trajectory.structure import refine_on_structure

T_TOP = rpy(0, 0, 0, (0.1, 0.0, 1.45))  # the demo rig's spinning lidar
PATH = Serpentine(lanes=3, length=8.0, spacing=2.0, speed=0.6)


class _Poses:
    def __init__(self, t: np.ndarray, T: np.ndarray) -> None:
        self.t, self.T_world_base = t, T


def _wander(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dyaw (rad), dx, dy (m) of the slow wander (periods 9-17 s), (K,) each."""
    yaw = np.deg2rad(0.25 * np.sin(2 * np.pi * t / 11.0) + 0.12 * np.sin(2 * np.pi * t / 7.0 + 1.0))
    return yaw, 0.006 * np.sin(2 * np.pi * t / 17.0 + 0.4), 0.008 * np.sin(2 * np.pi * t / 9.0 + 2.0)


def _wandering(T: np.ndarray, t: np.ndarray) -> np.ndarray:
    yaw, dx, dy = _wander(t)
    out = T.copy()
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.zeros((len(t), 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    out[:, :3, :3] = Rz @ T[:, :3, :3]
    out[:, 0, 3] += dx
    out[:, 1, 3] += dy
    return out


def _errors(t: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """Heading (deg) and horizontal position (mm) RMS errors against the path at t, each after removing its mean (the
    structure fixes the trajectory against itself: a common offset is the priors' to hold)."""
    G = PATH.T_world_base(t)
    dyaw = np.angle(np.exp(1j * (se3.yaw_of(T) - se3.yaw_of(G))))
    dxy = T[:, :2, 3] - G[:, :2, 3]
    c = lambda x: np.sqrt(np.mean((x - x.mean(0)) ** 2))  # noqa: E731
    return float(np.degrees(c(dyaw))), float(1000 * np.sqrt(np.sum(c(dxy) ** 2)))


def _sweeps() -> list[Sweep]:
    """The spinning lidar's sweeps along the true path through the farm scene (1 cm range noise)."""
    scene, rng = farm_scene(), np.random.default_rng(2)
    pose = lambda t: PATH.T_world_base(np.atleast_1d(t))  # noqa: E731
    out = []
    for t0 in np.arange(0.0, PATH.duration - 0.1, 0.1):
        pts, dt = spinning_sweep(scene, pose, T_TOP, float(t0), az_step_deg=1.0, noise_m=0.01, rng=rng)
        out.append(Sweep(float(t0), "lidar_top", "cloud", pts, dt))
    return out


@pytest.fixture(scope="module")
def sweeps() -> list[Sweep]:
    return _sweeps()


def _rig() -> Rig:
    return Rig({"lidar_top": SensorMount("lidar_top", None, T_TOP)})


def test_a_slow_heading_wander_is_taken_out(sweeps) -> None:
    t = np.arange(0.0, PATH.duration, 0.1)
    guess = _Poses(t, _wandering(PATH.T_world_base(t), t))
    refined = refine_on_structure(sweeps, guess, _rig(), StructureRefineConfig())
    assert refined.report["applied"], refined.report
    inside = (t > 1.0) & (t < t[-1] - 1.0)
    before = _errors(t[inside], guess.T_world_base[inside])
    after = _errors(t[inside], refined.T_world_base[inside])
    assert before[0] > 0.15 and before[1] > 5.0  # the wander is there to be found
    assert after[0] < 0.01, (before, after)  # tangential pairs: 0.005 deg; nearest pairs left 0.015 (0.189 before)
    assert after[1] < before[1] / 2, (before, after)
    it = refined.report["iterations"]
    assert it[-1]["residual_rms_mm"] < it[0]["residual_rms_mm"]
    # the output is at the input's own times; height, roll and pitch untouched
    np.testing.assert_array_equal(refined.t, t)
    np.testing.assert_allclose(refined.T_world_base[:, 2, 3], guess.T_world_base[:, 2, 3], atol=1e-12)
    np.testing.assert_allclose(refined.T_world_base[:, 2, :3], guess.T_world_base[:, 2, :3], atol=1e-9)


def test_a_right_trajectory_is_left_nearly_alone(sweeps) -> None:
    t = np.arange(0.0, PATH.duration, 0.1)
    truth = _Poses(t, PATH.T_world_base(t))
    refined = refine_on_structure(sweeps, truth, _rig(), StructureRefineConfig())
    assert refined.report["applied"], refined.report
    heading, position = _errors(t, refined.T_world_base)
    assert heading < 0.03 and position < 1.5, (heading, position)


def test_without_structure_the_trajectory_is_left_as_it_is() -> None:
    t = np.arange(0.0, 4.0, 0.1)
    T = se3.pose2(t, np.zeros_like(t), np.zeros_like(t))
    flat = [Sweep(float(s), "lidar_top", "cloud", np.array([[x, y, -1.45] for x in (2.0, 3.0) for y in (-1.0, 1.0)]), None)
            for s in t[:-1]]
    refined = refine_on_structure(flat, _Poses(t, T), _rig(), StructureRefineConfig())
    assert not refined.report["applied"] and "min_pairs" in refined.report["reason"]
    np.testing.assert_array_equal(refined.T_world_base, T)


@pytest.mark.parametrize("pairing", ["tangential", "nearest"])
def test_a_pair_measures_the_offset_between_two_passes(pairing: str) -> None:
    """Two passes see the same wall 5 mm apart along its normal, each with 1 cm of range noise, a point every 2 cm
    (2018-05-04's structure sample: its 64 nearest within 49 mm on the median). The tangential pair measures the
    5 mm; the nearest one in 3-D comes from the point's own side of the noise and measures much less (why
    "tangential" is the default)."""
    from scipy.spatial import cKDTree

    from stages.trajectory.structure import _pairs

    rng, n, offset = np.random.default_rng(3), 2_500, 0.005
    yz = rng.uniform(0.0, 1.0, (2 * n, 2))
    x = rng.normal(0.0, 0.01, 2 * n) + np.r_[np.zeros(n), np.full(n, offset)]
    xyz, t = np.column_stack([x, yz]), np.r_[np.zeros(n), np.full(n, 5.0)]
    normal = np.tile([1.0, 0.0, 0.0], (2 * n, 1))
    cfg = StructureRefineConfig(pairing=pairing)
    i, j = _pairs(xyz, t, cKDTree(xyz), normal, cfg, cfg.max_pair_m)
    later = t[i] > t[j]
    assert later.sum() > n / 3
    measured = float(np.mean(xyz[i[later], 0] - xyz[j[later], 0]))
    if pairing == "tangential":
        assert abs(measured - offset) < 0.001, measured
    else:
        assert measured < 0.6 * offset, measured
