"""Analytic scenes, a serpentine drive and lidars with per-point firing times: known answers for the trajectory tests.

Scenes are unions of a ground plane, vertical posts (capped cylinders),
axis-aligned boxes and spheres (plant blobs); rays are intersected in closed
form, so a test knows each point's true surface and each pose exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from stages.trajectory import se3

F64 = NDArray[np.float64]
INF = np.inf


@dataclass
class Scene:
    ground: bool = True
    posts: F64 = field(default_factory=lambda: np.zeros((0, 4)))  # (P, 4) x, y, radius, height
    boxes: F64 = field(default_factory=lambda: np.zeros((0, 6)))  # (B, 6) xmin, ymin, zmin, xmax, ymax, zmax
    spheres: F64 = field(default_factory=lambda: np.zeros((0, 4)))  # (S, 4) x, y, z, radius
    relief: F64 = field(default_factory=lambda: np.zeros((0, 4)))  # (R, 4) amplitude, kx, ky, phase: z = sum A sin(kx x + ky y + phase)

    def height(self, x: F64, y: F64) -> F64:
        """Ground height (N,) at x, y (N,): soil micro-relief (ridges, furrows); 0 for flat ground."""
        z = np.zeros_like(x)
        for a, kx, ky, ph in self.relief:
            z += a * np.sin(kx * x + ky * y + ph)
        return z

    def _ground(self, o: F64, d: F64) -> F64:
        """First hit (N,) of rays with the ground z = height(x, y): march, then bisect the bracketing step."""
        if not len(self.relief):
            with np.errstate(divide="ignore", invalid="ignore"):
                tg = np.where(d[:, 2] < -1e-9, -o[:, 2] / d[:, 2], INF)
            return np.where(tg > 0, tg, INF)
        f = lambda t: o[:, 2] + t * d[:, 2] - self.height(o[:, 0] + t * d[:, 0], o[:, 1] + t * d[:, 1])  # noqa: E731
        amax = float(np.abs(self.relief[:, 0]).sum())
        down = d[:, 2] < -1e-9
        dz = np.where(down, -d[:, 2], 1.0)
        t0, t1 = np.maximum((o[:, 2] - amax) / dz, 0.0), (o[:, 2] + amax) / dz  # the hit lies between
        n = 24
        lo, hi, found = t0.copy(), t1.copy(), np.zeros(len(o), bool)
        prev = f(t0)
        for i in range(1, n + 1):
            ti = t0 + (t1 - t0) * i / n
            cur = f(ti)
            hit = down & ~found & (cur <= 0) & (prev > 0)
            lo[hit], hi[hit], found = (t0 + (t1 - t0) * (i - 1) / n)[hit], ti[hit], found | hit
            prev = cur
        for _ in range(25):
            mid = (lo + hi) / 2
            above = f(mid) > 0
            lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
        return np.where(found, (lo + hi) / 2, INF)

    def cast(self, o: F64, d: F64) -> F64:
        """Distance (N,) along unit rays o + t d (N, 3) to the first hit, inf where none.

        Rays are tested only against the objects within their azimuth (a cone round each object's
        bounding circle seen from the rays' origins), which keeps a sweep at a few milliseconds.
        """
        t = np.full(o.shape[0], INF)
        if self.ground:
            t = np.minimum(t, self._ground(o, d))
        if len(self.spheres):
            n, k = _pairs(o, d, self.spheres[:, :2], self.spheres[:, 3])
            oc = o[n] - self.spheres[k, :3]
            b = np.einsum("nj,nj->n", d[n], oc)
            disc = b * b - (np.einsum("nj,nj->n", oc, oc) - self.spheres[k, 3] ** 2)
            ts = np.where(disc > 0, -b - np.sqrt(np.maximum(disc, 0)), INF)
            np.minimum.at(t, n, np.where(ts > 0, ts, INF))
        if len(self.posts):
            n, k = _pairs(o, d, self.posts[:, :2], self.posts[:, 2])
            np.minimum.at(t, n, self._posts(o[n], d[n], self.posts[k]))
        if len(self.boxes):
            c = (self.boxes[:, :2] + self.boxes[:, 3:5]) / 2
            n, k = _pairs(o, d, c, np.linalg.norm(self.boxes[:, 3:5] - c, axis=1))
            lo, hi = self.boxes[k, :3], self.boxes[k, 3:]
            with np.errstate(divide="ignore", invalid="ignore"):
                inv_d = 1.0 / np.where(np.abs(d[n]) < 1e-12, 1e-12, d[n])
                t1, t2 = (lo - o[n]) * inv_d, (hi - o[n]) * inv_d
            tn, tf = np.minimum(t1, t2).max(-1), np.maximum(t1, t2).min(-1)
            np.minimum.at(t, n, np.where((tf >= tn) & (tn > 0), tn, INF))
        return t

    @staticmethod
    def _posts(o: F64, d: F64, post: F64) -> F64:
        """Hits (K,) of rays o, d (K, 3) with capped vertical cylinders post (K, 4) = x, y, radius, height."""
        cx, cy, r, h = post.T
        ox, oy = o[:, 0] - cx, o[:, 1] - cy
        dx, dy = d[:, 0], d[:, 1]
        a = dx * dx + dy * dy
        b = ox * dx + oy * dy
        disc = b * b - a * (ox * ox + oy * oy - r * r)
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = np.where((disc > 0) & (a > 1e-12), (-b - np.sqrt(np.maximum(disc, 0))) / a, INF)
            z = o[:, 2] + tc * d[:, 2]
            tc = np.where((tc > 0) & (z >= 0) & (z <= h), tc, INF)
            tt = np.where(d[:, 2] < -1e-9, (h - o[:, 2]) / d[:, 2], INF)  # the cap
            xt, yt = ox + tt * dx, oy + tt * dy
        tt = np.where((tt > 0) & (xt * xt + yt * yt <= r * r), tt, INF)
        return np.minimum(tc, tt)

    def distance(self, p: F64) -> F64:
        """Unsigned distance (N,) of points p (N, 3) to the surface of the union (its SDF, absolute)."""
        sdf = np.full(p.shape[0], INF)
        if self.ground:  # vertical distance: the normal one within 2 % for the slopes used here
            sdf = np.minimum(sdf, p[:, 2] - self.height(p[:, 0], p[:, 1]))
        if len(self.spheres):
            sdf = np.minimum(sdf, (np.linalg.norm(p[:, None, :] - self.spheres[None, :, :3], axis=-1)
                                   - self.spheres[None, :, 3]).min(1))
        if len(self.posts):
            q = np.stack([np.hypot(p[:, None, 0] - self.posts[:, 0], p[:, None, 1] - self.posts[:, 1]) - self.posts[:, 2],
                          np.abs(p[:, None, 2] - self.posts[:, 3] / 2) - self.posts[:, 3] / 2], -1)
            sdf = np.minimum(sdf, (np.minimum(q.max(-1), 0) + np.linalg.norm(np.maximum(q, 0), axis=-1)).min(1))
        if len(self.boxes):
            c, e = (self.boxes[:, :3] + self.boxes[:, 3:]) / 2, (self.boxes[:, 3:] - self.boxes[:, :3]) / 2
            q = np.abs(p[:, None, :] - c) - e
            sdf = np.minimum(sdf, (np.minimum(q.max(-1), 0) + np.linalg.norm(np.maximum(q, 0), axis=-1)).min(1))
        return np.abs(sdf)


def _pairs(o: F64, d: F64, centre_xy: F64, radius: F64) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(ray, object) index pairs (K,), (K,) whose azimuths can meet: object circles (P, 2), (P,) seen from the origins."""
    ref = o.mean(0)
    spread = float(np.linalg.norm(o[:, :2] - ref[:2], axis=1).max()) + 1e-3
    rel = centre_xy - ref[:2]
    dist = np.linalg.norm(rel, axis=1)
    rho = radius + spread
    half = np.where(dist > rho, np.arcsin(np.clip(rho / np.maximum(dist, 1e-9), 0, 1)), np.pi)
    az_ray = np.arctan2(d[:, 1], d[:, 0])
    diff = np.abs((az_ray[:, None] - np.arctan2(rel[:, 1], rel[:, 0])[None, :] + np.pi) % (2 * np.pi) - np.pi)
    return np.nonzero(diff <= half[None, :] + 1e-6)


def farm_scene(seed: int = 0) -> Scene:
    """A small orchard-like field: plant rows with trellis posts between the lanes y = 0, 2, 4; trees and sheds round it.

    A level 16-beam lidar at 1.2 m sees ground rings as ~1/3 of its points; kiss-icp's point-to-point
    registration pulls toward zero motion on them (the flat-ground hard case), so the structure must dominate
    for kiss-icp alone to be accurate (see test_traj_odometry).
    """
    rng = np.random.default_rng(seed)
    rows = (-1.0, 1.0, 3.0, 5.0)
    plants = [[x + rng.uniform(-0.1, 0.1), y + rng.uniform(-0.08, 0.08), 0.15, rng.uniform(0.2, 0.35)]
              for y in rows for x in np.arange(0.3, 8.0, 0.7)]
    posts = [[x, y, 0.06, 1.8] for y in rows for x in np.arange(-0.5, 8.6, 1.0)]  # trellis
    trees = [(-4.0, -3.0), (3.0, -5.0), (9.0, -4.5), (13.0, 1.5), (12.5, 7.5), (5.0, 9.0), (-1.0, 8.5), (-5.0, 4.0)]
    posts += [[x, y, 0.2, 3.0] for x, y in trees]
    crowns = [[x, y, 3.2, 1.3] for x, y in trees]
    boxes = [[-8.0, -2.0, 0, -6.0, 3.0, 2.5], [15.0, -3.0, 0, 17.0, 1.0, 3.0], [14.5, 4.0, 0, 16.0, 8.0, 2.2],
             [0.0, -8.0, 0, 6.0, -7.0, 2.0], [2.0, 11.0, 0, 9.0, 12.0, 1.5], [-7.5, 6.0, 0, -5.5, 10.0, 2.8],
             [9.5, -6.5, 0, 11.0, -5.5, 1.2], [-3.0, 9.0, 0, -2.0, 10.5, 1.0]]
    relief = [[0.06, 2 * np.pi / 0.75, 0.4, 0.0], [0.04, 0.9, 2 * np.pi / 1.3, 1.0], [0.03, 5.0, 3.0, 2.0]]
    return Scene(True, np.array(posts, float), np.array(boxes, float), np.array(plants + crowns, float),
                 np.array(relief, float))


@dataclass
class Serpentine:
    """Lanes along +x / -x of length `length` at y = 0, spacing, ..., joined by semicircles.

    The platform stands still for `still_s`, accelerates uniformly over `ramp_s`, then drives at `speed`.
    """

    lanes: int = 3
    length: float = 8.0
    spacing: float = 2.0
    speed: float = 0.28
    still_s: float = 0.0
    ramp_s: float = 0.0

    @property
    def total(self) -> float:
        return self.lanes * self.length + (self.lanes - 1) * np.pi * self.spacing / 2

    @property
    def duration(self) -> float:
        return self.still_s + self.ramp_s / 2 + self.total / self.speed

    def arc(self, t: F64) -> F64:
        """Distance driven (K,) at t (K,)."""
        u = np.clip(np.asarray(t, float) - self.still_s, 0, None)
        ramp = self.ramp_s
        s = np.where(u < ramp, 0.5 * self.speed * u * u / max(ramp, 1e-12), self.speed * (u - ramp / 2))
        return np.clip(s, 0, self.total)

    def pose2(self, t: F64) -> tuple[F64, F64, F64]:
        """x, y, yaw (K,) at times t (K,) (clamped to the path)."""
        s = self.arc(t)
        x, y, yaw = np.zeros_like(s), np.zeros_like(s), np.zeros_like(s)
        seg = self.length + np.pi * self.spacing / 2
        k = np.minimum((s // seg).astype(int), self.lanes - 1)
        u = s - k * seg
        fwd = k % 2 == 0
        on_lane = u <= self.length
        r = self.spacing / 2
        a = np.clip((u - self.length) / r, 0, np.pi)  # angle turned in the U-turn
        xl = np.where(fwd, u, self.length - u)
        xt = np.where(fwd, self.length + r * np.sin(a), -r * np.sin(a))
        x = np.where(on_lane, xl, xt)
        y = k * self.spacing + np.where(on_lane, 0.0, r * (1 - np.cos(a)))
        yaw = np.where(fwd, 0.0, np.pi) + np.where(on_lane, 0.0, np.where(fwd, a, -a))
        return x, y, yaw

    def T_world_base(self, t: F64) -> F64:
        """Poses (K, 4, 4) of base_link at t (K,)."""
        return se3.pose2(*self.pose2(np.atleast_1d(t)))


def rpy(roll: float, pitch: float, yaw: float, xyz: tuple[float, float, float] = (0, 0, 0)) -> F64:
    """T (4, 4) from extrinsic roll-pitch-yaw in degrees (rig.yaml `rpy_deg`) and a translation."""
    r, p, y = np.deg2rad([roll, pitch, yaw])
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rz @ Ry @ Rx, xyz
    return T


def spinning_sweep(scene: Scene, pose_fn, T_base_sensor: F64, t0: float, *, rate_hz: float = 10.0,
                   beams: int = 16, fov_deg: tuple[float, float] = (-15.0, 15.0), az_step_deg: float = 1.0,
                   max_range: float = 30.0, noise_m: float = 0.0, rng: np.random.Generator | None = None
                   ) -> tuple[F64, F64]:
    """One revolution starting at t0: points (N, 3) in the sensor frame at each firing time and their dt (N,)."""
    n_col = int(round(360 / az_step_deg))
    el = np.deg2rad(np.linspace(*fov_deg, beams))
    az = 2 * np.pi * np.arange(n_col) / n_col
    dirs = np.stack([np.cos(el)[None] * np.cos(az)[:, None], np.cos(el)[None] * np.sin(az)[:, None],
                     np.broadcast_to(np.sin(el)[None], (n_col, beams))], -1).reshape(-1, 3)  # (C*B, 3)
    dt = np.repeat(np.arange(n_col) / (n_col * rate_hz), beams)
    T_ws = pose_fn(t0 + np.arange(n_col) / (n_col * rate_hz)) @ T_base_sensor  # (C, 4, 4)
    T_ws = np.repeat(T_ws, beams, axis=0)
    r = scene.cast(T_ws[:, :3, 3], np.einsum("nij,nj->ni", T_ws[:, :3, :3], dirs))
    if noise_m > 0:
        r = r + (rng or np.random.default_rng(0)).normal(0, noise_m, r.shape)
    ok = np.isfinite(r) & (r < max_range) & (r > 0.3)
    return dirs[ok] * r[ok, None], dt[ok]


def line_scan(scene: Scene, pose_fn, T_base_sensor: F64, t0: float, *, fov_deg: float = 180.0,
              step_deg: float = 0.5, scan_time_s: float = 1 / 75, max_range: float = 20.0) -> tuple[F64, F64]:
    """One 2-D scan (sensor x-y plane, beams from -fov/2 to +fov/2 about sensor x): points (N, 3), dt (N,)."""
    a = np.deg2rad(np.arange(-fov_deg / 2, fov_deg / 2 + 1e-9, step_deg))
    dirs = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], -1)
    dt = np.arange(a.shape[0]) * (scan_time_s / a.shape[0])
    T_ws = pose_fn(t0 + dt) @ T_base_sensor
    r = scene.cast(T_ws[:, :3, 3], np.einsum("nij,nj->ni", T_ws[:, :3, :3], dirs))
    ok = np.isfinite(r) & (r < max_range)
    return dirs[ok] * r[ok, None], dt[ok]
