"""refine_on_ground: a known shake (roll, pitch, height at 1.7-3.7 Hz) the input trajectory does not hold is recovered
from the soil the lidars see; horizontal position and heading are left alone."""

from __future__ import annotations

import numpy as np
import pytest
from trajsim import Scene, Serpentine, line_scan, rpy, spinning_sweep

from pipeline.types import Rig, SensorMount, Sweep
from stages.trajectory import refine_on_ground, se3
from stages.trajectory.config import GroundRefineConfig

T_TOP = rpy(0, 0, 0, (0.1, 0.0, 1.45))  # the demo rig's spinning lidar
T_CENTRE = rpy(0, 90, 0, (0.0, 0.0, 1.3))  # a 2-D scanner looking down, its scan line across the lane
PATH = Serpentine(lanes=2, length=5.0, spacing=2.0, speed=0.5)
RELIEF = np.array([[0.03, 2 * np.pi / 1.5, 0.3, 0.0], [0.02, 0.7, 2 * np.pi / 2.0, 1.0]])  # beds and gentle relief
PLANTS = np.array([[x, y, 0.04, 0.06] for y in (1.0, 3.0) for x in np.arange(0.3, 5.0, 0.45)])  # young plants


def _shake(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch (rad) and height (m) of the platform's shake, (K,) each."""
    roll = np.deg2rad(0.2 * np.sin(2 * np.pi * 2.3 * t) + 0.1 * np.sin(2 * np.pi * 3.7 * t + 1.0))
    pitch = np.deg2rad(0.15 * np.sin(2 * np.pi * 1.9 * t + 0.5) + 0.1 * np.sin(2 * np.pi * 3.1 * t + 2.0))
    return roll, pitch, 0.008 * np.sin(2 * np.pi * 1.7 * t + 0.3)


def _true_pose(scene: Scene):
    def pose(t):
        t = np.atleast_1d(np.asarray(t, float))
        T = PATH.T_world_base(t)
        x, y = T[:, 0, 3], T[:, 1, 3]
        roll, pitch, dz = _shake(t)
        R = np.stack([rpy(np.degrees(r), np.degrees(p), 0)[:3, :3] for r, p in zip(roll, pitch)])
        T[:, :3, :3] = T[:, :3, :3] @ R  # body roll and pitch on the heading
        T[:, 2, 3] = scene.height(x, y) + dz  # the wheels on the soil, plus the shake
        return T
    return pose


def _planar_guess(scene: Scene, t_keys: np.ndarray) -> np.ndarray:
    """What the fusion knows: the right path on the soil at 10 Hz keys, no shake."""
    T = PATH.T_world_base(t_keys)
    T[:, 2, 3] = scene.height(T[:, 0, 3], T[:, 1, 3])
    return T


class _Poses:
    def __init__(self, t: np.ndarray, T: np.ndarray) -> None:
        self.t, self.T_world_base = t, T


def _sweeps(scene: Scene, pose, duration: float, spinning: bool, scans: bool) -> list[Sweep]:
    rng = np.random.default_rng(1)
    out: list[Sweep] = []
    if spinning:
        for t0 in np.arange(0.0, duration - 0.1, 0.1):
            pts, dt = spinning_sweep(scene, pose, T_TOP, float(t0), az_step_deg=2.0, noise_m=0.015, rng=rng)
            out.append(Sweep(float(t0), "lidar_top", "cloud", pts, dt))
    if scans:
        for t0 in np.arange(0.0, duration - 0.05, 0.04):
            pts, dt = line_scan(scene, pose, T_CENTRE, float(t0), fov_deg=100.0, scan_time_s=0.01)
            pts = pts + rng.normal(0, 0.015, pts.shape) * pts / np.linalg.norm(pts, axis=1, keepdims=True)
            out.append(Sweep(float(t0), "lidar_centre", "scan", pts, dt))
    return sorted(out, key=lambda s: s.t)


def _errors(t: np.ndarray, T: np.ndarray, pose) -> tuple[float, float, float]:
    """RMS error of height (m), roll and pitch (deg) against the truth at t, after removing each one's mean."""
    G = pose(t)
    dz = T[:, 2, 3] - G[:, 2, 3]
    E = np.einsum("nji,njk->nik", G[:, :3, :3], T[:, :3, :3])  # body-frame rotation error
    rx, ry = E[:, 2, 1], E[:, 0, 2]  # small angles about body x (roll) and y (pitch)
    c = lambda x: float(np.sqrt(np.mean((x - x.mean()) ** 2)))  # noqa: E731
    return c(dz), np.degrees(c(rx)), np.degrees(c(ry))


def _rig() -> Rig:
    return Rig({"lidar_top": SensorMount("lidar_top", None, T_TOP), "lidar_centre": SensorMount("lidar_centre", None, T_CENTRE)})


@pytest.fixture(scope="module")
def scene() -> Scene:
    s = Scene(ground=True, relief=RELIEF)
    x, y, r, h = PLANTS.T
    s.spheres = np.column_stack([x, y, s.height(x, y) + h - r, r])  # standing on the soil, h tall
    return s


@pytest.fixture(scope="module")
def spinning_run(scene: Scene):
    pose = _true_pose(scene)
    duration = PATH.duration
    t_keys = np.arange(0.0, duration, 0.1)
    guess = _Poses(t_keys, _planar_guess(scene, t_keys))
    refined = refine_on_ground(_sweeps(scene, pose, duration, True, False), guess, _rig(), GroundRefineConfig())
    return pose, guess, refined


def test_the_shake_is_recovered_from_a_spinning_lidar(spinning_run) -> None:
    pose, guess, refined = spinning_run
    assert refined.report["applied"], refined.report
    inside = (refined.t > 1.0) & (refined.t < refined.t[-1] - 1.0)
    t = refined.t[inside]
    before = _errors(t, se3.interpolate(guess.t, guess.T_world_base, t), pose)
    after = _errors(t, refined.T_world_base[inside], pose)
    assert before[1] > 0.12 and before[2] > 0.1 and before[0] > 0.004  # the shake is there to be found
    assert after[1] < before[1] / 4 and after[2] < before[2] / 4, (before, after)  # roll, pitch
    assert after[0] < before[0] / 2, (before, after)  # height
    it = refined.report["iterations"]
    assert it[-1]["residual_rms_mm"] < it[0]["residual_rms_mm"] and it[-1]["cell_mad_median_mm"] < it[0]["cell_mad_median_mm"]
    # the knots are the output: denser than the keys, and horizontal position and heading untouched
    assert np.median(np.diff(refined.t)) == pytest.approx(0.025, rel=0.05)
    G = se3.interpolate(guess.t, guess.T_world_base, refined.t)
    assert np.abs(refined.T_world_base[:, :2, 3] - G[:, :2, 3]).max() < 1e-9
    assert np.abs(np.angle(np.exp(1j * (se3.yaw_of(refined.T_world_base) - se3.yaw_of(G))))).max() < 1e-4


def test_a_right_trajectory_is_left_nearly_alone(scene: Scene) -> None:
    pose = _true_pose(scene)
    duration = PATH.duration
    t_keys = np.arange(0.0, duration, 0.01)
    truth = _Poses(t_keys, pose(t_keys))
    refined = refine_on_ground(_sweeps(scene, pose, duration, True, False), truth, _rig(), GroundRefineConfig())
    assert refined.report["applied"]
    rms = refined.correction.std(axis=0)  # a constant height offset is the soil surface's gauge, not an error
    assert abs(refined.correction[:, 0].mean()) < 0.003
    assert rms[0] < 0.0015 and np.degrees(rms[1:]).max() < 0.015, rms  # the shake itself is 8 mm and 0.2-0.3 deg
    assert np.abs(refined.correction[:, 0]).max() < 0.004 and np.degrees(np.abs(refined.correction[:, 1:]).max()) < 0.06


def test_too_few_points_leave_the_trajectory_as_it_is() -> None:
    t = np.arange(0.0, 2.0, 0.1)
    T = se3.pose2(t, np.zeros_like(t), np.zeros_like(t))
    sweeps = [Sweep(0.5, "lidar_top", "cloud", np.array([[3.0, 0.0, -1.45]] * 10), None)]
    refined = refine_on_ground(sweeps, _Poses(t, T), _rig(), GroundRefineConfig())
    assert not refined.report["applied"] and "min_points" in refined.report["reason"]
    np.testing.assert_array_equal(refined.T_world_base, T)
