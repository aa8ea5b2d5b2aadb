"""Robot-facing localisation against a published map version (MAP_FORMAT.md "Localisation answer").

`localize_image(store, field, image, version="latest")` loads the version
through `pipeline.load_map` (checksums verified), relocalises the image with the
version's relocalisation index and returns the answer JSON that the CLI prints.
A failed localisation is `{"ok": false, "reason": ...}`, never a position.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import InputError
from pipeline.store import MapVersion, load_map


def _grids(version: MapVersion) -> dict[str, Any]:
    from stages.grid import io as grid_io

    out = {}
    for rel in sorted(version.files):
        if rel.startswith("grid/occupancy_") and rel.endswith("cm.json"):
            grid = grid_io.grid_from_json(version.read_json(rel), source=rel)
            out[grid.key] = grid
    return out


def answer_for(version: MapVersion, image_rgb: NDArray[np.uint8]) -> dict[str, Any]:
    """The localisation answer of one image (H, W, 3) RGB in `version`."""
    from stages.grid import cell_of, direction_of
    from stages.reloc import RelocConfig, Relocalizer, load_index

    if "reloc/reloc_index.npz" not in version.files:
        return {"ok": False, "reason": f"map version {version.name} has no relocalisation index",
                "map_version": version.name}
    index = load_index(version.local_path("reloc/reloc_index.npz").parent)
    result = Relocalizer(index, RelocConfig(), None).localize(image_rgb)
    if not result.ok:
        return {"ok": False, "reason": result.reason, "map_version": version.name}
    grids = _grids(version)
    x, y, z = (float(v) for v in result.position)
    cells = {key: [int(v) for v in cell_of(grid, np.array([x, y]))] for key, grid in grids.items()}
    first = grids[min(grids)] if grids else None
    return {"ok": True, "x": round(x, 3), "y": round(y, 3), "z": round(z, 3), "yaw_deg": round(float(result.yaw_deg), 2),
            "cell": cells, "direction": direction_of(first, result.T_world_cam[:3, :3]) if first else None,
            "inliers": int(result.inliers), "map_version": version.name}


def localize_image(store: str | Path, field: str, image: Path, version: str = "latest") -> dict[str, Any]:
    """Load the map version and localise the image file in it."""
    import cv2

    bgr = cv2.imread(str(image))
    if bgr is None:
        raise InputError(f"{image}: not a readable image")
    return answer_for(load_map(store, field, version), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
