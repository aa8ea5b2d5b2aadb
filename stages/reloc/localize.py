"""Localise one query image against the camera map (hloc's `localize_sfm`, on pycolmap CPU SIFT).

1. SIFT of the query (`pycolmap.FeatureExtractor`), its global descriptor;
2. retrieval of the top-k keyframes (retrieval.py), inside the prior's radius when a prior (GNSS) is given;
3. per retrieved keyframe, nearest-neighbour matching of the query descriptors to the keyframe's descriptors
   that observe a 3-D point, with Lowe's ratio test per keyframe (one matrix product for all of them:
   descriptors are unit vectors, so |a - b|^2 = 2 - 2 a.b); the matches give 2-D/3-D correspondences, pooled
   over the keyframes as hloc pools them, each (keypoint, 3-D point) pair once;
4. `pycolmap.estimate_and_refine_absolute_pose` (P3P LO-RANSAC, then non-linear refinement, intrinsics fixed);
5. acceptance: enough inliers and inlier ratio, and with a prior, a position within its radius.

A query that fails any step is answered ok False with the reason; it never carries a pose.

`yaw_deg` is the heading of the camera's forward (optical z) axis projected on the ground plane of the map
frame (field ENU): degrees counter-clockwise from east (x), in (-180, 180]; 90 is north. (Undefined for a
camera looking straight down; a ground robot's camera is near level.) The grid stage bins it into the 8
directions of MAP_FORMAT.md.

Latency (bench_latency.py, walk benchmark, 2 cores shared with other jobs, load 3.6-6): p50 37-43 ms, p95
52-54 ms at 640x480; SIFT is ~85 % of it.
"""

from __future__ import annotations

import contextlib
import math
import time
import itertools
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pycolmap
from numpy.typing import NDArray
from threadpoolctl import ThreadpoolController  # type: ignore[import-untyped]

from pipeline.types import Calibration
from stages.reloc.config import RelocConfig
from stages.reloc.errors import RelocError
from stages.reloc.features import extract, extractor, to_gray
from stages.reloc.index import RelocIndex
from stages.reloc.retrieval import SIFT_SCALE, retrieve, thumbnail, vlad
from stages.sfm.features import colmap_camera


@dataclass(frozen=True, eq=False)
class RelocResult:
    """Answer of one query. ok False: T_world_cam, position and yaw_deg are None and `reason` says why."""

    ok: bool
    T_world_cam: NDArray[np.float64] | None  # (4, 4) camera -> map frame (field ENU)
    position: NDArray[np.float64] | None  # (3,) camera centre, map frame
    yaw_deg: float | None  # forward axis heading on the ground plane, CCW from east, (-180, 180]
    inliers: int
    reason: str = ""
    matches: int = 0  # 2-D/3-D correspondences given to RANSAC
    retrieved: list[str] = field(default_factory=list)  # keyframe names matched, best first
    timings_ms: dict[str, float] = field(default_factory=dict)  # features, retrieval, matching, pose, total

    def answer(self) -> dict[str, Any]:
        """The MAP_FORMAT.md "Localisation answer" fields this stage knows (cell, direction, map_version: the caller's)."""
        if not self.ok or self.position is None:
            return {"ok": False, "reason": self.reason, "inliers": self.inliers}
        x, y, z = (round(float(v), 3) for v in self.position)
        return {"ok": True, "x": x, "y": y, "z": z, "yaw_deg": round(float(self.yaw_deg or 0.0), 2), "inliers": self.inliers}


def yaw_deg(R_world_cam: NDArray[np.float64]) -> float:
    """Heading (deg, CCW from east, (-180, 180]) of the optical axis (column 2 of R_world_cam (3, 3)) on the ground."""
    forward = np.asarray(R_world_cam, dtype=np.float64)[:, 2]
    return math.degrees(math.atan2(float(forward[1]), float(forward[0])))


