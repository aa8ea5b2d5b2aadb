"""SE(3) helpers, deskew and the config of stages.trajectory: exact known answers."""

from __future__ import annotations

import numpy as np
import pytest
from trajruns import T_BASE_LIDAR
from kiss_icp.preprocess import Preprocessor
from pydantic import ValidationError
from scipy.linalg import expm
from trajsim import Serpentine, farm_scene, spinning_sweep

from pipeline.errors import ConfigError, InputError
from stages.trajectory import TrajectoryConfig, deskew, kiss_config, se3, sweep_motion


def test_se3_exp_log_and_interpolation() -> None:
    rng = np.random.default_rng(0)
    xi = rng.normal(0, 1, (200, 6))
    xi[:, 3:] *= 0.5
    T = se3.se3_exp(xi)
    hat = np.zeros((200, 4, 4))
    hat[:, :3, :3], hat[:, :3, 3] = se3.hat(xi[:, 3:]), xi[:, :3]
    assert np.abs(T - np.stack([expm(h) for h in hat])).max() < 1e-12
    ok = np.linalg.norm(xi[:, 3:], axis=1) < 3.0
    assert np.abs(se3.se3_log(T[ok]) - xi[ok]).max() < 1e-10
    assert np.abs(se3.inv(T) @ T - np.eye(4)).max() < 1e-12
    # interpolation follows the screw: half-way is exp(xi / 2)
    mid = se3.interpolate(np.array([0.0, 2.0]), np.stack([np.eye(4), T[0]]), np.array([1.0]))[0]
    assert np.abs(mid - se3.se3_exp(xi[:1] / 2)[0]).max() < 1e-12
    with pytest.raises(InputError, match="outside the trajectory"):
        se3.interpolate(np.array([0.0, 1.0]), np.stack([np.eye(4)] * 2), np.array([1.5]))


def test_deskew_restores_a_sweep_taken_in_motion() -> None:
    """A sweep fired during a 1 m/s, 1 rad/s turn, deskewed with the constant velocity of the trajectory."""
    path = Serpentine(lanes=2, length=1.0, spacing=2.0, speed=1.0)
    scene = farm_scene()
    t0 = 1.3  # in the U-turn
    pts, dt = spinning_sweep(scene, path.T_world_base, T_BASE_LIDAR, t0)
    T_fire = path.T_world_base(t0 + dt) @ T_BASE_LIDAR
    truth = se3.transform(se3.inv(path.T_world_base(np.array([t0]))[0] @ T_BASE_LIDAR), se3.transform(T_fire, pts))
    grid = np.linspace(t0 - 0.5, t0 + 0.5, 21)
    motion = sweep_motion(grid, path.T_world_base(grid) @ T_BASE_LIDAR, t0, t0 + 0.1)
    assert np.allclose(motion, [1.0, 0.2, 0, 0, 0, 1.0], atol=1e-9)  # 1 m/s + 1 rad/s x 0.2 m lever, yaw 1 rad/s
    raw = np.linalg.norm(pts - truth, axis=1)
    fixed = np.linalg.norm(deskew(pts, dt, motion) - truth, axis=1)
    print(f"\ndeskew: raw error median {np.median(raw):.3f} m, max {raw.max():.3f} m; deskewed max {fixed.max():.1e} m")
    assert raw.max() > 0.5 and fixed.max() < 1e-9


def test_deskew_matches_kiss_icp_preprocessor() -> None:
    """kiss-icp's own deskew (normalised times, last delta over the sweep, referenced to the end) = deskew()."""
    rng = np.random.default_rng(3)
    pts = rng.uniform(-10, 10, (500, 3))
    dt = np.sort(rng.uniform(0, 0.1, 500))
    delta = se3.se3_exp(np.array([[0.1, 0.02, 0.0, 0.0, 0.01, 0.1]]))[0]  # the sensor's motion over the sweep
    kiss = Preprocessor(max_range=100.0, min_range=0.0, deskew=True, max_num_threads=1).preprocess(pts, dt, delta)
    span = dt.max() - dt.min()
    ours = deskew(pts, dt - dt.max(), se3.se3_log(delta[None])[0] / span)
    assert np.abs(kiss - ours).max() < 1e-9


def test_config_passes_kiss_icp_options_through() -> None:
    cfg = TrajectoryConfig(kiss_icp={"data": {"max_range": 40.0}})
    kc = kiss_config(cfg.kiss_icp)
    assert kc.mapping.voxel_size == pytest.approx(0.4)  # kiss-icp's load_config default: max_range / 100
    with pytest.raises(ValidationError, match="unknown kiss-icp key 'data.max_rnge'"):
        TrajectoryConfig(kiss_icp={"data": {"max_rnge": 40.0}})
    with pytest.raises(ValidationError, match="kiss_icp.registration.max_num_iterations"):
        TrajectoryConfig(kiss_icp={"registration": {"max_num_iterations": "many"}})
    with pytest.raises(ConfigError, match="unknown kiss-icp key 'mapping.voxel'"):
        kiss_config({"mapping": {"voxel": 1.0}})
    with pytest.raises(ValidationError, match="extra"):
        TrajectoryConfig(fusion={"gnss_sigma": 2.0})


def test_kiss_icp_environment_is_not_read(monkeypatch: pytest.MonkeyPatch) -> None:
    """KISSConfig is a pydantic BaseSettings: KISS_ICP_* variables would change a run behind the config's back."""
    monkeypatch.setenv("KISS_ICP_OUT_DIR", "elsewhere")
    assert kiss_config({}).out_dir == "results"
