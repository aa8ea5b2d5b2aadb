"""The robot's drive: a serpentine through the inter-row lanes, and its ground truth.

Seed 001 §2.2.1 drives the platform at 1 km/h along the rows and turns at the
row end into the next one (its §3.2: "the platform turns around and is
positioned in the new row"); seed 000 Fig. 10 puts test stations along the
path. The path is a curvature profile integrated in arc length: straights
along the lanes and U-turns whose curvature ramps in and out (no yaw-rate
step), solved so that each turn lands exactly in the next lane. The robot
follows the terrain (z, pitch and roll from its four wheel contacts) and
shakes a little on rough ground; all of it is in the ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from stages.simulate.config import SimulateConfig
from stages.simulate.field import Terrain
from stages.simulate.rng import stream

F64 = NDArray[np.float64]
DS = 0.002  # arc-length step of the path integration, metres
WHEELBASE, TRACK = 0.8, 0.7  # platform footprint (seed 001 §2.1: 1.6 x 0.8 m frame)


def _turn_profile(kmax: float, ramp: float) -> F64:
    """Curvature samples (n,) of a 180-degree left turn with linear ramps."""
    ramp = min(ramp, np.pi / kmax)
    const = np.pi / kmax - ramp
    s = np.arange(0.0, 2 * ramp + const, DS) + DS / 2
    k = np.where(s < ramp, s / max(ramp, 1e-9), np.where(s < ramp + const, 1.0, (2 * ramp + const - s) / max(ramp, 1e-9)))
    return kmax * np.clip(k, 0.0, 1.0)


def _lateral(kappa: F64) -> float:
    th = np.cumsum(kappa) * DS
    return float(np.sum(np.sin(th)) * DS)


def _uturn(spacing: float, ramp: float) -> F64:
    """Curvature profile (n,) of a left U-turn whose exit lies `spacing` to the left of its entry."""
    k = brentq(lambda km: _lateral(_turn_profile(km, ramp)) - spacing, 1.0 / spacing, 20.0 / spacing, xtol=1e-10)
    prof = _turn_profile(k, ramp)
    return prof * (np.pi / (np.sum(prof) * DS))  # exactly pi of heading change on the sampled grid


@dataclass(frozen=True, eq=False)
class Path:
    """The planned path sampled every DS metres of arc length."""

    s: F64  # (n,) arc length
    x: F64  # (n,)
    y: F64  # (n,)
    yaw: F64  # (n,) ENU yaw, radians, unwrapped
    kappa: F64  # (n,) curvature, 1/m


def serpentine(config: SimulateConfig) -> Path:
    """Lanes half-way between the rows, west to east first, U-turns at the row ends."""
    lay = config.layout
    n_lanes = max(len(lay.rows) - 1, 1)
    x_a = lay.row_start_x_m - config.lane_overrun_m
    x_b = lay.row_start_x_m + lay.row_length_m + config.lane_overrun_m
    straight = np.zeros(int(round((x_b - x_a) / DS)))
    turn = _uturn(lay.row_spacing_m, config.turn_ramp_m)
    pieces = [straight]
    for lane in range(1, n_lanes):
        pieces += [turn if lane % 2 == 1 else -turn, straight]
    kappa = np.concatenate(pieces)
    yaw = np.concatenate([[0.0], np.cumsum(kappa[:-1]) * DS])
    mid = yaw + 0.5 * kappa * DS  # midpoint heading of each step
    x = x_a + np.concatenate([[0.0], np.cumsum(np.cos(mid[:-1])) * DS])
    y = lay.first_row_y_m + 0.5 * lay.row_spacing_m + np.concatenate([[0.0], np.cumsum(np.sin(mid[:-1])) * DS])
    s = np.arange(len(kappa)) * DS
    return Path(s, x, y, yaw, kappa)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Ground-truth base_link poses at the pose rate, on the survey clock (seconds from start)."""

    t: F64  # (N,)
    s: F64  # (N,) arc length driven
    xyz: F64  # (N, 3) field ENU
    ypr: F64  # (N, 3) yaw (unwrapped), pitch, roll in radians; R = Rz(yaw) Ry(pitch) Rx(roll)

    def at(self, t: F64) -> tuple[F64, F64]:
        """Interpolated poses at times (M,): positions (M, 3), rotations base->world (M, 3, 3)."""
        t = np.clip(np.asarray(t, np.float64), self.t[0], self.t[-1])
        p = np.stack([np.interp(t, self.t, self.xyz[:, k]) for k in range(3)], 1)
        a = np.stack([np.interp(t, self.t, self.ypr[:, k]) for k in range(3)], 1)
        return p, rot_ypr(a)

    @property
    def duration(self) -> float:
        return float(self.t[-1])


