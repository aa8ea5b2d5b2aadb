"""farmmap's shared layer. Robots load a map with `pipeline.load_map(store, field, version="latest")` and localise a
point cloud in it with `pipeline.localize_cloud(store, field, cloud, version="latest", guess=None)`."""

from __future__ import annotations

# pycolmap 4.2.1 exports its own zlib deflate symbols: if it loads before zlib, a later PNG or
# zlib write in the same process aborts (free(): invalid pointer). Loading zlib first avoids it.
import zlib  # noqa: F401
from typing import Any


def __getattr__(name: str) -> Any:
    # Lazy, so that `import pipeline.geodesy` in a stage does not pull in the store and fsspec.
    if name in ("load_map", "MapStore"):
        from pipeline import store

        return getattr(store, name)
    if name == "localize_cloud":  # pipeline.localize_cloud(store, field, cloud, version="latest", guess=None)
        from pipeline.localize import localize_cloud

        return localize_cloud
    raise AttributeError(f"module 'pipeline' has no attribute {name!r}")
