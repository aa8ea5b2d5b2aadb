"""The seasonal merge step: the date just built, merged into the season of the version it extends.

ARCHITECTURE: the merge reads the parent version from the map store, not from
Dagster. The version a date extends is the newest one whose dates all come
before it (so a rerun of the latest date with changed inputs replaces that date
instead of adding it twice); a date older than the latest version's dates is
refused with a clear error, as the merge adds dates in order.

The date enters the merge (stages.season) as a DateMap in its own frame: its
base_link keyframe poses (camera map and rig), its GNSS fixes and, when the
lidar map was built, its plants. The cross-date constraint comes from the new
date's keyframes relocalised in the parent's camera map (stages.season.visual)
and, with plants on both dates, from plant-centre registration. The parent's
season.json holds the season's state, so the merge starts from the previous
version's optimised graph (issue 5, "cheap updates").
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.artefacts import StageResult
from pipeline.config import FarmmapConfig
from pipeline.errors import InputError
from pipeline.steps.common import gnss_fixes, read_csv
from pipeline.store import MapStore, MapVersion, load_map

F64 = NDArray[np.float64]
SEASON_JSON = "season.json"


@dataclass(eq=False)
class Merged:
    """The merge of one date: the stage's result, the version it extends, and what the step measured."""

    result: Any  # stages.season.SeasonResult
    parent: MapVersion | None
    corrections: dict[str, F64]  # date -> T_common_own, a similarity (the date's scale, then a rigid correction)
    previous_corrections: dict[str, F64]  # the parent's, for re-moving the parent's products
    report: dict[str, Any]
    frames: dict[str, F64]  # date -> its camera map's frame -> its frame in the season graph (a similarity)
    warps: dict[str, Any]  # date -> stages.season.DateWarp: its graph frame -> the common frame
    previous_warps: dict[str, Any]  # the parent's (rigid where the parent's products were moved rigidly)

    def poses_to_common(self, date: str, T: F64, t: F64) -> F64:
        """Camera poses (N, 4, 4, camera-to-world) of the date's camera map frame, taken at times t (N,), in the
        common frame (its warp)."""
        own = _moved_poses(np.asarray(T, dtype=np.float64).reshape(-1, 4, 4), self.frames[date])
        return self.warps[date].poses(own, t)

    def moved_poses(self, date: str, T: F64, t: F64) -> F64:
        """Camera poses (N, 4, 4) of an earlier date taken at times t (N,), as the parent placed them, where this
        merge places them."""
        return self.warps[date].poses(self.previous_warps[date].inverse_poses(T, t), t)

    def index_moves(self, date: str, t: F64, observer: np.ndarray, point: np.ndarray, n_points: int,
                    earlier: bool) -> tuple[F64, F64]:
        """The transforms (K, 4, 4) of a relocalisation index's keyframe centres (taken at times t (K,)) and
        (n_points, 4, 4) of its 3-D points (seen by keyframe observer[m] as point[m]): from the date's camera map
        frame into the common one, or (earlier) from where the parent put them to where this merge does."""
        new = self.warps[date]
        centres, points = new.at(t), new.observed(observer, point, t, n_points)
        if earlier:
            old = self.previous_warps[date]
            return (centres @ np.linalg.inv(old.at(t)),
                    points @ np.linalg.inv(old.observed(observer, point, t, n_points)))
        return centres @ self.frames[date], points @ self.frames[date]


def base_version(store: MapStore, field: str, date: str) -> MapVersion | None:
    """The version date D extends: LATEST when all its dates are before D; when D is LATEST's newest date (a rerun
    with changed inputs), the newest ancestor without it. InputError when LATEST holds a date after D."""
    name = store.latest(field)
    if name is None:
        return None
    version = load_map(store, field, name)
    if version.dates and max(version.dates) > date:
        raise InputError(f"{store.version_path(field, name)}: date {date} is older than the map's dates "
                         f"{version.dates}: the seasonal merge adds dates in order (rebuild the season from its first date)")
    while version.dates and max(version.dates) >= date:
        if version.parent is None:
            return None
        version = load_map(store, field, version.parent)
    return version


def _camera_keyframes(sfm: StageResult) -> tuple[list[str], F64, F64]:
    """Image names, times (K,) and camera-to-world poses (K, 4, 4) of the camera map, in time order."""
    from pipeline.steps.camera import camera_keyframes

    rows, t, T = camera_keyframes(sfm.path / "keyframes.csv")
    return [r["image"] for r in rows], t, T


def _plant_centres(plants: StageResult, rows: list[dict[str, str]]) -> F64:
    """The date's plant centres (N, 3) in its own frame: x, y and the ground height there (plants.geojson's
    z_ground), or (N, 2) when that file has no heights.

    The height matters horizontally: a date's own frame sits metres above or below the field (its GNSS height
    bias) and the merge's correction of it tilts by up to 0.6 deg, so a centre taken at z = 0 moves sideways by
    height x tilt: 1-2.6 cm between two full demo dates, all of it the same way."""
    xy = np.array([[float(r["x"]), float(r["y"])] for r in rows]).reshape(-1, 2)
    path = plants.path / "plants.geojson"
    if not path.exists():
        return xy
    props = [f["properties"] for f in json.loads(path.read_text()).get("features", [])]
    z = [pr.get("z_ground") for pr in props]
    same = len(props) == len(rows) and all(pr.get("plant_id") == r["plant_id"] for pr, r in zip(props, rows))
    if not same or any(v is None for v in z):
        return xy
    return np.column_stack([xy, np.asarray(z, dtype=np.float64)])


