"""crisp_scale: a trajectory whose positions are 1.3 % short (a camera map at the wheel odometry's scale) smears
every plant the spinning lidar sees from behind and ahead; the scale at which the map is crispest is the metric one.
Lanes placed too close together double the row seen from both; the scale across the lanes at which it is crispest
is the metric one too. A bare field (nothing above the soil) cannot tell, and says so."""

from __future__ import annotations

import numpy as np
import pytest
from trajsim import Scene, Serpentine, rpy, spinning_sweep

from pipeline.types import Rig, SensorMount, Sweep
from stages.trajectory import fuse_trajectory, se3
from stages.trajectory.camera import camera_base_trajectory, keys_with_keyframes
from stages.trajectory.config import ScaleConfig, TrajectoryConfig
from stages.trajectory.scale import ScaleEstimate, crisp_lanes, crisp_scale, lane_axis, occupancy

T_TOP = rpy(0, 0, 0, (0.1, 0.0, 1.45))  # the demo rig's spinning lidar
PATH = Serpentine(lanes=2, length=8.0, spacing=2.0, speed=0.8)
SHORT = 0.987  # the camera map's scale: 1.3 % short


class _Poses:
    def __init__(self, t: np.ndarray, T: np.ndarray) -> None:
        self.t, self.T_world_base = t, T


def _scaled(T: np.ndarray, s: float) -> np.ndarray:
    out = T.copy()
    c = T[:, :3, 3].mean(axis=0)
    out[:, :3, 3] = c + s * (T[:, :3, 3] - c)
    return out


def _squeezed(T: np.ndarray, across: float) -> np.ndarray:
    """Positions scaled by `across` along y (across the lanes) about their centre."""
    out = T.copy()
    c = T[:, 1, 3].mean()
    out[:, 1, 3] = c + across * (T[:, 1, 3] - c)
    return out


def _sweeps(scene: Scene) -> list[Sweep]:
    rng = np.random.default_rng(2)
    return [Sweep(float(t0), "lidar_top", "cloud",
                  *spinning_sweep(scene, PATH.T_world_base, T_TOP, float(t0), az_step_deg=1.0, noise_m=0.01, rng=rng))
            for t0 in np.arange(0.0, PATH.duration - 0.1, 0.1)]


def _rig() -> Rig:
    return Rig({"lidar_top": SensorMount("lidar_top", None, T_TOP)})


@pytest.fixture(scope="module")
def field() -> Scene:
    plants = [[x, y, 0.08, 0.08] for y in (-1.0, 1.0, 3.0) for x in np.arange(0.4, 8.0, 0.5)]  # young plants
    posts = [[x, y, 0.05, 1.2] for y in (-2.0, 4.0) for x in (0.0, 4.0, 8.0)]
    return Scene(ground=True, posts=np.array(posts, float), spheres=np.array(plants, float))


@pytest.fixture(scope="module")
def sweeps(field: Scene) -> list[Sweep]:
    return _sweeps(field)


def test_the_metric_scale_is_where_the_lidar_map_is_crispest(sweeps: list[Sweep]) -> None:
    t = np.arange(0.0, PATH.duration, 0.05)
    short = _Poses(t, _scaled(PATH.T_world_base(t), SHORT))
    est = crisp_scale(sweeps, short, _rig(), ScaleConfig(min_structure_points=2000), max_change=0.05)
    # 1 cm range noise pulls the crispest scale about 0.1 % low (noise-free: 1.00000 on the truth); the error left
    # is a tenth of the camera map's
    assert est.scale == pytest.approx(1 / SHORT, abs=0.0015), est.report
    assert est.report["contrast"] > 0.02 and est.report["n_structure"] >= 2000
    right = crisp_scale(sweeps, _Poses(t, PATH.T_world_base(t)), _rig(), ScaleConfig(min_structure_points=2000),
                        max_change=0.05)
    assert right.scale == pytest.approx(1.0, abs=0.0015), right.report