def rot_ypr(ypr: F64) -> F64:
    """Rotation matrices (M, 3, 3) = Rz(yaw) Ry(pitch) Rx(roll) from (M, 3) angles."""
    cy, sy = np.cos(ypr[:, 0]), np.sin(ypr[:, 0])
    cp, sp = np.cos(ypr[:, 1]), np.sin(ypr[:, 1])
    cr, sr = np.cos(ypr[:, 2]), np.sin(ypr[:, 2])
    r = np.empty((len(ypr), 3, 3))
    r[:, 0] = np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], 1)
    r[:, 1] = np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], 1)
    r[:, 2] = np.stack([-sp, cp * sr, cp * cr], 1)
    return r


def attitude_on_terrain(terrain: Terrain, x: F64, y: F64, yaw: F64) -> tuple[F64, F64, F64]:
    """(z, pitch, roll) (M,) of a platform standing at (x, y, yaw) on its four wheels."""
    c, s = np.cos(yaw), np.sin(yaw)
    f, l = WHEELBASE / 2, TRACK / 2
    h = [terrain.height(x + c * a - s * b, y + s * a + c * b) for a, b in ((f, l), (f, -l), (-f, l), (-f, -l))]
    front, rear = (h[0] + h[1]) / 2, (h[2] + h[3]) / 2
    left, right = (h[0] + h[2]) / 2, (h[1] + h[3]) / 2
    pitch = -np.arctan2(front - rear, WHEELBASE)  # nose up is a negative rotation about y
    roll = np.arctan2(left - right, TRACK)
    return (h[0] + h[1] + h[2] + h[3]) / 4, pitch, roll


def drive(config: SimulateConfig, path: Path, terrain: Terrain, date_key: int) -> Trajectory:
    """Drive `path` at the cruise speed (slower in turns, smooth start and stop), sampled at the pose rate."""
    rng = stream(config.seed, "drive", date_key)
    dt = 1.0 / config.pose_rate_hz
    total = float(path.s[-1])
    cap = config.duration_s if config.duration_s is not None else np.inf
    kmax = float(np.max(np.abs(path.kappa))) or 1.0
    phases = rng.uniform(0, 2 * np.pi, 3)
    accel = 0.25  # m/s^2
    ts, ss = [0.0], [0.0]
    t, s, v = 0.0, 0.0, 0.0
    while s < total - 1e-6 and t < cap - 1e-9:
        t += dt
        if t > config.start_still_s:
            kap = abs(np.interp(s, path.s, path.kappa))
            wobble = 1.0 + 0.03 * np.sin(0.37 * t + phases[0]) + 0.02 * np.sin(1.1 * t + phases[1])
            target = config.speed_mps * (1.0 - 0.2 * kap / kmax) * wobble
            target = min(target, np.sqrt(2 * accel * max(total - s, 0.0)))
            v = float(np.clip(target, v - accel * dt, v + accel * dt))
            s = min(s + v * dt, total)
        ts.append(t)
        ss.append(s)
    tt, sv = np.array(ts), np.array(ss)
    x, y = np.interp(sv, path.s, path.x), np.interp(sv, path.s, path.y)
    yaw = np.interp(sv, path.s, path.yaw)
    z, pitch, roll = attitude_on_terrain(terrain, x, y, yaw)
    # shake on rough ground: a few incommensurate wobbles, scaled by speed (none at standstill)
    speed = np.gradient(sv, tt) / config.speed_mps
    amp = np.deg2rad(config.body_shake_deg)
    freq = rng.uniform(1.2, 4.0, (2, 3))
    ph = rng.uniform(0, 2 * np.pi, (2, 3))
    shake = [amp / 2 * speed * np.sum(np.sin(2 * np.pi * freq[i][:, None] * tt + ph[i][:, None]), 0) for i in range(2)]
    ypr = np.stack([yaw, pitch + shake[0], roll + shake[1]], 1)
    return Trajectory(tt, sv, np.stack([x, y, z], 1), ypr)


@dataclass(frozen=True)
class Station:
    name: str
    t: float  # when the robot passes it
    x: float
    y: float
    heading_deg: float  # ENU yaw: counter-clockwise from east, (-180, 180]


def stations(config: SimulateConfig, traj: Trajectory, path: Path) -> list[Station]:
    """Stations along the driven part of the path, every `station_spacing_m` (seed 000 Fig. 10)."""
    out: list[Station] = []
    s_end = float(traj.s[-1])
    s_k = np.arange(0.5 * config.station_spacing_m, s_end + 1e-9, config.station_spacing_m)
    for k, sk in enumerate(s_k):
        t = float(np.interp(sk, traj.s, traj.t))  # s(t) is monotone: invert it
        yaw = float(np.interp(sk, path.s, path.yaw))
        heading = float(np.rad2deg(np.angle(np.exp(1j * yaw))))
        out.append(Station(f"S{k + 1:02d}", t, float(np.interp(sk, path.s, path.x)),
                           float(np.interp(sk, path.s, path.y)), heading if heading > -180 else 180.0))
    return out
