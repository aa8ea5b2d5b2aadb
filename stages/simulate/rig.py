"""The simulated platform's sensor mounts (rig.yaml) and their transforms.

Seed 001 §2.1 and Table 1: a mobile platform with three 2-D SICK lidars placed
left, centre and right, scanning across the row below them as it advances
(pushbroom); here with a 16-beam spinning lidar on top, a forward-down camera
(seed 000) and a GNSS antenna. Mounts are defined by rpy in degrees (extrinsic
roll about x, then pitch about y, then yaw about z: R = Rz Ry Rx, as
SURVEY_FORMAT.md reads rig.yaml), so the file holds exactly the numbers the
simulator used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stages.simulate.config import SimulateConfig

F64 = NDArray[np.float64]
TOPIC_TOP = "/lidar/top/points"
SCAN_TOPICS = {"left": "/lidar/left/scan", "centre": "/lidar/centre/scan", "right": "/lidar/right/scan"}


def rot_rpy(rpy_deg: tuple[float, float, float]) -> F64:
    """R (3, 3) = Rz(yaw) Ry(pitch) Rx(roll) for extrinsic roll, pitch, yaw in degrees."""
    r, p, y = np.deg2rad(rpy_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class Mount:
    """One sensor of rig.yaml."""

    name: str
    frame: str
    topic: str | None
    translation: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]

    @property
    def R(self) -> F64:
        """R_base_sensor (3, 3)."""
        return rot_rpy(self.rpy_deg)

    @property
    def t(self) -> F64:
        """Sensor origin in base_link (3,)."""
        return np.array(self.translation, dtype=np.float64)


def rig(config: SimulateConfig) -> dict[str, Mount]:
    """Every mount of the platform, by rig.yaml sensor name."""
    c = config
    a = c.pushbroom_side_tilt_deg
    h = c.pushbroom_height_m
    off = c.pushbroom_side_offset_m
    return {
        # optical frame: z forward pitched down, x right, y down
        "camera": Mount("camera", "camera", None, c.camera_translation, (-90.0 - c.camera_pitch_down_deg, 0.0, -90.0)),
        "lidar_top": Mount("lidar_top", "lidar_top", TOPIC_TOP, c.lidar_top_translation, (0.0, 0.0, 0.0)),
        # 2-D scanners: x (the scan's centre) down, scan plane across the row, z forward;
        # the side ones tilted outwards towards the neighbouring rows
        "lidar_left": Mount("lidar_left", "lidar_left", SCAN_TOPICS["left"], (0.0, off, h), (90.0, 90.0 - a, 90.0)),
        "lidar_centre": Mount("lidar_centre", "lidar_centre", SCAN_TOPICS["centre"], (0.0, 0.0, h), (0.0, 90.0, 0.0)),
        "lidar_right": Mount("lidar_right", "lidar_right", SCAN_TOPICS["right"], (0.0, -off, h), (90.0, 90.0 + a, 90.0)),
        "gnss": Mount("gnss", "gnss", None, c.gnss_translation, (0.0, 0.0, 0.0)),
    }


def rig_yaml(mounts: dict[str, Mount]) -> str:
    """rig.yaml text (SURVEY_FORMAT.md), one flow mapping per sensor."""
    lines = ["# Sensor mounts in base_link (x forward, y left, z up); rpy_deg: extrinsic roll x, pitch y, yaw z.",
             "sensors:"]
    for m in mounts.values():
        parts = [f"frame: {m.frame}"]
        if m.topic:
            parts.append(f"topic: {m.topic}")
        parts.append("translation: [" + ", ".join(_num(v) for v in m.translation) + "]")
        if any(m.rpy_deg):
            parts.append("rpy_deg: [" + ", ".join(_num(v) for v in m.rpy_deg) + "]")
        lines.append(f"  {m.name}: {{{', '.join(parts)}}}")
    return "\n".join(lines) + "\n"


def _num(v: float) -> str:
    return repr(float(v))
