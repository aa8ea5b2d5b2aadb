"""Survey ingest: streams into field ENU and their summary (see summary.py)."""

from stages.ingest.config import IngestConfig
from stages.ingest.summary import (
    GnssEnu,
    field_area,
    frames_summary,
    gnss_summary,
    gnss_to_enu,
    resolve_field,
    sweeps_summary,
)

__all__ = ["IngestConfig", "GnssEnu", "field_area", "frames_summary", "gnss_summary", "gnss_to_enu",
           "resolve_field", "sweeps_summary"]
