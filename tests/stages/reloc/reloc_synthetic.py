"""A seeded synthetic camera map with a known answer: 3-D points with random SIFT-like descriptors, keyframes that
observe them, and a query camera whose keypoints are the projections of the points it sees (+ outliers)."""

from __future__ import annotations

import zlib  # noqa: F401  (before pycolmap: see stages/sfm/__init__.py)
from dataclasses import dataclass
from typing import Any

import numpy as np
import pycolmap
from numpy.typing import NDArray

from stages.reloc import RelocIndex
from stages.reloc.retrieval import fit_vocabulary, vlad

CAMERA: dict[str, Any] = {"model": "PINHOLE", "width": 640, "height": 480, "params": [500.0, 500.0, 320.0, 240.0]}


def camera() -> pycolmap.Camera:
    cam = pycolmap.Camera.create_from_model_name(1, "PINHOLE", 500.0, 640, 480)
    cam.params = list(CAMERA["params"])
    return cam


def level_camera(yaw_deg: float, pitch_deg: float = -5.0) -> NDArray[np.float64]:
    """R_world_cam (3, 3) of a level OpenCV camera (x right, y down, z forward) heading yaw_deg CCW from east."""
    h = np.array([np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg)), 0.0])
    right = np.cross(h, [0.0, 0.0, 1.0])
    R = np.column_stack([right, np.cross(h, right), h])
    return pycolmap.Rotation3d(right * np.radians(pitch_deg)).matrix() @ R


def descriptors_like_sift(rng: np.random.Generator, n: int) -> NDArray[np.float64]:
    """(n, 128) unit vectors with non-negative, sparse-ish entries, as RootSIFT descriptors are."""
    d = rng.gamma(0.5, 1.0, (n, 128))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def to_uint8(d: NDArray[np.float64]) -> NDArray[np.uint8]:
    return np.clip(np.round(d * 512.0), 0, 255).astype(np.uint8)


def project(cam: pycolmap.Camera, R_world_cam: NDArray[np.float64], centre: NDArray[np.float64],
            xyz: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Pixel xy (N, 2) of world points (N, 3) in a camera, and which are in front and inside the image."""
    p_cam = (xyz - centre) @ R_world_cam
    front = p_cam[:, 2] > 0.5
    xy = np.asarray(cam.img_from_cam(np.where(front[:, None], p_cam, [0.0, 0.0, 1.0])))
    inside = front & (xy[:, 0] >= 0) & (xy[:, 0] < cam.width) & (xy[:, 1] >= 0) & (xy[:, 1] < cam.height)
    return xy, inside


@dataclass(eq=False)
class Scene:
    index: RelocIndex
    points_xyz: NDArray[np.float64]  # (P, 3)
    point_descriptors: NDArray[np.float64]  # (P, 128) unit
    rng: np.random.Generator

    def query(self, R_world_cam: NDArray[np.float64], centre: NDArray[np.float64], n_outliers: int = 150,
              max_points: int | None = None, pixel_noise: float = 0.3) -> tuple[NDArray[np.float64], NDArray[np.uint8]]:
        """Keypoints xy (N, 2) and descriptors (N, 128) uint8 of a query camera: seen points + random outliers."""
        xy, inside = project(camera(), R_world_cam, centre, self.points_xyz)
        seen = np.flatnonzero(inside)[:max_points]
        kp = xy[seen] + self.rng.normal(0, pixel_noise, (len(seen), 2))
        d = self.point_descriptors[seen] + self.rng.normal(0, 0.02, (len(seen), 128))
        out_xy = self.rng.uniform([0, 0], [640, 480], (n_outliers, 2))
        out_d = descriptors_like_sift(self.rng, n_outliers)
        return np.vstack([kp, out_xy]), to_uint8(np.vstack([d / np.linalg.norm(d, axis=1, keepdims=True), out_d]))


def scene(seed: int = 0, n_points: int = 1500, clusters: int = 8) -> Scene:
    """Five keyframes 1 m apart along x, looking north at points 4-14 m ahead."""
    rng = np.random.default_rng(seed)
    xyz = rng.uniform([-6.0, 4.0, -1.0], [10.0, 14.0, 3.0], (n_points, 3))
    desc = descriptors_like_sift(rng, n_points)
    cam = camera()
    names, centres, rows_d, rows_p, all_d = [], [], [], [], []
    for k in range(5):
        centre, R = np.array([float(k), 0.0, 1.0]), level_camera(90.0)
        _, inside = project(cam, R, centre, xyz)
        seen = np.flatnonzero(inside)
        d = to_uint8(desc[seen] + rng.normal(0, 0.01, (len(seen), 128)))
        names.append(f"{k:06d}.png")
        centres.append(centre)
        rows_d.append(d)
        rows_p.append(seen)
        all_d.append(d)
    vocabulary = fit_vocabulary(np.concatenate(all_d), clusters, seed)
    used, point_index = np.unique(np.concatenate(rows_p), return_inverse=True)
    index = RelocIndex(
        names=names, centres=np.array(centres), descriptors=np.concatenate(rows_d), point_index=point_index.astype(np.int64),
        offsets=np.concatenate([[0], np.cumsum([len(r) for r in rows_p])]).astype(np.int64),
        points_xyz=xyz[used], point3D_ids=used.astype(np.int64) + 1, global_kind="vlad",
        global_descriptors=np.stack([vlad(d, vocabulary) for d in all_d]), vocabulary=vocabulary, thumbnail_size=(32, 24),
        camera=dict(CAMERA), meta={"source": "synthetic"},
    )
    return Scene(index, xyz, desc, rng)
