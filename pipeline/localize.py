"""Robot-facing localisation against a published map version (MAP_FORMAT.md "Localisation answer").

`localize_image(store, field, image, version="latest")` loads the version
through `pipeline.load_map` (checksums verified), relocalises the image with the
version's relocalisation index and returns the answer JSON that the CLI prints.
A failed localisation is `{"ok": false, "reason": ...}`, never a position.

The answer is the robot's base_link, not the camera: the version's rig.json holds
the camera mount T_base_camera, and base_link = T_world_camera @ inv(T_base_camera)
(`"frame": "base_link"`). A version without rig.json (published before the rig was
kept) answers the camera centre and says so (`"frame": "camera"`). The cell is the
base_link's cell; the direction is the camera's forward axis binned as the grid
stage bins keyframes (MAP_FORMAT.md "Directions").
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


def answer_pose(T_world_cam: NDArray[np.float64], rig: dict[str, Any] | None) -> tuple[NDArray[np.float64], str, float]:
    """The pose an answer gives: base_link (4, 4) when the rig has the camera mount, else the camera; its frame name,
    and the heading of its forward axis (base_link x, or the camera's optical z) in degrees CCW from east."""
    if rig is not None and "camera" in rig:
        T = T_world_cam @ np.linalg.inv(np.asarray(rig["camera"], float))
        forward, frame = T[:3, 0], "base_link"
    else:
        T, forward, frame = T_world_cam, T_world_cam[:3, 2], "camera"
    return T, frame, float(np.degrees(np.arctan2(forward[1], forward[0])))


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
    T, frame, yaw = answer_pose(result.T_world_cam, version.read_json("rig.json") if "rig.json" in version.files else None)
    x, y, z = (float(v) for v in T[:3, 3])
    cells = {key: [int(v) for v in cell_of(grid, np.array([x, y]))] for key, grid in grids.items()}
    first = grids[min(grids)] if grids else None
    return {"ok": True, "x": round(x, 3), "y": round(y, 3), "z": round(z, 3), "yaw_deg": round(yaw, 2), "frame": frame,
            "cell": cells, "direction": direction_of(first, result.T_world_cam[:3, :3]) if first else None,
            "inliers": int(result.inliers), "map_version": version.name}


def localize_image(store: str | Path, field: str, image: Path, version: str = "latest") -> dict[str, Any]:
    """Load the map version and localise the image file in it."""
    import cv2

    bgr = cv2.imread(str(image))
    if bgr is None:
        raise InputError(f"{image}: not a readable image")
    return answer_for(load_map(store, field, version), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
