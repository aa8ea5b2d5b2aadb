"""Stage reports as Dagster metadata: nested dicts flattened to dotted keys."""

from __future__ import annotations

from typing import Any

import dagster as dg


def report_metadata(report: dict[str, Any], prefix: str = "") -> dict[str, dg.MetadataValue]:
    out: dict[str, dg.MetadataValue] = {}
    for key, value in report.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(report_metadata(value, f"{name}."))
        elif isinstance(value, bool) or value is None:
            out[name] = dg.MetadataValue.text(str(value))
        elif isinstance(value, int):
            out[name] = dg.MetadataValue.int(value)
        elif isinstance(value, float):
            out[name] = dg.MetadataValue.float(value)
        else:
            out[name] = dg.MetadataValue.text(str(value))
    return out
