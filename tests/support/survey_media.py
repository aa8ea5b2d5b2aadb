"""Writers of the media of synthetic surveys: video (PyAV), images with EXIF GPS (piexif),
NMEA with checksums, ROS 1 / ROS 2 bags (rosbags), PCD / PLY / LAS / LAZ sweeps.

Everything is written from scratch with known contents; `survey_builders`
assembles them into survey folders.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import reduce
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

T0 = 1717243200.0  # 2024-06-01T12:00:00Z
LAT0, LON0 = 43.0607, -89.5315
DLAT_PER_FIX = 1.8e-6  # ~0.2 m north per fix
GNSS_RATE_HZ = 5.0
N_FIXES = 50
ALT_MSL, GEOID_SEP = 300.0, -33.5
CLOUD_TOPIC, SCAN_TOPIC, FIX_TOPIC, IMU_TOPIC = "/lidar/points", "/lidar/scan", "/gnss/fix", "/imu"
N_CLOUDS, N_CLOUD_POINTS, N_CLOUD_NAN = 10, 100, 5
N_SCANS, N_BEAMS = 5, 181
N_NAVSAT = 10


def fix_lat(k: int) -> float:
    return LAT0 + k * DLAT_PER_FIX


# --- camera ---------------------------------------------------------------------------


def frame_image(i: int, width: int = 640, height: int = 480) -> NDArray[np.uint8]:
    """A textured test frame (H, W, 3) whose bright bar moves with i."""
    img = np.zeros((height, width, 3), np.uint8)
    img[..., 1] = (np.arange(width)[None, :] % 256).astype(np.uint8)
    x = (i * 24) % (width - 40)
    img[:, x : x + 40, 0] = 255
    return img


def write_video(path: Path, n: int = 20, width: int = 640, height: int = 480, fps: int = 10, faststart: bool = False) -> None:
    import av

    opts = {"movflags": "faststart"} if faststart else {}
    with av.open(str(path), "w", options=opts) as c:
        s = c.add_stream("mpeg4", rate=fps)
        s.width, s.height, s.pix_fmt = width, height, "yuv420p"
        for i in range(n):
            for p in s.encode(av.VideoFrame.from_ndarray(frame_image(i, width, height), format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


def _rational(x: float, den: int = 10000) -> tuple[int, int]:
    return (int(round(x * den)), den)


def exif_gps(lat: float, lon: float, alt: float, h_err: float | None = None) -> bytes:
    import piexif

    def dms(v: float) -> tuple[tuple[int, int], ...]:
        v = abs(v)
        d = int(v)
        m = int((v - d) * 60)
        s = (v - d - m / 60) * 3600
        return ((d, 1), (m, 1), _rational(s))

    gps = {
        piexif.GPSIFD.GPSLatitudeRef: b"N" if lat >= 0 else b"S",
        piexif.GPSIFD.GPSLatitude: dms(lat),
        piexif.GPSIFD.GPSLongitudeRef: b"E" if lon >= 0 else b"W",
        piexif.GPSIFD.GPSLongitude: dms(lon),
        piexif.GPSIFD.GPSAltitudeRef: 0,
        piexif.GPSIFD.GPSAltitude: _rational(alt, 100),
    }
    if h_err is not None:
        gps[piexif.GPSIFD.GPSHPositioningError] = _rational(h_err, 100)
    return piexif.dump({"0th": {}, "Exif": {}, "GPS": gps, "1st": {}, "thumbnail": None})


def write_image(path: Path, i: int, width: int = 640, height: int = 480, exif: bytes | None = None) -> None:
    from PIL import Image

    im = Image.fromarray(frame_image(i, width, height))
    kwargs = {"exif": exif} if exif else {}
    im.save(path, quality=90, **kwargs) if path.suffix == ".jpg" else im.save(path, **kwargs)


# --- NMEA -----------------------------------------------------------------------------


def nmea(body: str) -> str:
    """`$body*hh` with the right checksum."""
    return f"${body}*{reduce(lambda a, c: a ^ ord(c), body, 0):02X}"


def _ddmm(value: float, width: int) -> str:
    v = abs(value)
    d = int(v)
    return f"{d:0{width}d}{(v - d) * 60:09.6f}"


def nmea_fix_lines(t: float, lat: float, lon: float, quality: int = 1) -> list[str]:
    """GGA + RMC + GST of one epoch at UTC epoch time t."""
    import datetime as dt

    u = dt.datetime.fromtimestamp(t, dt.timezone.utc)
    hms = f"{u:%H%M%S}.{u.microsecond // 10000:02d}"
    la, ns = _ddmm(lat, 2), "N" if lat >= 0 else "S"
    lo, ew = _ddmm(lon, 3), "E" if lon >= 0 else "W"
    gga = f"GPGGA,{hms},{la},{ns},{lo},{ew},{quality},12,0.8,{ALT_MSL:.1f},M,{GEOID_SEP:.1f},M,,"
    rmc = f"GPRMC,{hms},A,{la},{ns},{lo},{ew},0.4,0.0,{u:%d%m%y},,,A"
    gst = f"GPGST,{hms},0.9,0.6,0.4,0.0,0.5,0.5,1.0"
    return [nmea(gga), nmea(rmc), nmea(gst)]


def write_nmea(path: Path, jump_at: int | None = None, jump_m: float = 150.0) -> None:
    lines = []
    for k in range(N_FIXES):
        lat = fix_lat(k) + (jump_m / 111_000.0 if k == jump_at else 0.0)
        lines += nmea_fix_lines(T0 + k / GNSS_RATE_HZ, lat, LON0)
    lines += [nmea("GPGGA,121000.00,,,,,0,00,99.9,,M,,M,,")]  # a "no fix" epoch: dropped, counted
    path.write_text("\n".join(lines) + "\n")


# --- lidar ----------------------------------------------------------------------------


def cloud_points(i: int) -> NDArray[np.float64]:
    """(N_CLOUD_POINTS, 3) ring of radius 5 m at height 0.1 i; the first N_CLOUD_NAN points NaN."""
    a = np.linspace(0, 2 * np.pi, N_CLOUD_POINTS, endpoint=False)
    xyz = np.stack([5 * np.cos(a), 5 * np.sin(a), np.full_like(a, 0.1 * i)], axis=1)
    xyz[:N_CLOUD_NAN] = np.nan
    return xyz


def scan_ranges() -> NDArray[np.float32]:
    r = np.full(N_BEAMS, 2.0, np.float32)
    r[0], r[1], r[2] = np.inf, 0.05, 50.0  # no return, under range_min, over range_max: dropped
    return r


def _stamp(ts, t: float):  # noqa: ANN001, ANN202 - rosbags types are generated
    sec = int(math.floor(t))
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))


def _header(ts, t: float, frame: str, ros1: bool):  # noqa: ANN001, ANN202
    h = ts.types["std_msgs/msg/Header"]
    return h(seq=0, stamp=_stamp(ts, t), frame_id=frame) if ros1 else h(stamp=_stamp(ts, t), frame_id=frame)


def cloud_msg(ts, t: float, xyz: NDArray[np.float64], ros1: bool):  # noqa: ANN001, ANN202
    """PointCloud2 with x, y, z, intensity (float32), t (uint32 ns) and 4 bytes of padding: point_step 24."""
    n = xyz.shape[0]
    rec = np.zeros(n, dtype=np.dtype({"names": ["x", "y", "z", "intensity", "t"], "formats": ["<f4"] * 4 + ["<u4"], "offsets": [0, 4, 8, 12, 16], "itemsize": 24}))
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    rec["intensity"] = 7.0
    rec["t"] = np.arange(n, dtype=np.uint32) * 1_000_000  # 1 ms apart
    pf = ts.types["sensor_msgs/msg/PointField"]
    fields = [pf(name=nm, offset=o, datatype=dt, count=1) for nm, o, dt in (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("t", 16, 6))]
    return ts.types["sensor_msgs/msg/PointCloud2"](
        header=_header(ts, t, "lidar_3d", ros1), height=1, width=n, fields=fields, is_bigendian=False,
        point_step=24, row_step=24 * n, data=np.frombuffer(rec.tobytes(), np.uint8), is_dense=False,
    )


def scan_msg(ts, t: float, ros1: bool):  # noqa: ANN001, ANN202
    return ts.types["sensor_msgs/msg/LaserScan"](
        header=_header(ts, t, "lidar_2d", ros1), angle_min=-np.pi / 2, angle_max=np.pi / 2, angle_increment=np.pi / 180,
        time_increment=1e-4, scan_time=0.1, range_min=0.1, range_max=30.0, ranges=scan_ranges(), intensities=np.zeros(0, np.float32),
    )


def navsat_msg(ts, t: float, lat: float, lon: float, ros1: bool, status: int = 0):  # noqa: ANN001, ANN202
    st = ts.types["sensor_msgs/msg/NavSatStatus"](status=status, service=1)
    cov = np.array([0.25, 0, 0, 0, 0.25, 0, 0, 0, 1.0])
    return ts.types["sensor_msgs/msg/NavSatFix"](
        header=_header(ts, t, "gnss", ros1), status=st, latitude=lat, longitude=lon, altitude=ALT_MSL + GEOID_SEP,
        position_covariance=cov, position_covariance_type=2,
    )


def imu_msg(ts, t: float, ros1: bool):  # noqa: ANN001, ANN202
    q = ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    v = ts.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=9.81)
    z9 = np.zeros(9)
    return ts.types["sensor_msgs/msg/Imu"](header=_header(ts, t, "imu", ros1), orientation=q, orientation_covariance=z9,
                                          angular_velocity=v, angular_velocity_covariance=z9, linear_acceleration=v, linear_acceleration_covariance=z9)


def bag_messages(ts, ros1: bool, nan_cloud: int | None = None, nan_fraction: float = 1.0) -> list[tuple[str, str, float, object]]:  # noqa: ANN001
    """(topic, msgtype, t, message) of the standard lidar bag."""
    out: list[tuple[str, str, float, object]] = []
    for i in range(N_CLOUDS):
        xyz = cloud_points(i)
        if i == nan_cloud:
            xyz[: int(round(nan_fraction * len(xyz)))] = np.nan
        out.append((CLOUD_TOPIC, "sensor_msgs/msg/PointCloud2", T0 + 0.1 * i, cloud_msg(ts, T0 + 0.1 * i, xyz, ros1)))
    for i in range(N_SCANS):
        out.append((SCAN_TOPIC, "sensor_msgs/msg/LaserScan", T0 + 0.2 * i + 0.05, scan_msg(ts, T0 + 0.2 * i + 0.05, ros1)))
    for i in range(N_NAVSAT):
        k = int(i * GNSS_RATE_HZ / 2)  # 2 Hz along the same track as the NMEA
        out.append((FIX_TOPIC, "sensor_msgs/msg/NavSatFix", T0 + k / GNSS_RATE_HZ, navsat_msg(ts, T0 + k / GNSS_RATE_HZ, fix_lat(k), LON0, ros1)))
    for i in range(5):
        out.append((IMU_TOPIC, "sensor_msgs/msg/Imu", T0 + 0.1 * i, imu_msg(ts, T0 + 0.1 * i, ros1)))
    return out


def write_bag(path: Path, fmt: str = "rosbag1", nan_cloud: int | None = None, nan_fraction: float = 1.0, empty: bool = False) -> None:
    """The standard lidar bag: `rosbag1` (.bag), `rosbag2` (sqlite3 folder) or `rosbag2-mcap`."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = fmt == "rosbag1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer as W1

        writer = W1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        plugin = StoragePlugin.MCAP if fmt.endswith("mcap") else StoragePlugin.SQLITE3
        writer = W2(path, version=9, storage_plugin=plugin)
    msgs = [] if empty else bag_messages(ts, ros1, nan_cloud, nan_fraction)
    with writer:
        conns = {}
        for topic, msgtype, t, msg in sorted(msgs, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            data = ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)
            writer.write(conns[topic], int(round(t * 1e9)), data)


