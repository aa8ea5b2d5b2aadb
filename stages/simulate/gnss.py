"""GNSS as a receiver logs it: NMEA 0183 GGA + GST + RMC lines at the antenna.

ARCHITECTURE.md georegisters every date's map with GNSS and warns that fixes
drop out near sheds and jump when they come back; seed 000 §IV measures its
accuracy against surveyed stations. The antenna's true position (the rig's
gnss mount carried by the ground-truth pose) is converted ENU -> WGS84 by
pipeline.geodesy.LocalFrame (PROJ topocentric) and perturbed:

- 'rtk': white 2 cm per horizontal axis (quality 4, RTK fixed); after an
  outage the receiver is in RTK float (quality 5, ~0.25 m) for a few seconds;
- 'standard': a slowly varying bias (first-order Gauss-Markov, ~1.5 m,
  correlation time gnss_bias_tau_s) plus 0.3 m white (quality 1); after an
  outage the bias is partly redrawn: the re-acquisition jump;
- a number: white noise of that sigma.

The 1-sigma horizontal error per axis is stated twice: in GST (lat/lon error
sigmas in metres, what RTK receivers report) and as HDOP = sigma / UERE with
the quality's user-equivalent range error (RTK fixed 0.02 m, float 0.25 m,
code 1.0 m: `UERE_M`), so h_acc = HDOP x UERE(quality). Heights: GGA's
altitude is the WGS84 ellipsoidal height with geoid separation 0.0 written,
so altitude + separation is exactly what LocalFrame expects. Half of the outages write
no-fix lines (quality 0, empty position), the other half write nothing.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.geodesy import LocalFrame
from stages.simulate.config import SimulateConfig
from stages.simulate.path import Trajectory
from stages.simulate.rig import Mount
from stages.simulate.rng import stream

F64 = NDArray[np.float64]


def checksum(body: str) -> str:
    """NMEA checksum: XOR of the characters between '$' and '*', two upper-case hex digits."""
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"{c:02X}"


def _sentence(body: str) -> str:
    return f"${body}*{checksum(body)}\r\n"


def _lat(v: float) -> tuple[str, str]:
    a = abs(v)
    d = int(a)
    return f"{d:02d}{(a - d) * 60:010.7f}", "N" if v >= 0 else "S"


def _lon(v: float) -> tuple[str, str]:
    a = abs(v)
    d = int(a)
    return f"{d:03d}{(a - d) * 60:010.7f}", "E" if v >= 0 else "W"


UERE_M = {4: 0.02, 5: 0.25, 1: 1.0}  # GGA quality -> user-equivalent range error, metres


def _hdop(sigma_m: float, quality: int) -> float:
    # HDOP stays near 1 in every state, as receivers show; sigma = HDOP x UERE
    return float(np.clip(sigma_m / UERE_M[quality], 0.1, 99.0))


@dataclass(frozen=True, eq=False)
class GnssLog:
    text: str  # the whole .nmea file
    t: F64  # (N,) epochs with a fix, seconds from survey start
    enu_error: F64  # (N, 3) written minus true antenna position, metres
    quality: NDArray[np.int32]  # (N,)


def outages(config: SimulateConfig, duration: float, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Non-overlapping (start, end) outages in seconds from start, inside 15-85 % of the survey."""
    out: list[tuple[float, float]] = []
    n = config.gnss_dropouts
    if n == 0 or duration < 4 * config.gnss_dropout_s:
        return out
    slots = np.linspace(0.15 * duration, 0.85 * duration, n + 1)  # one outage per slot: never overlapping
    for k in range(n):
        room = max(slots[k + 1] - slots[k] - config.gnss_dropout_s, 0.0)
        s = slots[k] + rng.uniform(0.0, room)
        out.append((float(s), float(s + config.gnss_dropout_s)))
    return out