def test_lanes_too_close_together_are_moved_apart_by_the_scale_across_them(sweeps: list[Sweep]) -> None:
    """The two lanes 1 % closer than they are (2 cm over 2 m): the row between them doubled. The scale across the
    lanes at which the map is crispest is 1 / 0.99, and applied it puts the lanes back; the truth gives 1."""
    t = np.arange(0.0, PATH.duration, 0.05)
    squeezed = _squeezed(PATH.T_world_base(t), 0.99)
    centre = squeezed[:, :3, 3].mean(axis=0)
    est = crisp_lanes(sweeps, _Poses(t, squeezed), _rig(), ScaleConfig(min_structure_points=2000, bend=False),
                      max_change=0.05, centre=centre)
    assert est.across_axis is not None and abs(est.across_axis[1]) == pytest.approx(1.0, abs=1e-3), est.report
    assert est.across == pytest.approx(1 / 0.99, abs=0.002), est.report
    assert est.report["across"]["rounds"][0]["contrast"] > 0.02 and est.bend is None and "bend" not in est.report
    back = est.applied(squeezed, centre)
    assert np.abs(back[:, :3, 3] - PATH.T_world_base(t)[:, :3, 3]).max() < 0.004  # 2 m apart again (within 2 mm/m)
    assert np.allclose(back[:, :3, :3], squeezed[:, :3, :3])  # headings untouched
    truth = PATH.T_world_base(t)
    right = crisp_lanes(sweeps, _Poses(t, truth), _rig(), ScaleConfig(min_structure_points=2000),
                        max_change=0.05, centre=truth[:, :3, 3].mean(axis=0))
    assert right.across == pytest.approx(1.0, abs=0.002), right.report
    assert right.bend == pytest.approx(0.0, abs=2e-4), right.report  # straight lanes stay straight


def test_a_bent_map_is_straightened_by_the_bend_at_which_it_is_crispest(sweeps: list[Sweep]) -> None:
    """The lanes bent by 1.5e-3 rad/m (heading 0.34 deg off at the lane ends, the positions following it: 12 mm
    across there): consistent at short range, smeared across a plant seen from ahead and beside. The bend found
    undoes it, and the poses come back to the truth."""
    t = np.arange(0.0, PATH.duration, 0.05)
    truth = PATH.T_world_base(t)
    centre = truth[:, :3, 3].mean(axis=0)
    bent = ScaleEstimate(1.0, {}, None, (0.0, 1.0), 1.5e-3).applied(truth, centre)
    assert np.abs(bent[:, 1, 3] - truth[:, 1, 3]).max() > 0.01
    est = crisp_lanes(sweeps, _Poses(t, bent), _rig(), ScaleConfig(min_structure_points=2000), max_change=0.05,
                      centre=centre)
    assert est.bend == pytest.approx(-1.5e-3, abs=3e-4), est.report
    assert est.across == pytest.approx(1.0, abs=0.002), est.report
    back = est.applied(bent, centre)
    assert np.abs(back[:, :3, 3] - truth[:, :3, 3]).max() < 0.004
    yaw = np.arctan2(back[:, 1, 0], back[:, 0, 0]) - np.arctan2(truth[:, 1, 0], truth[:, 0, 0])
    assert np.degrees(np.abs(np.angle(np.exp(1j * yaw)))).max() < 0.1


