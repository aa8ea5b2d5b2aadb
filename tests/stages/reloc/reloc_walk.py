"""The GoPro MAX walk as a relocalisation benchmark: a 40-keyframe map and the frames between keyframes as queries.

Shared by the tests (conftest.py, one module-scoped map) and bench_latency.py.
The map is built as tests/stages/sfm/test_realdata.py builds it: every 8th frame,
GPS5 in ENU, focal guessed at 0.8 x width and refined, fast SIFT.
"""

from __future__ import annotations

import zlib  # noqa: F401  (before pycolmap: see stages/sfm/__init__.py)
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pycolmap
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp  # type: ignore[import-untyped]

from pipeline.geodesy import LocalFrame
from stages.sfm import Keyframes, SfmConfig, SfmRun, keyframe_poses, run_sfm

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
WALK = DATA / "gopro_max_walk_gps"
KARMA = DATA / "gopro_karma_drone"
STEP = 8  # keyframe every 8th frame: 40 keyframes of 315 frames
FAST_SIFT = {"sift": {"first_octave": 0, "peak_threshold": 0.004}}


@dataclass(eq=False)
class WalkMap:
    run: SfmRun
    root: Path  # images/ (keyframes), work/ (database.db)
    times: dict[str, float]  # keyframe name -> t (s)
    queries: dict[int, NDArray[np.uint8]]  # frame index -> (H, W, 3) RGB, held out (not keyframes)
    query_times: dict[int, float]
    sfm_config: SfmConfig

    @property
    def reconstruction(self) -> pycolmap.Reconstruction:
        return self.run.model.reconstruction

    @property
    def image_dir(self) -> Path:
        return self.root / "images"

    @property
    def database_path(self) -> Path:
        return self.root / "work" / "database.db"


def decode(video: Path, keep: set[int]) -> dict[int, tuple[float, NDArray[np.uint8]]]:
    """Frames `keep` of a video (PyAV): index -> (time s, (H, W, 3) RGB)."""
    import av

    out: dict[int, tuple[float, NDArray[np.uint8]]] = {}
    with av.open(str(video)) as container:
        for i, frame in enumerate(container.decode(video=0)):
            if i in keep:
                out[i] = (float(frame.time), np.asarray(frame.to_ndarray(format="rgb24"), dtype=np.uint8))
            if i >= max(keep):
                break
    return out


def build_walk(root: Path, n_queries: int = 15) -> WalkMap:
    """SfM map of the walk's keyframes (ENU, metric) and `n_queries` held-out frames halfway between keyframes."""
    import cv2

    root.mkdir(parents=True, exist_ok=True)
    n_frames = 315
    key_idx = list(range(0, n_frames, STEP))
    between = [i + STEP // 2 for i in key_idx[:-1]]
    q_idx = [between[int(round(k))] for k in np.linspace(0, len(between) - 1, n_queries)]
    frames = decode(WALK / "max-heromode.mp4", set(key_idx) | set(q_idx))
    (root / "images").mkdir(exist_ok=True)
    times: dict[str, float] = {}
    for i in key_idx:
        t, rgb = frames[i]
        name = f"{i:06d}.png"
        cv2.imwrite(str(root / "images" / name), rgb[:, :, ::-1])
        times[name] = t
    gps = np.genfromtxt(WALK / "gps5_derived.csv", delimiter=",", skip_header=2)  # t, lat, lon, alt, ...
    frame = LocalFrame(gps[0, 1], gps[0, 2], gps[0, 3])
    enu = np.column_stack(frame.to_enu(gps[:, 1], gps[:, 2], gps[:, 3]))
    config = SfmConfig(focal_length_factor=0.8, refine_intrinsics=True, extraction_options=FAST_SIFT,
                       sequential_overlap=8, spatial_max_num_neighbors=10)
    run = run_sfm(Keyframes(root / "images", sorted(times), times), root / "work", config,
                  gnss_t=gps[:, 0], gnss_enu=enu, gnss_sigma=1.5)
    return WalkMap(run, root, times, {i: frames[i][1] for i in q_idx}, {i: frames[i][0] for i in q_idx}, config)


def interpolated_pose(reconstruction: pycolmap.Reconstruction, times: dict[str, float], frame_index: int,
                      t: float) -> NDArray[np.float64] | None:
    """(4, 4) camera-to-world pose of frame `frame_index` (time t) between its two keyframes, if both are registered:
    centre lerp, rotation slerp by time."""
    poses = {p.name: p for p in keyframe_poses(reconstruction)}
    a, b = (frame_index // STEP) * STEP, (frame_index // STEP + 1) * STEP
    pa, pb = poses.get(f"{a:06d}.png"), poses.get(f"{b:06d}.png")
    if pa is None or pb is None:
        return None
    ta, tb = times[pa.name], times[pb.name]
    s = (t - ta) / (tb - ta)
    T = np.eye(4)
    T[:3, :3] = Slerp([0.0, 1.0], Rotation.from_matrix([pa.R_world_cam, pb.R_world_cam]))([s]).as_matrix()[0]
    T[:3, 3] = (1 - s) * pa.centre + s * pb.centre
    return T