def query_camera(camera: Calibration | pycolmap.Camera | None, index: RelocIndex, width: int, height: int) -> pycolmap.Camera:
    """The pycolmap.Camera of a width x height query: from a calibration (scaled to the image), a camera, or the map's."""
    if isinstance(camera, Calibration):
        model, params = colmap_camera(camera, width, height)
        cam = pycolmap.Camera.create_from_model_name(1, model, 1.0, width, height)
        cam.params = [float(p) for p in params]
        return cam
    cam = index.map_camera() if camera is None else camera
    if (int(cam.width), int(cam.height)) != (width, height):
        raise RelocError(f"query image is {width}x{height} but the camera is {cam.width}x{cam.height}: give a Calibration "
                         "(scaled to the image) or a pycolmap.Camera of the query's size")
    return cam


Points = pycolmap.Reconstruction | NDArray[np.float64] | None


def points_of(index: RelocIndex, points: Points) -> NDArray[np.float64]:
    """(P, 3) xyz of the index's 3-D points: index.points_xyz (None), a reconstruction's points3D by id (e.g. the map
    after a refinement), or a (P, 3) array aligned with index.point3D_ids."""
    if points is None:
        return index.points_xyz
    if isinstance(points, pycolmap.Reconstruction):
        missing = [int(i) for i in index.point3D_ids if not points.exists_point3D(int(i))]
        if missing:
            raise RelocError(f"the reconstruction lacks {len(missing)} of the index's 3-D points (e.g. id {missing[0]}): "
                             "not the model the index was built from")
        return np.array([points.points3D[int(i)].xyz for i in index.point3D_ids], dtype=np.float64).reshape(-1, 3)
    xyz = np.asarray(points, dtype=np.float64)
    if xyz.shape != index.points_xyz.shape:
        raise RelocError(f"points_xyz has shape {xyz.shape}, the index has {index.points_xyz.shape}")
    return xyz


