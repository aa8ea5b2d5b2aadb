"""The relocalisation index of a camera map: per keyframe, the SIFT descriptors that observe a 3-D point, and a
global descriptor for retrieval (hloc's database side: `extract_features` + `triangulation`'s 2-D/3-D links).

`build_reloc_index` takes the SfM model's registered keyframes
(`pycolmap.Reconstruction.images`, `Image.points2D[i].point3D_id`) and their
features, read from the SfM database (`pycolmap.Database.read_keypoints` /
`read_descriptors`, keypoint i is points2D[i]) or, without it, re-extracted
with `pycolmap.FeatureExtractor` and tied to points2D by position (<= 1 px).
Only keypoints with a 3-D point are kept for matching; all of them feed the
global descriptor. `save_index` / `load_index` keep it in one npz (no pickle),
so the robot needs neither the database nor the keyframe images.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap
from numpy.typing import NDArray
from scipy.spatial import cKDTree  # type: ignore[import-untyped]

from stages.reloc.config import RelocConfig
from stages.reloc.errors import RelocError
from stages.reloc.features import database_features, extract, extractor, read_image_gray
from stages.reloc.retrieval import SIFT_SCALE, fit_vocabulary, thumbnail, vlad

INDEX_FILE = "reloc_index.npz"
FORMAT = "farmmap-reloc-index/1"
ARRAYS = ("centres", "descriptors", "point_index", "offsets", "points_xyz", "point3D_ids", "global_descriptors",
          "vocabulary")
VOCABULARY_SAMPLE = 200_000  # descriptors the VLAD k-means is fitted on (a random subset beyond this)


@dataclass(eq=False)
class RelocIndex:
    """What localisation needs of the camera map. Keyframe k's matchable rows are offsets[k]:offsets[k + 1]."""

    names: list[str]  # (K,) registered keyframe names, sorted
    centres: NDArray[np.float64]  # (K, 3) keyframe camera centres, map frame (field ENU once georegistered)
    descriptors: NDArray[np.uint8]  # (M, 128) COLMAP SIFT of the keypoints that observe a 3-D point
    point_index: NDArray[np.int64]  # (M,) row of points_xyz that each descriptor observes
    offsets: NDArray[np.int64]  # (K + 1,)
    points_xyz: NDArray[np.float64]  # (P, 3) 3-D points, map frame
    point3D_ids: NDArray[np.int64]  # (P,) their ids in the reconstruction
    global_kind: str  # "vlad" | "thumbnail" (RelocConfig.global_descriptor)
    global_descriptors: NDArray[np.float32]  # (K, D) L2-normalised
    vocabulary: NDArray[np.float32]  # (C, 128) VLAD vocabulary; (0, 128) for thumbnail
    thumbnail_size: tuple[int, int]  # (w, h) of the thumbnail descriptor
    camera: dict[str, Any]  # the keyframes' camera: {"model", "width", "height", "params"} (COLMAP)
    meta: dict[str, Any] = field(default_factory=dict)  # how it was built (source, counts)
    _unit_descriptors: NDArray[np.float32] | None = field(default=None, repr=False)

    def observations(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(keyframe (M,), point (M,)) of every matchable row: keyframe k sees row point_index[m] of points_xyz."""
        return np.repeat(np.arange(len(self.names)), np.diff(self.offsets)), np.asarray(self.point_index, np.int64)

    @property
    def unit_descriptors(self) -> NDArray[np.float32]:
        """(M, 128) float32 unit descriptors, computed once: the matching hot path is a matrix product with them."""
        if self._unit_descriptors is None:
            self._unit_descriptors = self.descriptors.astype(np.float32) * SIFT_SCALE
        return self._unit_descriptors

    def keyframe_rows(self, k: int) -> slice:
        return slice(int(self.offsets[k]), int(self.offsets[k + 1]))

    def map_camera(self) -> pycolmap.Camera:
        """The keyframes' pycolmap.Camera (the query camera when none is given)."""
        return _camera(self.camera)

def _camera(c: dict[str, Any]) -> pycolmap.Camera:
    cam = pycolmap.Camera.create_from_model_name(1, c["model"], 1.0, int(c["width"]), int(c["height"]))
    cam.params = [float(p) for p in c["params"]]
    return cam


def _tie_by_position(xy: NDArray[np.float64], image: pycolmap.Image) -> NDArray[np.int64]:
    """point3D id (N,) of each re-extracted keypoint xy (N, 2): that of the points2D within 1 px, else -1."""
    with_point = [p for p in image.points2D if p.has_point3D()]
    ids = np.full(len(xy), -1, dtype=np.int64)
    if not with_point or not len(xy):
        return ids
    d, j = cKDTree(np.array([p.xy for p in with_point])).query(xy, distance_upper_bound=1.0)
    hit = np.isfinite(d)
    ids[hit] = [with_point[i].point3D_id for i in j[hit]]
    return ids


def build_reloc_index(reconstruction: pycolmap.Reconstruction, image_dir: Path, config: RelocConfig,
                      database_path: Path | None = None) -> RelocIndex:
    """Index of the registered keyframes of `reconstruction` (images in image_dir, features from database_path if given)."""
    images = sorted((reconstruction.image(i) for i in reconstruction.reg_image_ids()), key=lambda im: im.name)
    if not images:
        raise RelocError("build_reloc_index: the reconstruction has no registered keyframes")
    names = [im.name for im in images]
    from_db = database_features(database_path, names) if database_path is not None else None
    sift = extractor(config.sift_options(query=False)) if from_db is None else None
    all_desc: list[NDArray[np.uint8]] = []
    rows_desc: list[NDArray[np.uint8]] = []
    rows_pid: list[NDArray[np.int64]] = []
    grays: list[NDArray[np.uint8]] = []
    needs_gray = from_db is None or config.global_descriptor == "thumbnail"
    for im in images:
        gray = read_image_gray(image_dir / im.name) if needs_gray else None
        if from_db is not None:
            xy, desc = from_db[im.name]
            if len(xy) != len(im.points2D):
                raise RelocError(f"{database_path}: keyframe {im.name} has {len(xy)} keypoints in the database but "
                                 f"{len(im.points2D)} points2D in the reconstruction: not the database of this model")
            pids = np.array([p.point3D_id if p.has_point3D() else -1 for p in im.points2D], dtype=np.int64)
        else:
            assert sift is not None and gray is not None
            xy, desc = extract(sift, gray)
            pids = _tie_by_position(xy, im)
        keep = pids >= 0
        all_desc.append(desc)
        rows_desc.append(desc[keep])
        rows_pid.append(pids[keep])
        if config.global_descriptor == "thumbnail":
            assert gray is not None
            grays.append(gray)
    pid = np.concatenate(rows_pid)
    point3D_ids, point_index = np.unique(pid, return_inverse=True)
    points_xyz = np.array([reconstruction.points3D[int(i)].xyz for i in point3D_ids], dtype=np.float64).reshape(-1, 3)
    if config.global_descriptor == "vlad":
        pool = np.concatenate(all_desc)
        if len(pool) > VOCABULARY_SAMPLE:
            pool = pool[np.random.default_rng(config.random_seed).choice(len(pool), VOCABULARY_SAMPLE, replace=False)]
        vocabulary = fit_vocabulary(pool, config.vlad_clusters, config.random_seed)
        globals_ = [vlad(d, vocabulary) for d in all_desc]
    else:
        vocabulary = np.zeros((0, 128), dtype=np.float32)
        globals_ = [thumbnail(g, config.thumbnail_size_px) for g in grays]
    cam = reconstruction.camera(images[0].camera_id)
    centres = np.array([im.projection_center() for im in images], dtype=np.float64).reshape(-1, 3)
    return RelocIndex(
        names=names, centres=centres, descriptors=np.ascontiguousarray(np.concatenate(rows_desc)),
        point_index=point_index.astype(np.int64),
        offsets=np.concatenate([[0], np.cumsum([len(r) for r in rows_pid])]).astype(np.int64),
        points_xyz=points_xyz, point3D_ids=point3D_ids.astype(np.int64), global_kind=config.global_descriptor,
        global_descriptors=np.stack(globals_).astype(np.float32), vocabulary=vocabulary,
        thumbnail_size=config.thumbnail_size_px,
        camera={"model": cam.model_name, "width": int(cam.width), "height": int(cam.height),
                "params": [float(p) for p in cam.params]},
        meta={"source": "database" if from_db is not None else "extracted", "keyframes": len(names),
              "descriptors": int(len(pid)), "points": int(len(point3D_ids))},
    )


def moved_index(index: RelocIndex, centres: NDArray[np.float64], points_xyz: NDArray[np.float64]) -> RelocIndex:
    """The index with its keyframe centres (K, 3) and 3-D points (P, 3) at new positions, e.g. where the seasonal
    merge puts that date in the common frame (stages.season.warp); descriptors are unchanged."""
    return replace(index, centres=np.asarray(centres, dtype=np.float64),
                   points_xyz=np.asarray(points_xyz, dtype=np.float64), _unit_descriptors=index._unit_descriptors)


def save_index(index: RelocIndex, folder: Path) -> Path:
    """Write the index as folder/reloc_index.npz (arrays + one JSON header; no pickle). Returns the file."""
    folder.mkdir(parents=True, exist_ok=True)
    header = {"format": FORMAT, "names": index.names, "global_kind": index.global_kind,
              "thumbnail_size": list(index.thumbnail_size), "camera": index.camera, "meta": index.meta}
    path = folder / INDEX_FILE
    np.savez(path, header=np.array(json.dumps(header)), **{k: getattr(index, k) for k in ARRAYS})
    return path


def load_index(folder: Path) -> RelocIndex:
    """The index saved by save_index in `folder`; RelocError naming the file if it is missing or not an index."""
    path = folder / INDEX_FILE
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            arrays = {k: np.array(z[k]) for k in ARRAYS}
    except FileNotFoundError:
        raise RelocError(f"{path}: no relocalisation index (save_index writes it)") from None
    except (KeyError, ValueError, OSError) as exc:
        raise RelocError(f"{path}: not a relocalisation index ({exc})") from None
    if header.get("format") != FORMAT:
        raise RelocError(f"{path}: format {header.get('format')!r}, expected {FORMAT!r}")
    w, h = header["thumbnail_size"]
    index = RelocIndex(names=list(header["names"]), global_kind=header["global_kind"], thumbnail_size=(int(w), int(h)),
                       camera=header["camera"], meta=header["meta"], **arrays)
    if len(index.offsets) != len(index.names) + 1 or index.offsets[-1] != len(index.descriptors):
        raise RelocError(f"{path}: inconsistent index ({len(index.names)} keyframes, {len(index.offsets)} offsets)")
    return index