def _moved_poses(T: F64, F: F64) -> F64:
    """Poses (K, 4, 4) with their positions moved by the similarity F (4, 4: s I, t) and their rotations kept."""
    out = np.array(T, dtype=np.float64, copy=True)
    out[:, :3, 3] = out[:, :3, 3] @ F[:3, :3].T + F[:3, 3]
    return out


def date_map(date: str, ingest: StageResult, sfm: StageResult, plants: StageResult | None, config: FarmmapConfig,
             gpc: Any = None, lidar_frame: F64 | None = None, lidar_trajectory: Any = None):
    """The date's DateMap (own frame): base_link keyframe poses, GNSS fixes, plants (none without the lidar map)
    and the posts of its G-PC (none without one, or with season.structure.enabled off); lidar_trajectory: a
    function of times (K,) -> the lidar trajectory's positions (K, 3) there (pipeline.steps.lidar.lidar_positions),
    which places the lidar map in the season, or None.

    lidar_frame (4, 4): the similarity from the camera map's frame to the lidar map's (pipeline.steps.lidar
    camera_to_lidar: the lidar's metric scale of the camera map), applied to the keyframes so that both maps of
    the date share the DateMap's frame; None: the identity."""
    from stages.season import DateGnss, DateMap, DatePlants, post_centres

    _, t, T_cam = _camera_keyframes(sfm)
    if lidar_frame is not None:
        T_cam = _moved_poses(T_cam, lidar_frame)
    rig = json.loads((ingest.path / "rig.json").read_text())
    T_base = T_cam @ np.linalg.inv(np.asarray(rig["camera"], float)) if "camera" in rig else T_cam
    keep = np.concatenate([[True], np.diff(t) > 0])
    fixes = gnss_fixes(ingest, config)
    gnss = None
    if fixes is not None:  # the antenna's fixes, moved to base_link by the lever arm turned with the nearest keyframe
        xyz = fixes.xyz
        if "gnss" in rig:
            near = np.clip(np.searchsorted(t[keep], fixes.t), 0, int(keep.sum()) - 1)
            lever = np.asarray(rig["gnss"], float)[:3, 3]
            xyz = xyz - np.einsum("nij,j->ni", T_base[keep][near, :3, :3], lever)
        gnss = DateGnss(fixes.t, xyz, fixes.sigma)
    if plants is not None and (plants.path / "plants.csv").exists():
        rows = read_csv(plants.path / "plants.csv")
        p = DatePlants(_plant_centres(plants, rows), np.array([float(r["radius_m"]) for r in rows]),
                       np.array([float(r["height_m"]) for r in rows]))
    else:
        p = DatePlants(np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    structure = None
    if gpc is not None and config.season.structure.enabled:
        structure = post_centres(gpc.points[~gpc.is_ground], gpc.ground_height_at, config.season.structure)
    lidar_xyz = lidar_trajectory(t[keep]) if lidar_trajectory is not None else None
    return DateMap(date, t[keep], T_base[keep], p, gnss, structure, lidar_xyz=lidar_xyz)


def _visual(parent: MapVersion, ref_date: str, parent_warp: Any, ref_keyframes: tuple[F64, F64], date: str,
            keyframes: StageResult, sfm: StageResult, config: FarmmapConfig, lidar_frame: F64):
    """The visual cross-date constraints (stages.season.visual_constraints): up to visual.max_keyframes of the
    date's keyframes relocalised in the parent's camera map (its relocalisation indices, newest date first, as
    pipeline.localize answers), taken back into ref_date's frame in the season by the parent's warp of it
    (parent_warp, stages.season.DateWarp) at the time of ref_date's season keyframe nearest each answer
    (ref_keyframes: their times (K,) and poses (K, 4, 4) in the parent's frame); the date's keyframes are taken in
    its lidar map's frame (lidar_frame, as date_map)."""
    import cv2

    from pipeline.localize import reloc_indices
    from stages.reloc import Relocalizer, load_index, localize_in_order
    from stages.season import visual_constraints

    indices = reloc_indices(parent.files, parent.dates)
    if not indices:
        return [], {"ok": False, "reason": f"version {parent.name} has no relocalisation index"}
    relocs = [(d, Relocalizer(load_index(parent.local_path(rel).parent), config.reloc, None)) for d, rel in indices]
    names, _, T_cam = _camera_keyframes(sfm)
    T_cam = _moved_poses(T_cam, lidar_frame)
    pick = np.unique(np.linspace(0, len(names) - 1, min(config.season.visual.max_keyframes, len(names))).astype(int))
    own, prev = [], []
    for i in pick:
        bgr = cv2.imread(str(keyframes.path / "images" / names[i]))
        if bgr is None:
            continue
        _, answer = localize_in_order(relocs, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        if answer.ok:
            own.append(T_cam[i])
            prev.append(answer.T_world_cam)
    prev_T = np.array(prev).reshape(-1, 4, 4)
    ref_t, ref_T = ref_keyframes
    near = (np.argmin(np.linalg.norm(prev_T[:, None, :2, 3] - ref_T[None, :, :2, 3], axis=2), axis=1)
            if len(prev_T) else np.zeros(0, dtype=np.int64))
    prev_ref = parent_warp.inverse_poses(prev_T, ref_t[near])
    constraints, report = visual_constraints(np.array(own).reshape(-1, 4, 4), prev_ref, np.eye(4), ref_date, date,
                                             config.season.visual)
    return constraints, {**report, "tried": int(len(pick)), "relocalised": len(own)}


def merge_date(store: MapStore, field: str, date: str, config: FarmmapConfig, ingest: StageResult,
               keyframes: StageResult, sfm: StageResult, plants: StageResult | None, gpc: Any = None,
               lidar_frame: F64 | None = None, lidar_trajectory: Any = None) -> Merged:
    """Merge the date into the season of the version it extends (a new season when there is none); gpc: the
    date's loaded G-PC (stages.gpc.Gpc), whose posts anchor the registration, or None; lidar_frame: the camera
    map frame -> lidar map frame similarity (date_map), None: the identity; lidar_trajectory: date_map's.

    Each date's frame in the season (season.json "frames") is its camera map's frame moved by lidar_frame (the
    lidar's metric scale), then scaled by the visual fit to the season; its correction (own camera map frame ->
    common) is the merge's rigid correction times that frame."""
    from stages.season import SeasonState, merge_season, season_warps
    from stages.season.types import scaled_date_map

    parent = base_version(store, field, date)
    if parent is not None and SEASON_JSON not in parent.files:
        parent = None  # a version from before the seasonal merge: the season starts again with this date
    state, previous_corr, constraints, visual = None, {}, [], {"ok": False, "reason": "first date of the season"}
    S = np.eye(4) if lidar_frame is None else np.asarray(lidar_frame, dtype=np.float64)
    scales: dict[str, float] = {}
    frames: dict[str, F64] = {}
    previous_warps: dict[str, Any] = {}
    if parent is not None:
        season = parent.read_json(SEASON_JSON)
        state = SeasonState.from_dict(season["state"])
        previous_corr = {d: np.asarray(T, float) for d, T in season["corrections"].items()}
        scales = {d: float(v) for d, v in season.get("scales", {}).items()}
        frames = {d: np.asarray(season["frames"][d], float) if d in season.get("frames", {}) else _scaling(scales.get(d, 1.0))
                  for d in previous_corr}  # a version from before the frames: the visual scale alone
        rigid = {d: previous_corr[d] @ np.linalg.inv(frames[d]) for d in previous_corr}  # from its frame in the season
        previous_warps = season_warps(state, bool(season.get("warp", False)), rigid)
        ref_date = state.dates[-1]
        ref_keyframes = (state.keyframes[-1].t, state.poses[-1])
        constraints, visual = _visual(parent, ref_date, previous_warps[ref_date], ref_keyframes, date, keyframes, sfm,
                                      config, S)
    # the date's own frame at the season's scale: the visual fit's, when it tied the date to the season
    scales[date] = float(visual["scale"]) if constraints else 1.0
    frames[date] = _scaling(scales[date]) @ S
    dm = scaled_date_map(date_map(date, ingest, sfm, plants, config, gpc, S, lidar_trajectory), scales[date])
    result = merge_season([dm], config.season, previous=state, constraints=constraints)
    report = {"parent": parent.name if parent else None, "visual": visual, "scales": dict(scales),
              "frames": {d: F.tolist() for d, F in frames.items()},
              "posts": 0 if dm.structure is None else len(dm.structure), **result.report}
    corrections = {d: np.asarray(C, float) @ frames[d] for d, C in result.corrections.items()}
    warps = season_warps(result.state, config.season.warp, result.corrections)
    report["warp"] = config.season.warp
    return Merged(result, parent, corrections, previous_corr, report, frames, warps, previous_warps)


def _scaling(s: float) -> F64:
    """diag(s, s, s, 1): a date's own frame scaled about its origin."""
    return np.diag([s, s, s, 1.0])


def season_json(merged: Merged) -> dict[str, Any]:
    """season.json of the version: the state the next merge starts from (its dates in their scaled own frames),
    each date's correction (own frame -> common: a similarity, the date's scale times the merge's rigid
    correction), each date's scale, and warp: the relocalisation indices and keyframes.csv were bent by the state's
    graph (stages.season.warp; false: moved by the corrections alone), which the next merge undoes."""
    return {"state": merged.result.state.to_dict(),
            "corrections": {d: np.asarray(T).tolist() for d, T in merged.corrections.items()},
            "scales": merged.report.get("scales", {}), "frames": merged.report.get("frames", {}),
            "warp": bool(merged.report.get("warp", False))}
