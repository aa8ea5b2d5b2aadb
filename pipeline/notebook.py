"""What the notebooks (notebooks/*.py) share: their inputs from the environment.

FARMMAP_STORE (default data/maps; an fsspec URL is used as it is), FARMMAP_FIELD
(demo), FARMMAP_VERSION (latest) and FARMMAP_FIGURES (data/figures). Relative
paths are taken from the repository root (the nearest folder up from the working
directory that holds pyproject.toml: `jupyter execute` runs a notebook in
notebooks/), else from the working directory.
"""

from __future__ import annotations

import os
from pathlib import Path

from pipeline.store import MapVersion, load_map


def notebook_inputs(name: str) -> tuple[MapVersion, Path, str | Path, str]:
    """The version to read (through load_map: checksums verified), the figures folder of notebook `name`
    (created), the store and the field."""
    root = next((p for p in (Path.cwd(), *Path.cwd().parents) if (p / "pyproject.toml").is_file()), Path.cwd())
    store_env = os.environ.get("FARMMAP_STORE", "data/maps")
    store: str | Path = store_env if "://" in store_env else root / store_env
    field = os.environ.get("FARMMAP_FIELD", "demo")
    figures = root / os.environ.get("FARMMAP_FIGURES", "data/figures") / name
    figures.mkdir(parents=True, exist_ok=True)
    return load_map(store, field, os.environ.get("FARMMAP_VERSION", "latest")), figures, store, field


def save_figure(fig, folder: Path, name: str) -> Path:  # noqa: ANN001 - a matplotlib Figure
    """folder/<name>.png of a matplotlib figure (closed after), printed so the notebook's output lists it."""
    import matplotlib.pyplot as plt

    path = folder / f"{name}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    print("saved", path)
    return path