def test_a_single_lane_has_no_lever_across() -> None:
    """One straight lane: scaling across it moves nothing, so the curve is flat and the scale is left alone."""
    t = np.arange(0.0, 8.0 / PATH.speed, 0.05)  # the first lane only
    scene = Scene(ground=True, spheres=np.array([[x, y, 0.08, 0.08] for y in (-1.0, 1.0) for x in np.arange(0.4, 8.0, 0.5)]))
    rng = np.random.default_rng(3)
    sweeps = [Sweep(float(t0), "lidar_top", "cloud",
                    *spinning_sweep(scene, PATH.T_world_base, T_TOP, float(t0), az_step_deg=1.0, noise_m=0.01, rng=rng))
              for t0 in np.arange(0.0, t[-1] - 0.1, 0.1)]
    T = PATH.T_world_base(t)
    est = crisp_lanes(sweeps, _Poses(t, T), _rig(), ScaleConfig(min_structure_points=100, bend=False),
                      max_change=0.05, centre=T[:, :3, 3].mean(axis=0))
    assert est.across is None and all("reason" in r for r in est.report["across"]["rounds"]), est.report
    assert np.allclose(est.applied(T, T[:, :3, 3].mean(axis=0)), T)


def test_the_lane_axis_is_across_the_travel_whichever_way_a_lane_is_driven() -> None:
    xy = PATH.T_world_base(np.arange(0.0, PATH.duration, 0.1))[:, :2, 3]
    assert np.abs(lane_axis(xy)) == pytest.approx([0.0, 1.0], abs=0.01)
    turned = xy @ np.array([[np.cos(0.5), np.sin(0.5)], [-np.sin(0.5), np.cos(0.5)]])  # the field turned 0.5 rad
    axis = lane_axis(turned)
    assert abs(axis @ np.array([np.cos(0.5), np.sin(0.5)])) < 0.01  # still perpendicular to the lanes


def test_a_bare_field_leaves_the_scale_alone() -> None:
    t = np.arange(0.0, PATH.duration, 0.05)
    bare = _sweeps(Scene(ground=True))
    est = crisp_scale(bare, _Poses(t, _scaled(PATH.T_world_base(t), SHORT)), _rig(), ScaleConfig(), max_change=0.05)
    assert est.scale is None and "structure points" in est.report["reason"], est.report


def test_the_given_camera_scale_rescales_the_anchors_about_their_centre() -> None:
    """fuse_trajectory(camera_scale=s): the anchored trajectory is the camera map's, its positions scaled by s about
    the anchors' centre, which the report gives (pipeline.steps.lidar.camera_to_lidar reads it back)."""
    T_base_cam = rpy(-90, 0, -90, (0.2, 0.0, 1.0))
    t_kf = np.arange(0.0, PATH.duration, 0.5)
    T_kf = _scaled(PATH.T_world_base(t_kf), SHORT)
    camera = camera_base_trajectory(t_kf, T_kf @ T_base_cam, T_base_cam)
    keys = keys_with_keyframes(np.arange(0.0, PATH.duration, 0.1), camera.t)
    fused = fuse_trajectory(keys, TrajectoryConfig(), camera=camera, camera_scale=1 / SHORT)
    assert fused.report["camera_anchored"] and fused.report["camera_scale_applied"] == pytest.approx(1 / SHORT)
    c = np.asarray(fused.report["camera_scale_centre"])
    at_kf = se3.interpolate(fused.t, fused.T_world_base, t_kf)[:, :3, 3]
    expected = c + (T_kf[:, :3, 3] - c) / SHORT
    assert np.abs(at_kf - expected).max() < 0.005
    assert np.abs(at_kf - PATH.T_world_base(t_kf)[:, :3, 3]).max() < 0.005  # metric again: the truth


def test_occupancy_counts_the_distinct_voxels() -> None:
    """occupancy counts on sorted keys: the same as the voxels np.unique finds, for each grid offset."""
    rng = np.random.default_rng(5)
    x = np.round(rng.uniform(-1.0, 1.0, (5000, 3)), 2)  # on a 1 cm lattice: many points share a 2 cm voxel
    offset = rng.normal(0.0, 1.0, x.shape)
    for scale in (1.0, 1.003):
        y = (x + (scale - 1.0) * offset) / 0.02
        expected = sum(len(np.unique(np.floor(y + s).astype(np.int64), axis=0)) for s in (0.0, 0.5)) / 2.0
        assert occupancy(x, offset, scale, 0.02) == expected
