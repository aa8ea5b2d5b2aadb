"""Minimal decoder of an Ouster OS-1 pcap (RNG15_RFL8_NIR8 lidar profile) into sweeps, for the real-data test only.

Follows the Ouster sensor documentation (firmware 2.3, "Lidar data format" and
"Coordinate frames and XYZ calculation"): a UDP packet is a 32-byte header,
16 columns of [12-byte column header: timestamp ns (u64), measurement id (u16),
status (u16)] + 128 pixels x 4 bytes [range 15 bits in 8 mm units, reflectivity,
NIR], and a 32-byte footer. Pixel (column m, beam i) with range r (mm):
  theta_e = 2 pi (1 - m / W), theta_a = -2 pi az_i / 360, phi = 2 pi alt_i / 360, n = origin offset
  x = (r - n) cos(theta_e + theta_a) cos(phi) + n cos(theta_e), y likewise with sin, z = (r - n) sin(phi)
then lidar_to_sensor_transform (mm). The survey readers own real formats; this only feeds the test.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
HEADER, FOOTER, COL_HEADER, PIXEL = 32, 32, 12, 4


def udp_payloads(pcap: Path, port: int) -> Iterator[bytes]:
    """UDP payloads to `port` of a classic little-endian pcap of Ethernet/IPv4 frames (no fragments)."""
    data = pcap.read_bytes()
    if struct.unpack("<I", data[:4])[0] != 0xA1B2C3D4:
        raise ValueError(f"{pcap}: not a little-endian microsecond pcap")
    off = 24
    while off + 16 <= len(data):
        incl = struct.unpack("<I", data[off + 8:off + 12])[0]
        frame = data[off + 16:off + 16 + incl]
        off += 16 + incl
        if struct.unpack(">H", frame[12:14])[0] != 0x0800:
            continue
        ip = frame[14:]
        ihl = (ip[0] & 15) * 4
        if ip[9] != 17:
            continue
        dport, ulen = struct.unpack(">HH", ip[ihl + 2:ihl + 6])
        if dport == port:
            yield ip[ihl + 8:ihl + ulen]


def sweeps(pcap: Path, meta_json: Path) -> Iterator[tuple[float, F64, F64]]:
    """(t, points (N, 3) sensor frame in metres, point_dt (N,)) per complete frame of the pcap."""
    meta = json.loads(meta_json.read_text())
    fmt = meta["data_format"]
    W, H, cols = fmt["columns_per_frame"], fmt["pixels_per_column"], fmt["columns_per_packet"]
    if fmt["udp_profile_lidar"] != "RNG15_RFL8_NIR8":
        raise ValueError(f"{meta_json}: profile {fmt['udp_profile_lidar']} not supported here")
    alt = np.deg2rad(np.asarray(meta["beam_altitude_angles"]))
    az = -np.deg2rad(np.asarray(meta["beam_azimuth_angles"]))
    n = float(meta["lidar_origin_to_beam_origin_mm"])
    T = np.asarray(meta["lidar_to_sensor_transform"], dtype=np.float64).reshape(4, 4)
    size = HEADER + cols * (COL_HEADER + H * PIXEL) + FOOTER
    frames: dict[int, list[tuple[F64, F64, F64]]] = {}
    order: list[int] = []
    for payload in udp_payloads(pcap, int(meta["udp_port_lidar"])):
        if len(payload) != size:
            continue
        frame_id = struct.unpack("<H", payload[2:4])[0]
        body = np.frombuffer(payload, np.uint8, cols * (COL_HEADER + H * PIXEL), HEADER).reshape(cols, -1)
        ts = body[:, :8].copy().view("<u8")[:, 0].astype(np.float64) * 1e-9
        mid = body[:, 8:10].copy().view("<u2")[:, 0].astype(np.float64)
        px = body[:, COL_HEADER:].copy().view("<u4").reshape(cols, H)
        rng_mm = (px & 0x7FFF).astype(np.float64) * 8.0
        if frame_id not in frames:
            frames[frame_id] = []
            order.append(frame_id)
        frames[frame_id].append((ts, mid, rng_mm))
    for fid in order:
        parts = frames[fid]
        if len(parts) * cols != W:  # an incomplete frame at either end of the capture
            continue
        ts = np.concatenate([p[0] for p in parts])
        mid = np.concatenate([p[1] for p in parts])
        r = np.concatenate([p[2] for p in parts])  # (W, H)
        theta = 2 * np.pi * (1 - mid / W)
        valid = r > 0
        rr = r - n
        x = rr * np.cos(theta[:, None] + az[None]) * np.cos(alt[None]) + n * np.cos(theta)[:, None]
        y = rr * np.sin(theta[:, None] + az[None]) * np.cos(alt[None]) + n * np.sin(theta)[:, None]
        z = rr * np.sin(alt)[None] * np.ones_like(theta)[:, None]
        xyz = np.stack([x, y, z], -1)[valid] / 1000.0  # metres
        xyz = xyz @ T[:3, :3].T + T[:3, 3] / 1000.0
        t0 = float(ts.min())
        dt = np.broadcast_to((ts - t0)[:, None], r.shape)[valid]
        yield t0, xyz, dt.astype(np.float64)
