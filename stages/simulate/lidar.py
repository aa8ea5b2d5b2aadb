"""The lidars: a 16-beam spinning lidar and three 2-D pushbroom scanners.

Seed 001 §2.3 builds its G-PC and L-PC from three 2-D lidars swept over the
row by the platform's motion (its Gazebo world includes "a pushbroom lidar",
§2.4); ARCHITECTURE.md also wants a spinning lidar for odometry. Every ray is
cast from the pose at its own firing time, so motion during a revolution (or
a scan) is in the data exactly as a real sensor records it; points are in the
sensor frame at their firing time, as drivers publish them (not de-skewed).

Bag size: a revolution keeps only rays that hit within range (the ground
ring and what stands on it); at the default 1 degree azimuth step that is
~2-3 k points x 16 bytes per revolution.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stages.simulate.config import SimulateConfig
from stages.simulate.field import POST, ROOF, SOIL, WALL, Scene
from stages.simulate.path import Trajectory
from stages.simulate.rig import Mount

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
RANGE_MIN = 0.3  # m: nearer returns (the platform itself) are dropped, as drivers do
SCAN_RANGE_MAX = 20.0  # m, a SICK LMS111
REFLECTIVITY = {SOIL: 0.25, WALL: 0.45, ROOF: 0.6, POST: 0.85}  # plants (others): 0.7 in the near infrared


@dataclass(frozen=True, eq=False)
class Sweep:
    """One revolution of the spinning lidar."""

    t: float  # start of the revolution, seconds from survey start
    xyz: F32  # (N, 3) sensor frame at each point's firing time
    dt: F32  # (N,) seconds since the start of the revolution


@dataclass(frozen=True, eq=False)
class Scan:
    """One 2-D scan of a pushbroom lidar."""

    t: float  # time of the first beam
    sensor: str  # rig name, e.g. lidar_left
    ranges: F32  # (B,) metres, inf where nothing came back
    intensities: F32  # (B,)


def _cast(scene: Scene, origins: F64, dirs: F64) -> tuple[F32, NDArray[np.uint32], F32]:
    rays = np.concatenate([origins, dirs], 1).astype(np.float32)
    return scene.cast(rays)


class SpinningLidar:
    """A 16-beam lidar spinning counter-clockwise (seen from above), one PointCloud2 per revolution."""

    def __init__(self, config: SimulateConfig, mount: Mount, scene: Scene) -> None:
        self.cfg, self.mount, self.scene = config, mount, scene
        self.n_cols = int(round(360.0 / config.lidar_top_h_res_deg))
        el = np.deg2rad(np.linspace(*config.lidar_top_fov_deg, config.lidar_top_beams))  # (B,)
        az = 2 * np.pi * np.arange(self.n_cols) / self.n_cols  # (C,)
        self.dirs = np.stack([np.cos(el)[None, :] * np.cos(az)[:, None], np.cos(el)[None, :] * np.sin(az)[:, None],
                              np.broadcast_to(np.sin(el)[None, :], (self.n_cols, len(el)))], -1)  # (C, B, 3)
        self.col_dt = np.arange(self.n_cols) / (self.n_cols * config.lidar_top_rate_hz)  # (C,)

    def _cast_from(self, p_col: F64, R_col: F64, rng: np.random.Generator) -> tuple[F32, NDArray[np.bool_]]:
        """Ranges (C*B,) with noise and their validity, columns cast from per-column poses (C, 3), (C, 3, 3)."""
        R_ws = R_col @ self.mount.R  # (C, 3, 3)
        origin = p_col + np.einsum("cij,j->ci", R_col, self.mount.t)  # (C, 3)
        d_w = np.einsum("cij,cbj->cbi", R_ws, self.dirs).reshape(-1, 3)
        o = np.repeat(origin, self.dirs.shape[1], axis=0)
        t, _, _ = _cast(self.scene, o, d_w)
        r = t + rng.normal(0.0, self.cfg.lidar_range_noise_m, t.shape).astype(np.float32)
        ok = np.isfinite(t) & (t < self.cfg.lidar_range_max_m) & (r > RANGE_MIN)
        return np.where(ok, r, 0.0).astype(np.float32), ok

    def sweep(self, traj: Trajectory, t0: float, rng: np.random.Generator) -> Sweep:
        """The revolution starting at t0: each column cast from the pose at its own time."""
        p, R = traj.at(t0 + self.col_dt)
        r, ok = self._cast_from(p, R, rng)
        xyz = (self.dirs.reshape(-1, 3) * r[:, None])[ok].astype(np.float32)
        dt = np.repeat(self.col_dt, self.dirs.shape[1])[ok].astype(np.float32)
        return Sweep(t0, xyz, dt)

    def static_sweep(self, p_base: F64, R_base: F64, rng: np.random.Generator) -> F32:
        """A revolution (N, 3) in the sensor frame from a standing platform (query sweeps)."""
        p = np.broadcast_to(p_base, (self.n_cols, 3))
        R = np.broadcast_to(R_base, (self.n_cols, 3, 3))
        r, ok = self._cast_from(p, R, rng)
        return (self.dirs.reshape(-1, 3) * r[:, None])[ok].astype(np.float32)


class Pushbroom:
    """The three 2-D scanners: beams in each sensor's x-y plane, x at the centre of the field of view."""

    def __init__(self, config: SimulateConfig, mounts: list[Mount], scene: Scene) -> None:
        self.cfg, self.mounts, self.scene = config, mounts, scene
        half = np.deg2rad(config.pushbroom_fov_deg) / 2
        self.inc = np.deg2rad(config.pushbroom_res_deg)
        self.n_beams = int(round(2 * half / self.inc)) + 1
        self.angle_min = -half
        self.angle_max = self.angle_min + (self.n_beams - 1) * self.inc
        a = self.angle_min + self.inc * np.arange(self.n_beams)
        self.dirs = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1)  # (B, 3)
        self.scan_time = 1.0 / config.pushbroom_rate_hz
        # the mirror turns a full circle per scan: a beam every scan_time / (360 deg / step)
        self.time_increment = self.scan_time * config.pushbroom_res_deg / 360.0

    def scans(self, traj: Trajectory, times: F64, rng: np.random.Generator) -> Iterator[Scan]:
        """Scans of every scanner at the given start times (K,), time ordered per start time."""
        if len(times) == 0:
            return
        beam_dt = self.time_increment * np.arange(self.n_beams)
        tt = (times[:, None] + beam_dt[None, :]).ravel()  # (K*B,)
        p, R = traj.at(tt)
        per_sensor = []
        for m in self.mounts:
            origin = p + np.einsum("nij,j->ni", R, m.t)
            d = np.einsum("nij,nj->ni", R @ m.R, np.tile(self.dirs, (len(times), 1)))
            t, prim, normal = _cast(self.scene, origin, d)
            r = t + rng.normal(0.0, self.cfg.lidar_range_noise_m, t.shape).astype(np.float32)
            ok = np.isfinite(t) & (t < SCAN_RANGE_MAX) & (r > RANGE_MIN)
            mat = self.scene.material[np.where(ok, prim, 0)]
            refl = np.full(len(t), 0.7, np.float32)
            for k, v in REFLECTIVITY.items():
                refl[mat == k] = v
            cos_i = np.abs(np.sum(normal * d.astype(np.float32), 1))
            inten = np.where(ok, 1000.0 * refl * (0.3 + 0.7 * cos_i), 0.0).astype(np.float32)
            per_sensor.append((np.where(ok, r, np.inf).astype(np.float32).reshape(len(times), -1),
                               inten.reshape(len(times), -1)))
        for k, t0 in enumerate(times):
            for m, (ranges, inten) in zip(self.mounts, per_sensor):
                yield Scan(float(t0), m.name, ranges[k], inten[k])


def pcd_bytes(xyz: F32) -> bytes:
    """A binary PCD v0.7 (x y z float32) of points (N, 3)."""
    n = len(xyz)
    head = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
            f"COUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n")
    return head.encode("ascii") + np.ascontiguousarray(xyz, dtype="<f4").tobytes()
