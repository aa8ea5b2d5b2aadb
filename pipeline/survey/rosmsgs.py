"""Decoding of the ROS messages a survey bag holds: PointCloud2, LaserScan, NavSatFix.

PointCloud2 is decoded with a numpy structured dtype built from the message's
own field table (offset, datatype, point_step, is_bigendian), as
sensor_msgs/point_cloud2.py does, so padded and big-endian clouds read right.
The optional per-point time field (t, time, timestamp or offset_time) is
turned into seconds relative to the header stamp: integer fields are
nanoseconds (Ouster `t`, Livox `offset_time`), float fields seconds (Velodyne
`time`); values that look absolute (over 1e6 s) have the stamp subtracted
(Hesai `timestamp`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
LASERSCAN = "sensor_msgs/msg/LaserScan"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
SWEEP_TYPES = {POINTCLOUD2: "cloud", LASERSCAN: "scan"}

_PF_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}  # sensor_msgs/PointField
TIME_FIELDS = ("t", "time", "timestamp", "offset_time")
_ABSOLUTE_S = 1e6  # a per-point time above this is an absolute epoch time, not an offset


@dataclass
class Decoded:
    """The points of one message, NaN points already dropped."""

    points_xyz: NDArray[np.float64]  # (N, 3)
    point_dt: NDArray[np.float64] | None  # (N,) seconds relative to the stamp
    n_raw: int  # points in the message before dropping
    n_nan: int  # points with a NaN (or infinite) coordinate


def stamp_s(msg: Any) -> float:
    """Header stamp in seconds (rosbags gives ROS 1 and ROS 2 times as sec + nanosec)."""
    return float(msg.header.stamp.sec) + float(msg.header.stamp.nanosec) * 1e-9


def raw_stamp_s(raw: bytes | memoryview, ros2: bool) -> float:
    """Header stamp of a serialised message without deserialising it (the header comes first).

    ROS 1: seq uint32, then stamp sec/nsec (little-endian). CDR: 4-byte encapsulation
    header (byte 1 tells the endianness), then stamp sec int32 / nanosec uint32.
    """
    if ros2:
        endian = "<" if bytes(raw[1:2]) == b"\x01" else ">"
        sec, nsec = struct.unpack_from(endian + "iI", raw, 4)
    else:
        sec, nsec = struct.unpack_from("<II", raw, 4)
    return float(sec) + float(nsec) * 1e-9


def decode_pointcloud2(msg: Any, t: float) -> Decoded:
    """x, y, z (and per-point time) of a sensor_msgs/PointCloud2; raises ValueError on a bad layout."""
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in ("x", "y", "z") if n not in fields]
    if missing:
        raise ValueError(f"PointCloud2 has no field {', '.join(missing)} (fields: {', '.join(fields)})")
    time_name = next((n for n in TIME_FIELDS if n in fields), None)
    names = ["x", "y", "z"] + ([time_name] if time_name else [])
    endian = ">" if msg.is_bigendian else "<"
    try:
        formats = [endian + _PF_DTYPES[int(fields[n].datatype)] for n in names]
    except KeyError as exc:
        raise ValueError(f"PointCloud2 field has unknown datatype {exc}") from None
    step, width, height = int(msg.point_step), int(msg.width), int(msg.height)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": [int(fields[n].offset) for n in names], "itemsize": step})
    data = np.asarray(msg.data, dtype=np.uint8).ravel()
    row_step = int(msg.row_step)
    if row_step < width * step or data.size < height * row_step:
        raise ValueError(f"PointCloud2 data has {data.size} bytes, expected {height} rows x {row_step} (width {width} x point_step {step})")
    rows = data[: height * row_step].reshape(height, row_step)[:, : width * step]
    points = np.ascontiguousarray(rows).view(dtype).ravel()  # (height*width,)
    xyz = np.stack([points["x"], points["y"], points["z"]], axis=1).astype(np.float64)  # (M, 3)
    good = np.all(np.isfinite(xyz), axis=1)  # (M,)
    point_dt = None
    if time_name is not None:
        raw_t = points[time_name].astype(np.float64)  # (M,)
        if np.issubdtype(points.dtype[time_name], np.integer):
            raw_t *= 1e-9
        if raw_t.size and float(np.nanmedian(np.abs(raw_t))) > _ABSOLUTE_S:
            raw_t -= t
        point_dt = raw_t[good]
    return Decoded(xyz[good], point_dt, int(xyz.shape[0]), int((~good).sum()))


def decode_laserscan(msg: Any) -> Decoded:
    """sensor_msgs/LaserScan -> points in the scanner frame (z = 0); ranges outside [range_min, range_max] dropped."""
    r = np.asarray(msg.ranges, dtype=np.float64)  # (M,)
    i = np.arange(r.size, dtype=np.float64)
    angle = float(msg.angle_min) + i * float(msg.angle_increment)
    with np.errstate(invalid="ignore"):
        good = np.isfinite(r) & (r >= float(msg.range_min)) & (r <= float(msg.range_max))
    xyz = np.stack([r * np.cos(angle), r * np.sin(angle), np.zeros_like(r)], axis=1)[good]  # (N, 3)
    inc = float(msg.time_increment)
    point_dt = (i * inc)[good] if inc != 0.0 else None
    # no-return ranges (inf, NaN) are normal in a scan: they are out of range, not broken points
    return Decoded(xyz, point_dt, int(r.size), 0)


@dataclass
class NavFix:
    lat: float
    lon: float
    alt: float
    h_acc_m: float
    has_fix: bool


def decode_navsatfix(msg: Any) -> NavFix:
    """sensor_msgs/NavSatFix; h_acc_m from the covariance (RMS of east and north sigma), NaN if unknown."""
    cov = np.asarray(msg.position_covariance, dtype=np.float64)
    known = int(msg.position_covariance_type) != 0 and cov.size == 9
    h_acc = float(np.sqrt((cov[0] + cov[4]) / 2.0)) if known and cov[0] >= 0 and cov[4] >= 0 else float("nan")
    lat, lon = float(msg.latitude), float(msg.longitude)
    has_fix = int(msg.status.status) >= 0 and np.isfinite(lat) and np.isfinite(lon)
    return NavFix(lat, lon, float(msg.altitude), h_acc, has_fix)