def nmea_log(config: SimulateConfig, traj: Trajectory, mount: Mount, frame: LocalFrame,
             start_utc: dt.datetime, date_key: int) -> GnssLog:
    """The survey's NMEA log (GGA, GST, RMC at gnss_rate_hz)."""
    rng = stream(config.seed, "gnss", date_key)
    step = 1.0 / config.gnss_rate_hz
    t = np.arange(0.0, traj.duration + 1e-9, step)  # epochs on whole UTC fractions: the survey starts on a second
    p, R = traj.at(t)
    ant = p + np.einsum("nij,j->ni", R, mount.t)  # (N, 3) true antenna
    bias_sigma, white = config.gnss_sigma_m()
    gaps = outages(config, traj.duration, rng)
    bias = np.zeros((len(t), 2))
    b = rng.normal(0.0, bias_sigma, 2)
    phi = np.exp(-step / config.gnss_bias_tau_s)
    in_gap = np.zeros(len(t), bool)
    since = np.full(len(t), np.inf)  # seconds since the last outage ended
    for k, tk in enumerate(t):
        b = phi * b + np.sqrt(1 - phi * phi) * rng.normal(0.0, bias_sigma, 2)
        for s, e in gaps:
            if s <= tk < e:
                in_gap[k] = True
            elif tk >= e:
                since[k] = min(since[k], tk - e)
        if k > 0 and in_gap[k - 1] and not in_gap[k]:
            b = 0.4 * b + rng.normal(0.0, bias_sigma, 2)  # re-acquisition: the bias jumps
        bias[k] = b
    rtk = config.gnss_noise == "rtk"
    floating = rtk & (since < config.gnss_rtk_float_s)
    sigma_h = np.where(floating, 0.25, white)
    err = np.zeros((len(t), 3))
    err[:, :2] = bias + rng.normal(0.0, 1.0, (len(t), 2)) * sigma_h[:, None]
    err[:, 2] = rng.normal(0.0, 1.0, len(t)) * 1.6 * sigma_h + 1.3 * bias[:, 0]  # vertical ~1.5x horizontal
    meas = ant + err
    lat, lon, h = frame.to_geodetic(meas[:, 0], meas[:, 1], meas[:, 2])
    vel = np.gradient(ant[:, :2], t, axis=0) if len(t) > 1 else np.zeros((len(t), 2))
    quality = np.where(floating, 5, 4 if rtk else 1).astype(np.int32)
    sats = 14 + rng.integers(-2, 3, len(t))
    mode = {4: "R", 5: "F", 1: "A"}
    lines: list[str] = []
    silent = {k for k, _ in enumerate(gaps) if k % 2 == 1}  # these outages log nothing at all
    keep = []
    for k, tk in enumerate(t):
        when = start_utc + dt.timedelta(microseconds=round(float(tk) * 1e6))  # not 0.19999 s: round first
        hms = when.strftime("%H%M%S") + f".{round(when.microsecond / 10000):02d}"
        gap_id = next((g for g, (s, e) in enumerate(gaps) if s <= tk < e), None)
        if gap_id is not None:
            if gap_id in silent:
                continue
            lines.append(_sentence(f"GPGGA,{hms},,,,,0,00,99.9,,M,,M,,"))
            lines.append(_sentence(f"GPRMC,{hms},V,,,,,,,{when:%d%m%y},,,N"))
            continue
        la, ns = _lat(float(lat[k]))
        lo, ew = _lon(float(lon[k]))
        q, s = int(quality[k]), float(sigma_h[k] if bias_sigma == 0 else np.hypot(bias_sigma, white))
        age = "1.0,0001" if q in (4, 5) else ","
        lines.append(_sentence(f"GPGGA,{hms},{la},{ns},{lo},{ew},{q},{sats[k]:02d},{_hdop(s, q):.2f},"
                               f"{h[k]:.4f},M,0.0,M,{age}"))
        lines.append(_sentence(f"GPGST,{hms},{s:.3f},{s:.3f},{s:.3f},0.0,{s:.3f},{s:.3f},{1.6 * s:.3f}"))
        speed_kn = float(np.hypot(*vel[k])) * 3600.0 / 1852.0
        course = float(np.rad2deg(np.arctan2(vel[k, 0], vel[k, 1]))) % 360.0  # true course: clockwise from north
        lines.append(_sentence(f"GPRMC,{hms},A,{la},{ns},{lo},{ew},{speed_kn:.3f},{course:.1f},{when:%d%m%y},,,"
                               f"{mode[q]}"))
        keep.append(k)
    idx = np.array(keep, dtype=np.int64)
    return GnssLog("".join(lines), t[idx], err[idx], quality[idx])
