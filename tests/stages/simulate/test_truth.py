"""Ground truth agrees with what the sensors saw: geometry, growth, GNSS noise, odometry drift."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from pipeline.geodesy import LocalFrame
from sim_io import DATES, Truth, floats, mounts, nmea_fixes, short_config, table
from stages.simulate.field import Terrain, build_scene
from stages.simulate.gnss import nmea_log
from stages.simulate.survey import Context


def _plants(survey: Path) -> dict[str, tuple[float, float, float, float]]:
    t = table(survey / "ground_truth" / "plants.csv")
    return {p: tuple(float(t[k][i]) for k in ("x", "y", "radius_m", "height_m")) for i, p in enumerate(t["plant_id"])}


def test_plants_csv_is_the_mesh() -> None:
    """Cast rays straight down over every plant: the top is at height_m, the reach at radius_m."""
    cfg = short_config()
    scene = build_scene(cfg, DATES[1])
    for plant, mesh in list(zip(scene.plants, scene.meshes))[::7]:
        g = np.arange(-mesh.radius_m - 0.02, mesh.radius_m + 0.02, 0.003)
        gx, gy = np.meshgrid(plant.x + g, plant.y + g)
        o = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, 3.0)], 1)
        rays = np.concatenate([o, np.tile([0.0, 0.0, -1.0], (len(o), 1))], 1).astype(np.float32)
        t, prim, _ = scene.cast(rays)
        mine = np.isfinite(t) & (scene.plant_index[np.where(np.isfinite(t), prim, 0)] == scene.plants.index(plant))
        base = scene.terrain.height(np.array([plant.x]), np.array([plant.y]))[0]
        top = 3.0 - t[mine].min() - base
        reach = np.hypot(o[mine, 0] - plant.x, o[mine, 1] - plant.y).max()
        assert abs(top - mesh.height_m) < 0.01, plant.plant_id
        assert mesh.radius_m - 0.015 < reach <= mesh.radius_m + 0.003, plant.plant_id


def _scan_points(survey: Path) -> dict[str, np.ndarray]:
    """Pushbroom returns in field ENU, per scanner, from the GT trajectory and rig.yaml.

    Only beams within ~50 degrees of the vertical (range < 2 m): grazing beams slip through sparse bean plants.
    """
    truth, rig = Truth(survey), mounts(survey)
    out: dict[str, list[np.ndarray]] = {}
    with AnyReader([survey / "lidar" / "sensors.bag"], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as r:
        scans = [c for c in r.connections if c.msgtype.endswith("LaserScan")]
        for con, stamp, raw in r.messages(connections=scans):
            m = r.deserialize(raw, con.msgtype)
            rng = np.asarray(m.ranges, np.float64)
            a = m.angle_min + m.angle_increment * np.arange(len(rng))
            ok = np.isfinite(rng) & (rng < 2.0)
            p, R = truth.at(stamp * 1e-9 + m.time_increment * np.arange(len(rng))[ok])
            Rs, ts = rig[m.header.frame_id]
            local = np.stack([np.cos(a[ok]) * rng[ok], np.sin(a[ok]) * rng[ok], np.zeros(ok.sum())], 1)
            body = local @ Rs.T + ts
            out.setdefault(m.header.frame_id, []).append(p + np.einsum("nij,nj->ni", R, body))
    return {k: np.concatenate(v) for k, v in out.items()}


def test_lidar_sees_the_true_ground_and_plants(season: list[Path]) -> None:
    terrain = Terrain(short_config())
    for survey in season:
        pts = _scan_points(survey)
        plants = _plants(survey)
        allp = np.concatenate(list(pts.values()))
        centres = np.array([v[:2] for v in plants.values()])
        # ground: away from every plant the returns lie on the terrain (range noise 1.5 cm)
        d = np.min(np.linalg.norm(allp[:, None, :2] - centres[None], axis=2), axis=1)
        bare = allp[d > 0.4]
        dz = bare[:, 2] - terrain.height(bare[:, 0], bare[:, 1])
        assert len(bare) > 5000 and np.median(np.abs(dz)) < 0.012
        # plants: the returns near a plant reach its true height, and never far above it
        seen = 0
        x_lo, x_hi = np.percentile(allp[:, 0], [1, 99])
        for pid, (x, y, r, h) in plants.items():
            near = allp[np.hypot(allp[:, 0] - x, allp[:, 1] - y) < r]
            if len(near) < 30 or not x_lo < x - r < x + r < x_hi:  # only plants swept over whole
                continue
            seen += 1
            z = near[:, 2] - terrain.height(np.array([x]), np.array([y]))[0]
            assert h - 0.03 < np.max(z) < h + 0.06, pid
            assert np.percentile(z, 50) < h, pid
        assert seen >= 2


def test_spinning_lidar_is_deskewable(survey: Path) -> None:
    """Each point re-placed with the pose at its own time t lands on the terrain."""
    terrain, truth, (Rs, ts) = Terrain(short_config()), Truth(survey), mounts(survey)["lidar_top"]
    centres = np.array([v[:2] for v in _plants(survey).values()])
    errs = []
    with AnyReader([survey / "lidar" / "sensors.bag"], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as r:
        con = [c for c in r.connections if c.topic == "/lidar/top/points"]
        for i, (_, stamp, raw) in enumerate(r.messages(connections=con)):
            if i % 10:
                continue
            m = r.deserialize(raw, "sensor_msgs/msg/PointCloud2")
            pts = np.frombuffer(m.data, "<f4").reshape(-1, 4).astype(np.float64)
            p, R = truth.at(stamp * 1e-9 + pts[:, 3])
            w = p + np.einsum("nij,nj->ni", R, pts[:, :3] @ Rs.T + ts)
            w = w[np.linalg.norm(pts[:, :3], axis=1) < 12]
            far = np.min(np.linalg.norm(w[:, None, :2] - centres[None], axis=2), axis=1) > 0.4
            ground = w[far]
            errs.append(ground[:, 2] - terrain.height(ground[:, 0], ground[:, 1]))
    e = np.concatenate(errs)
    assert len(e) > 2000 and np.median(np.abs(e)) < 0.012


def test_growth_between_dates(season: list[Path]) -> None:
    a, b = _plants(season[0]), _plants(season[1])
    common = sorted(set(a) & set(b))
    assert len(common) > 60
    assert all(b[p][2] > a[p][2] and b[p][3] > a[p][3] for p in common)
    assert np.mean([b[p][2] for p in common]) > 2 * np.mean([a[p][2] for p in common])
    assert set(a) - set(b), "some plants died"
    assert set(b) - set(a), "some spots were replanted (new ids)"
    assert all(abs(a[p][0] - b[p][0]) < 1e-9 for p in common), "plants do not move"


def test_gnss_rtk_noise_and_outages(survey: Path, field) -> None:
    o = field.origin
    frame = LocalFrame(o.lat, o.lon, o.alt)
    fix = nmea_fixes(survey, frame, DATES[0])
    p, R = Truth(survey).at(fix["t"])
    true = p + np.einsum("nij,j->ni", R, mounts(survey)["gnss"][1])
    err = fix["enu"] - true
    fixed = fix["quality"] == 4
    assert fixed.sum() >= 15 and np.all(np.isin(fix["quality"], [4, 5]))
    sd = err[fixed, :2].std(axis=0)
    assert np.all((0.012 < sd) & (sd < 0.03)) and np.all(np.abs(err[fixed, :2].mean(axis=0)) < 0.015)
    assert np.max(np.diff(fix["t"])) > 0.9, "an outage leaves a gap"
    assert np.all(np.abs(err[~fixed, :2]) < 1.5)  # RTK float after the outage: decimetres


def test_gnss_standard_noise_is_a_slow_bias_plus_white(field) -> None:
    cfg = short_config(duration_s=300.0, gnss_noise="standard", gnss_dropouts=0)
    ctx = Context(cfg, field, DATES[0])
    o = field.origin
    log = nmea_log(cfg, ctx.traj, ctx.mounts["gnss"], LocalFrame(o.lat, o.lon, o.alt), ctx.start_utc, ctx.key)
    e = log.enu_error[:, :2]
    white = np.diff(e, axis=0).std(axis=0) / np.sqrt(2)
    assert np.all((0.2 < white) & (white < 0.4))
    assert 0.3 < np.sqrt(np.mean(e**2)) < 4.0
    lag = 5 * int(cfg.gnss_rate_hz)  # 5 s apart the error is still mostly the same bias
    assert np.corrcoef(e[:-lag, 0], e[lag:, 0])[0, 1] > 0.6


def test_trajectory_and_odometry(survey: Path) -> None:
    t, x, y, z = floats(survey / "ground_truth" / "trajectory.csv", "t", "x", "y", "z")
    q = np.stack(floats(survey / "ground_truth" / "trajectory.csv", "qw", "qx", "qy", "qz"), 1)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-7)
    assert np.allclose(np.diff(t), 0.01, atol=1e-5)
    v = np.hypot(np.diff(x), np.diff(y)) / np.diff(t)
    assert v[:90].max() < 1e-9 and 0.25 < v[-200:].mean() < 0.31  # stands 1 s, then ~1 km/h
    ot, ox, oy, oyaw = floats(survey / "odometry.csv", "t", "x", "y", "yaw_rad")
    assert np.allclose(np.diff(ot), 0.02, atol=1e-5) and ox[0] == oy[0] == oyaw[0] == 0.0
    true_len, odo_len = np.sum(np.hypot(np.diff(x), np.diff(y))), np.sum(np.hypot(np.diff(ox), np.diff(oy)))
    assert abs(odo_len / true_len - 1) < 0.06 and abs(odo_len - true_len) > 1e-4  # drifts, not wildly