class Relocalizer:
    """Localises queries against one index; holds what is built once (SIFT extractor, RANSAC options). Not thread-safe."""

    def __init__(self, index: RelocIndex, config: RelocConfig, points: Points = None) -> None:
        """points: where the 3-D points are, if not index.points_xyz (see `points_of`)."""
        self.index, self.config = index, config
        self.points_xyz = points_of(index, points)
        if index.global_kind != config.global_descriptor:
            raise RelocError(f"the index holds {index.global_kind} descriptors but config.global_descriptor is "
                             f"{config.global_descriptor}: rebuild the index or change the config")
        self.sift = extractor(config.sift_options(query=True))
        self._threads = ThreadpoolController() if config.blas_threads is not None else None
        self.estimation, self.refinement = config.pose_options()
        _ = index.unit_descriptors  # the float32 matrix, built now rather than on the first query

    def localize(self, image_rgb: NDArray[np.uint8], camera: Calibration | pycolmap.Camera | None = None,
                 prior_xy: NDArray[np.float64] | None = None) -> RelocResult:
        """Pose of the (H, W, 3) uint8 RGB (or (H, W) gray) query; prior_xy (2,) map-frame position, e.g. GNSS."""
        clock = _Clock()
        gray = to_gray(image_rgb)
        cam = query_camera(camera, self.index, gray.shape[1], gray.shape[0])
        with self._blas_limit():
            xy, desc = extract(self.sift, gray)
            clock.mark("features")
            return self._localize(xy, desc, cam, prior_xy, gray, clock)

    def _blas_limit(self) -> contextlib.AbstractContextManager[Any]:
        if self._threads is None:
            return contextlib.nullcontext()
        return self._threads.limit(limits=self.config.blas_threads, user_api="blas")

    def localize_features(self, xy: NDArray[np.float64], descriptors: NDArray[np.uint8], camera: pycolmap.Camera,
                          prior_xy: NDArray[np.float64] | None = None,
                          gray: NDArray[np.uint8] | None = None) -> RelocResult:
        """Steps 2-5 on the query's keypoints xy (N, 2) (COLMAP pixel frame) and SIFT descriptors (N, 128) uint8.

        gray (H, W) is needed only by the thumbnail global descriptor.
        """
        with self._blas_limit():
            return self._localize(xy, descriptors, camera, prior_xy, gray, _Clock())

    def _localize(self, xy: NDArray[np.float64], descriptors: NDArray[np.uint8], camera: pycolmap.Camera,
                  prior_xy: NDArray[np.float64] | None, gray: NDArray[np.uint8] | None, clock: _Clock) -> RelocResult:
        cfg, index = self.config, self.index

        def fail(reason: str, inliers: int = 0, matches: int = 0, retrieved: list[str] | None = None) -> RelocResult:
            return RelocResult(False, None, None, None, inliers, reason, matches, retrieved or [], clock.done())

        if len(xy) < cfg.min_inliers:
            return fail(f"too few query keypoints: {len(xy)} < {cfg.min_inliers} (blank or textureless image)")
        if index.global_kind == "vlad":
            g = vlad(descriptors, index.vocabulary)
        elif gray is not None:
            g = thumbnail(gray, index.thumbnail_size)
        else:
            raise RelocError("localize_features: the thumbnail global descriptor needs the query's gray image")
        prior = None if prior_xy is None else np.asarray(prior_xy, dtype=np.float64).reshape(-1)[:2]
        order, _ = retrieve(g, index.global_descriptors, index.centres, cfg.num_retrieved, prior, cfg.prior_radius_m)
        retrieved = [index.names[k] for k in order]
        clock.mark("retrieval")
        if prior is not None and not len(order):
            return fail(f"no keyframe within {cfg.prior_radius_m} m of the prior {prior.round(2).tolist()}")
        qi, pi = self._match(descriptors, order)
        clock.mark("matching")
        if len(qi) < cfg.min_inliers:
            return fail(f"too few matches: {len(qi)} < {cfg.min_inliers}", matches=len(qi), retrieved=retrieved)
        ret = pycolmap.estimate_and_refine_absolute_pose(np.ascontiguousarray(xy[qi], dtype=np.float64),
                                                         self.points_xyz[pi], camera, self.estimation, self.refinement)
        clock.mark("pose")
        if ret is None:
            return fail(f"pose estimation failed on {len(qi)} matches", matches=len(qi), retrieved=retrieved)
        inliers = int(ret["num_inliers"])
        if inliers < cfg.min_inliers:
            return fail(f"pose rejected: {inliers} inliers < {cfg.min_inliers}", inliers, len(qi), retrieved)
        if inliers / len(qi) < cfg.min_inlier_ratio:
            return fail(f"pose rejected: inlier ratio {inliers / len(qi):.2f} < {cfg.min_inlier_ratio}",
                        inliers, len(qi), retrieved)
        T = np.eye(4)
        T[:3, :] = np.asarray(ret["cam_from_world"].inverse().matrix(), dtype=np.float64)
        if prior is not None and (off := float(np.linalg.norm(T[:2, 3] - prior))) > cfg.prior_radius_m:
            return fail(f"pose rejected: {off:.1f} m from the prior (> prior_radius_m {cfg.prior_radius_m})",
                        inliers, len(qi), retrieved)
        return RelocResult(True, T, T[:3, 3].copy(), yaw_deg(T[:3, :3]), inliers, "", len(qi), retrieved, clock.done())

    def _match(self, desc: NDArray[np.uint8], keyframes: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Ratio-test matches of query descriptors (N, 128) to each keyframe: (query rows (L,), points_xyz rows (L,))."""
        q = desc.astype(np.float32) * SIFT_SCALE
        r2 = np.float32(self.config.ratio**2)
        P = len(self.points_xyz)
        segments = [self.index.keyframe_rows(int(k)) for k in keyframes]
        segments = [r for r in segments if r.stop - r.start >= 2]
        if not segments:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        rows = np.concatenate([np.arange(r.start, r.stop) for r in segments])
        S_all = q @ self.index.unit_descriptors[rows].T  # (N, sum m) cosine similarities: one BLAS call
        found: list[NDArray[np.int64]] = []
        n, a = np.arange(len(q)), 0
        for r in segments:
            S = S_all[:, a:a + r.stop - r.start]
            a += r.stop - r.start
            best = np.argmax(S, axis=1)
            s1 = S[n, best].copy()
            S[n, best] = -np.inf
            s2 = S.max(axis=1)
            ok = (1.0 - s1) < r2 * (1.0 - s2)  # Lowe: d1 < ratio d2 on d^2 = 2 - 2 s
            found.append(np.flatnonzero(ok) * P + self.index.point_index[r][best[ok]])
        # the same 3-D point matched through several keyframes counts once
        pairs = np.unique(np.concatenate(found))
        return (pairs // P).astype(np.int64), (pairs % P).astype(np.int64)


def localize_image(image_rgb: NDArray[np.uint8], camera: Calibration | pycolmap.Camera | None, index: RelocIndex,
                   points: Points, config: RelocConfig, prior_xy: NDArray[np.float64] | None = None) -> RelocResult:
    """One-off localisation (builds a Relocalizer; a stream of queries should keep one).

    camera None: the map's camera; points None: the index's own 3-D points (see `points_of`).
    """
    return Relocalizer(index, config, points).localize(image_rgb, camera, prior_xy)


def localize_in_order(relocalizers: Iterable[tuple[str, Relocalizer]], image_rgb: NDArray[np.uint8],
                      camera: Calibration | pycolmap.Camera | None = None) -> tuple[str | None, RelocResult]:
    """A season's query image: its features extracted once, then localize_features_in_order. relocalizers may be
    a generator: a date's index is then loaded only when the dates before it did not localise the query."""
    it = iter(relocalizers)
    first = next(it, None)
    if first is None:
        raise RelocError("localize_in_order: no relocalisation index")
    gray = to_gray(image_rgb)
    cam = query_camera(camera, first[1].index, gray.shape[1], gray.shape[0])
    with first[1]._blas_limit():
        xy, desc = extract(first[1].sift, gray)
    return localize_features_in_order(itertools.chain([first], it), xy, desc, cam, gray)


def localize_features_in_order(relocalizers: Iterable[tuple[str, Relocalizer]], xy: NDArray[np.float64],
                               descriptors: NDArray[np.uint8], camera: pycolmap.Camera,
                               gray: NDArray[np.uint8] | None = None) -> tuple[str | None, RelocResult]:
    """A season's query tried against each (date, Relocalizer) in the given order (newest date first): the first
    pose that passes its checks wins and names its date. None and a failure whose reason names every date's when
    no date localises it.

    Decision: first success, not the most inliers over all dates. A robot's query looks like the newest date
    (the version it loads was published after its last survey), so one date is matched in the common case; a
    date's checks (inliers, inlier ratio, reprojection error) already reject a wrong pose."""
    reasons, result = [], None
    for date, reloc in relocalizers:
        result = reloc.localize_features(xy, descriptors, camera, gray=gray)
        if result.ok:
            return date, result
        reasons.append(f"{date}: {result.reason}")
    if result is None:
        raise RelocError("localize_in_order: no relocalisation index")
    return None, RelocResult(False, None, None, None, result.inliers, "; ".join(reasons), result.matches)


class _Clock:
    """Per-step wall times (ms) of one query: features, retrieval, matching, pose, total."""

    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.timings: dict[str, float] = {}

    def mark(self, step: str) -> None:
        now = time.perf_counter()
        self.timings[step] = round((now - self.last) * 1000.0, 2)
        self.last = now

    def done(self) -> dict[str, float]:
        self.timings["total"] = round((time.perf_counter() - self.start) * 1000.0, 2)
        return self.timings
