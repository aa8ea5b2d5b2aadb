"""The tests' short-survey config, and readers of a simulated survey written independently of pipeline.survey."""

from __future__ import annotations

import csv
import datetime as dt
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from pipeline.geodesy import LocalFrame
from stages.simulate.config import SimulateConfig
from stages.simulate.rig import rot_rpy

ROOT = Path(__file__).resolve().parents[3]
DATES = [dt.date(2018, 5, 4), dt.date(2018, 6, 15)]
# a short survey: 8 s of driving (the first second standing still), a slow camera
SHORT = dict(duration_s=8.0, camera_fps=2.0, gnss_dropouts=2, gnss_dropout_s=1.0, gnss_rtk_float_s=1.0,
             station_spacing_m=1.0, workers=0)
SEED = 3  # between DATES this seed's field loses some plants and gains replants


def short_config(**overrides: object) -> SimulateConfig:
    return SimulateConfig(**{"seed": SEED, "dates": DATES, **SHORT, **overrides})


def table(path: Path) -> dict[str, list[str]]:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: [r[k] for r in rows] for k in rows[0]} if rows else {}


def floats(path: Path, *cols: str) -> list[NDArray[np.float64]]:
    t = table(path)
    return [np.array(t[c], dtype=np.float64) for c in cols]


class Truth:
    """Ground-truth base_link poses, interpolated (positions linearly, rotations by slerp)."""

    def __init__(self, survey: Path) -> None:
        t, x, y, z, qw, qx, qy, qz = floats(survey / "ground_truth" / "trajectory.csv", *"t x y z qw qx qy qz".split())
        self.t, self.p = t, np.stack([x, y, z], 1)
        self.slerp = Slerp(t, Rotation.from_quat(np.stack([qx, qy, qz, qw], 1)))

    def at(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        t = np.clip(t, self.t[0], self.t[-1])
        p = np.stack([np.interp(t, self.t, self.p[:, k]) for k in range(3)], 1)
        return p, self.slerp(t).as_matrix()


def mounts(survey: Path) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """rig.yaml sensor -> (R_base_sensor (3, 3), t (3,))."""
    sensors = yaml.safe_load((survey / "rig.yaml").read_text())["sensors"]
    return {k: (rot_rpy(tuple(v.get("rpy_deg", (0, 0, 0)))), np.array(v["translation"], float))
            for k, v in sensors.items()}


def nmea_fixes(survey: Path, frame: LocalFrame, date: dt.date) -> dict[str, NDArray]:
    """GGA fixes (quality > 0): t (UTC epoch), ENU (N, 3), quality (N,)."""
    ts, lat, lon, alt, q = [], [], [], [], []
    for line in (survey / "gnss" / "receiver.nmea").read_text().splitlines():
        f = line.split("*")[0].split(",")
        if not f[0].endswith("GGA") or f[6] == "0":
            continue
        hh, mm, ss = int(f[1][:2]), int(f[1][2:4]), float(f[1][4:])
        ts.append(dt.datetime(date.year, date.month, date.day, hh, mm, tzinfo=dt.timezone.utc).timestamp() + ss)
        la = int(f[2][:2]) + float(f[2][2:]) / 60
        lo = int(f[4][:3]) + float(f[4][3:]) / 60
        lat.append(la if f[3] == "N" else -la)
        lon.append(lo if f[5] == "E" else -lo)
        alt.append(float(f[9]) + float(f[11] or 0.0))
        q.append(int(f[6]))
    e, n, u = frame.to_enu(np.array(lat), np.array(lon), np.array(alt))
    return {"t": np.array(ts), "enu": np.stack([e, n, u], 1), "quality": np.array(q)}


def read_pcd(path: Path) -> NDArray[np.float32]:
    raw = path.read_bytes()
    head, _, body = raw.partition(b"DATA binary\n")
    n = int([ln for ln in head.decode().splitlines() if ln.startswith("POINTS")][0].split()[1])
    return np.frombuffer(body, dtype="<f4").reshape(n, 3)
