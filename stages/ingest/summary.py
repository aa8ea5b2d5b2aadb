"""Ingest: a survey's sensor streams in the field ENU frame, and their summary.

Pure functions over the typed streams that pipeline.survey reads. GNSS goes to
field ENU through PROJ's topocentric conversion (pipeline.geodesy.LocalFrame);
lengths and areas are geodesic (GeographicLib), as the foundation issue asks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline import geodesy
from pipeline.field import FieldConfig
from pipeline.types import GnssTrack
from stages.ingest.config import IngestConfig


@dataclass(frozen=True)
class GnssEnu:
    """GNSS fixes in field ENU."""

    t: NDArray[np.float64]  # (N,) s
    enu: NDArray[np.float64]  # (N, 3) m
    h_acc_m: NDArray[np.float64]  # (N,) NaN where unknown


def gnss_to_enu(track: GnssTrack, frame: geodesy.LocalFrame) -> GnssEnu:
    """Fixes of `track` in the ENU frame `frame`."""
    e, n, u = frame.to_enu(track.lat, track.lon, track.alt)
    return GnssEnu(t=np.asarray(track.t, float), enu=np.column_stack([e, n, u]), h_acc_m=np.asarray(track.h_acc_m, float))


def gnss_summary(track: GnssTrack, config: IngestConfig) -> dict[str, object]:
    """Fix count, rate, geodesic path length and dropouts of a GNSS track."""
    t = np.asarray(track.t, float)
    out: dict[str, object] = {"fixes": int(t.size), "source": track.source}
    if t.size < 2:
        return out
    dt = np.diff(t)
    median_dt = float(np.median(dt))
    gaps = dt > config.gnss_gap_factor * median_dt
    out.update(
        rate_hz=round(1.0 / median_dt, 3) if median_dt > 0 else None,
        duration_s=round(float(t[-1] - t[0]), 3),
        path_length_m=round(geodesy.path_length_m(np.asarray(track.lat), np.asarray(track.lon)), 3),
        dropouts=int(gaps.sum()),
        dropout_s=round(float(dt[gaps].sum()), 3),
        h_acc_median_m=float(np.nanmedian(track.h_acc_m)) if np.isfinite(track.h_acc_m).any() else None,
    )
    return out


def frames_summary(frame_times: NDArray[np.float64]) -> dict[str, object]:
    """Frame count, duration and rate of the camera stream."""
    t = np.asarray(frame_times, float)
    out: dict[str, object] = {"frames": int(t.size)}
    if t.size >= 2:
        out.update(duration_s=round(float(t[-1] - t[0]), 3), fps=round(float(1.0 / np.median(np.diff(t))), 3))
    return out


def sweeps_summary(sweep_index: list[tuple[float, str]]) -> dict[str, object]:
    """Sweep count and rate per lidar sensor."""
    by_sensor: dict[str, list[float]] = {}
    for t, sensor in sweep_index:
        by_sensor.setdefault(sensor, []).append(t)
    out: dict[str, object] = {}
    for sensor, times in sorted(by_sensor.items()):
        ts = np.sort(np.asarray(times))
        rate = float(1.0 / np.median(np.diff(ts))) if ts.size >= 2 else None
        out[sensor] = {"sweeps": int(ts.size), "rate_hz": round(rate, 3) if rate else None}
    return out


def field_area(field: FieldConfig) -> dict[str, float] | None:
    """Geodesic area of the field outline in m², hectares and acres."""
    if not field.boundary:
        return None
    lat = np.array([p[0] for p in field.boundary])
    lon = np.array([p[1] for p in field.boundary])
    return {
        "m2": round(geodesy.polygon_area_m2(lat, lon), 2),
        "hectares": round(geodesy.area_hectares(lat, lon), 4),
        "acres": round(geodesy.area_acres(lat, lon), 4),
    }


def resolve_field(field: FieldConfig | None, name: str, track: GnssTrack | None) -> FieldConfig:
    """The survey's field config, or the defaults: origin at the first GNSS fix, else unreferenced."""
    if field is not None and field.origin is not None:
        return field
    first = (float(track.lat[0]), float(track.lon[0]), float(track.alt[0])) if track is not None and len(track.t) else None
    default = FieldConfig.default_for(name, first)
    if field is None:
        return default
    return field.model_copy(update={"origin": default.origin, "referenced": default.referenced})
