"""farmmap's shared layer. Robots load a map with `pipeline.load_map(store, field, version="latest")`."""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    # Lazy, so that `import pipeline.geodesy` in a stage does not pull in the store and fsspec.
    if name in ("load_map", "MapStore"):
        from pipeline import store

        return getattr(store, name)
    raise AttributeError(f"module 'pipeline' has no attribute {name!r}")
