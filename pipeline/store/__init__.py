"""The map store (MAP_FORMAT.md): immutable versions, atomic publish, verified loading.

`MapStore` publishes and lists versions on local disk or any fsspec URL;
`load_map` is the robots' call (verifies every checksum); `diff_versions`
tells what changed between two versions.
"""

from __future__ import annotations

from pipeline.store.diff import diff_versions
from pipeline.store.errors import StoreError, StoreLocked, TamperedVersion
from pipeline.store.loader import MapVersion, load_map
from pipeline.store.manifest import FORMAT, ManifestFields
from pipeline.store.store import MapStore, Parent, VersionInfo

__all__ = [
    "FORMAT",
    "ManifestFields",
    "MapStore",
    "MapVersion",
    "Parent",
    "StoreError",
    "StoreLocked",
    "TamperedVersion",
    "VersionInfo",
    "diff_versions",
    "load_map",
]