def write_pcd_ascii(path: Path, xyz: NDArray[np.float64], width: int | None = None) -> None:
    """An ASCII PCD; with `width`, organised (height = N / width), NaN kept as `nan`."""
    n = xyz.shape[0]
    w = width or n
    head = ["# .PCD v0.7", "VERSION 0.7", "FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 1",
            f"WIDTH {w}", f"HEIGHT {n // w}", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}", "DATA ascii"]
    rows = [" ".join("nan" if not np.isfinite(v) else f"{v:.6f}" for v in p) for p in xyz]
    path.write_text("\n".join(head + rows) + "\n")


def write_cloud(path: Path, xyz: NDArray[np.float64]) -> None:
    """PCD / PLY through Open3D, LAS / LAZ through laspy (scale 1 mm)."""
    if path.suffix in (".las", ".laz"):
        import laspy

        header = laspy.LasHeader(point_format=3, version="1.2")
        header.scales = np.array([0.001, 0.001, 0.001])
        header.offsets = np.zeros(3)
        las = laspy.LasData(header)
        las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        las.write(str(path))
        return
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    assert o3d.io.write_point_cloud(str(path), pc, write_ascii=False)


def sweep_points(i: int, n: int = 50) -> NDArray[np.float64]:
    """(n, 3) points of loose sweep i: a line along x at y = i (mm-exact for LAS)."""
    x = np.arange(n, dtype=np.float64) * 0.1
    return np.stack([x, np.full(n, float(i)), np.full(n, 0.5)], axis=1)


def sequence_times(n: int, start: float = T0, step: float = 0.1) -> Sequence[float]:
    return [start + step * i for i in range(n)]
