"""GNSS sources of a survey and their checks: gnss/track.csv here, NMEA, GPX and EXIF beside.

Every reader returns `Fixes`: the fixes of one file with the line (or frame,
or message) each came from, so that the checks of `check_fixes` (time order,
jumps and speeds by GeographicLib geodesic distances, through
`pipeline.geodesy`) name the line of the bad fix.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.geodesy import geodesic_distance_m
from pipeline.survey.config import ValidateConfig
from pipeline.survey.problems import Problems
from pipeline.survey.tables import read_table
from pipeline.types import GnssTrack


@dataclass
class Fixes:
    """The good fixes of one GNSS file, in file order."""

    file: Path
    source: str  # registry format name
    t: list[float] = field(default_factory=list)
    lat: list[float] = field(default_factory=list)
    lon: list[float] = field(default_factory=list)
    alt: list[float] = field(default_factory=list)
    h_acc_m: list[float] = field(default_factory=list)
    where: list[str] = field(default_factory=list)  # "line 12" of each fix
    dropped_no_fix: int = 0  # fixes the receiver marked as "no fix" (GGA quality 0, NavSatFix status -1)

    def append(self, t: float, lat: float, lon: float, alt: float, h_acc: float, where: str) -> None:
        self.t.append(t)
        self.lat.append(lat)
        self.lon.append(lon)
        self.alt.append(alt)
        self.h_acc_m.append(h_acc)
        self.where.append(where)

    def __len__(self) -> int:
        return len(self.t)


def valid_lat_lon(file: Path, where: str, lat: float, lon: float, problems: Problems) -> bool:
    """Report a latitude outside [-90, 90] or a longitude outside [-180, 180]."""
    ok = True
    if not (np.isfinite(lat) and -90.0 <= lat <= 90.0):
        problems.add(file, where, f"latitude {lat} is outside [-90, 90]")
        ok = False
    if not (np.isfinite(lon) and -180.0 <= lon <= 180.0):
        problems.add(file, where, f"longitude {lon} is outside [-180, 180]")
        ok = False
    return ok


def read_track_csv(path: Path, problems: Problems) -> Fixes:
    """gnss/track.csv: t,lat,lon,alt[,h_acc_m]."""
    fixes = Fixes(path, "track-csv")
    table = read_table(path, {"t": "float", "lat": "float", "lon": "float", "alt": "float"}, problems, {"h_acc_m": "float"})
    if table is None:
        return fixes
    h_acc = table.floats.get("h_acc_m", np.full(len(table), np.nan))
    for i in range(len(table)):
        lat, lon = float(table.floats["lat"][i]), float(table.floats["lon"][i])
        if not valid_lat_lon(path, table.where(i), lat, lon, problems):
            continue
        if h_acc[i] < 0:
            problems.add(path, table.where(i), f"h_acc_m {h_acc[i]} is negative")
            continue
        fixes.append(float(table.floats["t"][i]), lat, lon, float(table.floats["alt"][i]), float(h_acc[i]), table.where(i))
    return fixes


def check_fixes(fixes: Fixes, config: ValidateConfig, problems: Problems) -> None:
    """Time order, jumps and speeds between consecutive fixes of one file."""
    if len(fixes) < 2:
        return
    t = np.asarray(fixes.t)  # (N,)
    dt = np.diff(t)  # (N-1,)
    for i in np.flatnonzero(dt <= 0):
        problems.add(fixes.file, fixes.where[i + 1], f"fix time {t[i + 1]!r} is not after {t[i]!r} of {fixes.where[i]}: out of order")
    lat, lon = np.asarray(fixes.lat), np.asarray(fixes.lon)
    dist = np.asarray(geodesic_distance_m(lat[:-1], lon[:-1], lat[1:], lon[1:]), dtype=np.float64)  # (N-1,)
    for k in range(len(dist)):
        step = float(dt[k])
        if step <= 0:
            continue
        d, where, before = float(dist[k]), fixes.where[k + 1], fixes.where[k]
        if d > config.max_jump_m and step <= config.jump_check_max_gap_s:
            problems.add(fixes.file, where, f"GNSS jump of {d:.1f} m in {step:.3g} s from {before} (max_jump_m = {config.max_jump_m:g})")
        elif d >= config.speed_check_min_distance_m and d / step > config.max_speed_mps:
            problems.add(fixes.file, where, f"GNSS speed {d / step:.1f} m/s ({d:.1f} m in {step:.3g} s) from {before} is over max_speed_mps = {config.max_speed_mps:g}")


def to_track(parts: list[Fixes]) -> GnssTrack | None:
    """One time-ordered track from the fixes of several files; None without fixes."""
    used = [p for p in parts if len(p)]
    if not used:
        return None

    def cat(name: str) -> NDArray[np.float64]:
        return np.concatenate([np.asarray(getattr(p, name), dtype=np.float64) for p in used])  # (N,)

    t = cat("t")
    order = np.argsort(t, kind="stable")
    return GnssTrack(
        t=t[order],
        lat=cat("lat")[order],
        lon=cat("lon")[order],
        alt=cat("alt")[order],
        h_acc_m=cat("h_acc_m")[order],
        source="+".join(dict.fromkeys(p.source for p in used)),
        n_no_fix=sum(p.dropped_no_fix for p in parts),
    )
