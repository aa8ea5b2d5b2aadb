"""Lidar-map steps: fused trajectory, G-PC, plants, and the lidar evaluation (see pipeline.steps).

Decisions made here (tell the stage owners, not the stages):
- trajectory: kiss-icp runs on the 3-D 'cloud' sweeps of one sensor (the first seen); the pose keys are its pose
  times. Only 2-D scans: keys are the wheel odometry times thinned to >= 0.1 s, fused with GNSS (no kiss-icp).
  With a camera map (the sfm result), its keyframe times join the keys and its base_link increments
  (keyframes.csv camera-to-world @ inv(rig.json "camera")) enter the fusion as between-factors.
  With trajectory.lanes.enabled the sweeps are read a second time per round: the lanes' clouds by the fused
  trajectory, registered onto each other (stages.trajectory.lanes), give loop closures, and the graph is solved again.
  With trajectory.ground_refine.enabled they are read once more: height, roll and pitch are refined on the soil
  (stages.trajectory.ground) and trajectory.csv holds the refined poses at its knots (every 25 ms, denser than the
  graph's keys; posegraph.g2o stays the graph's).
- G-PC: every sweep (3-D and 2-D) goes through stages.trajectory.assemble_pushbroom, which places each point by the
  fused pose at its own firing time (the deskew, in field ENU) with the mount of rig.json; its range limits
  (trajectory.pushbroom) apply to the 3-D sweeps too. Each chunk is voxel-downsampled (open3d) at half the G-PC
  voxel before concatenation, so memory is bounded by the area covered, not by the survey length.
- stages.gpc has no reader: gpc.ply (MAP_FORMAT.md) holds points and normals; the ground labels and the SMRF DEM
  that plant detection and L-PC need are kept beside it in ground.npz, with the surveyed path (path_xy) that
  plant detection keeps its plants near and, with gpc.view_sectors, each point's view azimuth sectors (sides: the
  sides a plant was seen from, for the plants' lean correction).
- publishing: a version holds the date's lidar map when it has been built (built_lidar looks the results up by the
  steps' own keys); publishing never builds it, so the camera-only refresh does not wait many minutes for it.
"""

from __future__ import annotations

import itertools
import json
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from pipeline.artefacts import StageResult, stage_key, write_report
from pipeline.config import FarmmapConfig
from pipeline.errors import InputError
from pipeline.steps.common import SurveyRef, field_of, gnss_fixes, read_csv, write_csv
from pipeline.survey import open_survey
from pipeline.types import Rig, SensorMount, Trajectory

if TYPE_CHECKING:
    from stages.trajectory.config import PushbroomConfig

F64 = NDArray[np.float64]
DEFAULT_MATCH_RADIUS_M = 0.1  # PlantsConfig has no match radius (checked): evaluation uses this one
LPC_GUESS_OFFSET_M, LPC_GUESS_YAW_DEG = 0.3, 3.0  # perturbation of the true pose standing for a GNSS/odometry guess
# errors of the odometry that places a query sequence's sweeps (standing for the platform's own calibrated
# short-range odometry: 0.2 % of the distance, 0.02 deg of heading per 20 cm step)
LPC_ODOMETRY_SCALE_SIGMA, LPC_ODOMETRY_YAW_SIGMA_DEG = 0.002, 0.02
TRAJECTORY_HEADER = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]
MIN_AREA_SPREAD_M = 1.0  # evaluation: a path this wide (2 sigma across its main axis) fixes a 3-D rigid fit


class TruthToMap(Protocol):
    """Truth -> map frame of the evaluation: stages.sfm.sim3.Similarity or stages.evaluate.LocalTruthToMap."""

    def apply(self, xyz: F64) -> F64: ...


def _rig(ingest: StageResult) -> Rig:
    raw = json.loads((ingest.path / "rig.json").read_text())
    return Rig({k: SensorMount(frame=k, topic=None, T_base_sensor=np.asarray(v, float)) for k, v in raw.items()})



def _frame(ingest: StageResult):  # -> geodesy.LocalFrame | None
    from pipeline import geodesy

    field = field_of(ingest)
    o = field.origin
    return geodesy.LocalFrame(o.lat, o.lon, o.alt) if o is not None and field.referenced else None


def _quat_wxyz(R: F64) -> F64:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()  # (N, 4) x y z w
    return np.column_stack([q[:, 3], q[:, :3]])


def read_trajectory(result: StageResult) -> Trajectory:
    """The fused base_link trajectory (field ENU) of a trajectory result."""
    from scipy.spatial.transform import Rotation

    a = np.array([[float(r[k]) for k in TRAJECTORY_HEADER] for r in read_csv(result.path / "trajectory.csv")])
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(a[:, [5, 6, 7, 4]]).as_matrix()
    T[:, :3, 3] = a[:, 1:4]
    return Trajectory(t=a[:, 0], T_world_base=T)


def _camera_trajectory(sfm: StageResult | None, rig: Rig) -> Trajectory | None:
    """base_link poses of the camera map at its keyframe times (keyframes.csv), or None without a camera map."""
    from scipy.spatial.transform import Rotation

    from stages.trajectory import camera_base_trajectory

    if sfm is None or "camera" not in rig or not (sfm.path / "keyframes.csv").exists():
        return None
    rows = read_csv(sfm.path / "keyframes.csv")
    if len(rows) < 2:
        return None
    a = np.array([[float(r[k]) for k in TRAJECTORY_HEADER] for r in rows])
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(a[:, [5, 6, 7, 4]]).as_matrix()
    T[:, :3, 3] = a[:, 1:4]
    return camera_base_trajectory(a[:, 0], T, rig["camera"].T_base_sensor)


# The keys of the lidar results: the steps and built_lidar share them, so a lookup finds exactly what a step wrote.
def trajectory_key(config: FarmmapConfig, ingest: StageResult, sfm: StageResult | None) -> str:
    return stage_key("trajectory", config.trajectory, {"ingest": ingest.ref, **({"sfm": sfm.ref} if sfm else {})})


def gpc_key(config: FarmmapConfig, ingest: StageResult, trajectory: StageResult) -> str:
    return stage_key("gpc", {"gpc": config.gpc.model_dump(mode="json"),
                             "pushbroom": config.trajectory.pushbroom.model_dump(mode="json")},
                     {"ingest": ingest.ref, "trajectory": trajectory.ref})


def plants_key(config: FarmmapConfig, ingest: StageResult, gpc: StageResult) -> str:
    return stage_key("plants", config.plants, {"gpc": gpc.ref, "ingest": ingest.ref})


def lidar_eval_key(config: FarmmapConfig, trajectory: StageResult, plants: StageResult, gpc: StageResult | None) -> str:
    inputs = {"trajectory": trajectory.ref, "plants": plants.ref, **({"gpc": gpc.ref} if gpc else {})}
    return stage_key("lidar_eval", {"lpc": config.lpc.model_dump(mode="json"), "match_radius_m": DEFAULT_MATCH_RADIUS_M,
                                    "query_frame": config.evaluate.query_frame,
                                    "local_sigma_m": config.evaluate.local_sigma_m,
                                    "local_poses": "map_poses", "track_on": "structure"}, inputs)


def built_lidar(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, sfm: StageResult | None
                ) -> tuple[StageResult | None, StageResult | None, StageResult | None]:
    """(plants, gpc, lidar_eval) of the date's lidar map as far as it has been built with this config on these
    inputs, None for each result not in the work area. Computes nothing and reads no survey: it walks the keys the
    lidar steps use (trajectory -> gpc -> plants -> lidar_eval, the lidar_eval of a G-PC, as the lidar assets
    build it), so publishing can take the lidar map when it is there without waiting for it."""
    work = ref.work()
    trajectory = work.result("trajectory", trajectory_key(config, ingest, sfm))
    if trajectory is None:
        return None, None, None
    gpc = work.result("gpc", gpc_key(config, ingest, trajectory))
    if gpc is None:
        return None, None, None
    plants = work.result("plants", plants_key(config, ingest, gpc))
    evaluation = work.result("lidar_eval", lidar_eval_key(config, trajectory, plants, gpc)) if plants else None
    return plants, gpc, evaluation


def camera_to_lidar(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, sfm: StageResult) -> F64:
    """The similarity (4, 4) that takes the date's camera map frame to its lidar map's: the scale the lidar
    trajectory applied to its camera anchors, about their centre (stages.trajectory.scale; identity when none was
    applied, or there is no lidar trajectory in the work area for this config). The lidar trajectory's further
    stretch across the lanes and bend along them (report `scale_lanes`: a few tenths of a percent, a few mm) are not
    a similarity and stay between the two maps: the camera map's products are placed by the similarity."""
    S = np.eye(4)
    trajectory = ref.work().result("trajectory", trajectory_key(config, ingest, sfm))
    if trajectory is None:
        return S
    fusion = trajectory.report().get("fusion", {})
    s, c = fusion.get("camera_scale_applied"), fusion.get("camera_scale_centre")
    if s is None or c is None:
        return S
    S[:3, :3] *= float(s)
    S[:3, 3] = (1.0 - float(s)) * np.asarray(c, float)
    return S


def lidar_positions(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, sfm: StageResult, t: F64) -> F64 | None:
    """The date's fused lidar trajectory's base_link positions (K, 3) at times t (K,), in the lidar map's frame, NaN
    outside the trajectory's times; None when no lidar trajectory for this config is in the work area (the lidar
    map is placed in the season by it: stages.season.merge._lidar_corrections)."""
    from stages.trajectory import se3

    trajectory = ref.work().result("trajectory", trajectory_key(config, ingest, sfm))
    if trajectory is None:
        return None
    fused = read_trajectory(trajectory)
    t = np.asarray(t, dtype=np.float64)
    out = np.full((len(t), 3), np.nan)
    inside = (t >= fused.t[0]) & (t <= fused.t[-1])
    if inside.any():
        out[inside] = se3.interpolate(fused.t, fused.T_world_base, t[inside])[:, :3, 3]
    return out


def trajectory_step(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult,
                    sfm: StageResult | None = None) -> StageResult | None:
    """Sweeps -> kiss-icp (3-D clouds) fused with wheel odometry, the camera map (when given) and GNSS in gtsam;
    trajectory.csv, posegraph.g2o."""
    from stages.trajectory import (fuse_trajectory, keys_with_keyframes, kiss_icp_odometry, se3, with_disagreement,
                                   write_g2o)

    survey = open_survey(ref.path, config.validate_, validate=False)
    if not survey.has_lidar:
        return None
    work = ref.work()
    key = trajectory_key(config, ingest, sfm)
    if (done := work.cached("trajectory", key)) is not None:
        return done
    started = time.perf_counter()
    rig, wheel, gnss = _rig(ingest), survey.odometry(), gnss_fixes(ingest, config)
    counts: Counter[str] = Counter()

    def counted(sweeps):
        for s in sweeps:
            counts[f"{s.kind}:{s.sensor}"] += 1
            yield s
    stream = counted(survey.iter_sweeps())
    first = next((s for s in stream if s.kind == "cloud"), None)  # only 2-D scans: the stream is used up here
    lidar = sensor = None
    if first is not None:
        sensor = first.sensor
        lidar = kiss_icp_odometry((s for s in itertools.chain([first], stream) if s.kind == "cloud" and s.sensor == sensor),
                                  config.trajectory)
        if wheel is not None:
            lidar = with_disagreement(lidar, wheel.t, se3.pose2(wheel.x, wheel.y, wheel.yaw), rig[sensor].T_base_sensor,
                                      config.trajectory)
        keys = lidar.t
    elif wheel is not None:
        keys = wheel.t[np.concatenate([[0], np.flatnonzero(np.diff(np.floor(wheel.t / 0.1)) > 0) + 1])]
    else:
        return None  # no 3-D lidar and no wheel odometry: nothing to chain the GNSS fixes with
    camera = _camera_trajectory(sfm, rig)
    if camera is not None:
        keys = keys_with_keyframes(keys, camera.t)
    crisp = config.trajectory.scale.enabled and camera is not None
    camera_scale: float | None = 1.0 if crisp else None  # crisp: no kiss-icp scale, then the crispness one

    def fuse(loop_closures=None):
        return fuse_trajectory(keys, config.trajectory, lidar=lidar, T_base_lidar=rig[sensor].T_base_sensor if sensor else None,
                               wheel=wheel, gnss=gnss, gnss_lever_arm=rig["gnss"].T_base_sensor[:3, 3] if "gnss" in rig else None,
                               camera=camera, loop_closures=loop_closures, camera_scale=camera_scale)
    fused = fuse()
    scale_report = None
    if crisp and fused.report.get("camera_anchored"):  # the camera map's metric scale, from the lidar map's crispness
        from stages.trajectory import refine_on_ground
        from stages.trajectory.scale import crisp_scale

        judged: Any = fused
        if config.trajectory.ground_refine.enabled:  # the shake blurs the soil into "structure": judge without it
            judged = refine_on_ground(open_survey(ref.path, config.validate_, validate=False).iter_sweeps(), fused, rig,
                                      config.trajectory.ground_refine)
        est = crisp_scale(open_survey(ref.path, config.validate_, validate=False).iter_sweeps(), judged, rig,
                          config.trajectory.scale, config.trajectory.fusion.camera_scale_max_change)
        scale_report = est.report
        if est.scale is not None:
            camera_scale = est.scale
            fused = fuse()
    lanes_report: list[dict] = []
    if config.trajectory.lanes.enabled:  # cross-lane consistency: lane clouds registered, loop closures, solved again
        from stages.trajectory.lanes import cross_lane_factors

        for _ in range(config.trajectory.lanes.iterations):
            lf = cross_lane_factors(open_survey(ref.path, config.validate_, validate=False).iter_sweeps(), fused, rig,
                                    keys, config.trajectory)
            lanes_report.append(lf.report)
            if not lf.factors:
                break
            fused = fuse(lf.factors)
    t_out, T_out, ground_report = fused.t, fused.T_world_base, None
    if config.trajectory.ground_refine.enabled:  # height, roll and pitch at the shake's rate, on the soil
        from stages.trajectory import refine_on_ground

        refined = refine_on_ground(open_survey(ref.path, config.validate_, validate=False).iter_sweeps(), fused, rig,
                                   config.trajectory.ground_refine)
        t_out, T_out, ground_report = refined.t, refined.T_world_base, refined.report
    structure_report = None
    if config.trajectory.structure_refine.enabled:  # heading and x, y on the plants and posts seen from several places
        from stages.trajectory.structure import refine_on_structure

        on_structure = refine_on_structure(open_survey(ref.path, config.validate_, validate=False).iter_sweeps(),
                                           Trajectory(t_out, T_out), rig, config.trajectory.structure_refine)
        T_out, structure_report = on_structure.T_world_base, on_structure.report
    lanes_crisp_report = None
    if crisp and fused.report.get("camera_anchored") and (config.trajectory.scale.across or config.trajectory.scale.bend):
        # the lanes' spacing and straightness, which neither the first scale nor the refinements see, on the finished
        # trajectory
        from stages.trajectory.scale import crisp_lanes

        centre = np.asarray(fused.report.get("camera_scale_centre", T_out[:, :3, 3].mean(axis=0)), float)
        lanes_crisp = crisp_lanes(open_survey(ref.path, config.validate_, validate=False).iter_sweeps(),
                                  Trajectory(t_out, T_out), rig, config.trajectory.scale,
                                  config.trajectory.fusion.camera_scale_max_change, centre)
        lanes_crisp_report = lanes_crisp.report
        T_out = lanes_crisp.applied(T_out, centre)
    P, q = T_out[:, :3, 3], _quat_wxyz(T_out[:, :3, :3])
    with work.writing("trajectory", key, config.trajectory) as out:
        write_csv(out / "trajectory.csv", TRAJECTORY_HEADER,
                  [(f"{t:.6f}", *(f"{v:.5f}" for v in p), *(f"{v:.8f}" for v in qq)) for t, p, qq in zip(t_out, P, q)])
        assert fused.graph is not None and fused.values is not None
        g2o = write_g2o(fused.graph, fused.values, out / "posegraph.g2o")
        sources = [s for s, on in (("camera_map", camera), ("kiss_icp", lidar), ("wheel", wheel)) if on is not None]
        report = {"sweeps": dict(counts), "odometry_sensor": sensor, "source": "+".join(sources),
                  "camera_keyframes": 0 if camera is None else len(camera),
                  "n_keys": len(keys), "n_wheel": 0 if wheel is None else len(wheel.t), "n_gnss": 0 if gnss is None else len(gnss),
                  "lidar": None if lidar is None else lidar.report, "fusion": fused.report, "g2o": g2o,
                  "scale": scale_report, "scale_lanes": lanes_crisp_report, "lanes": lanes_report, "ground_refine": ground_report,
                  "structure_refine": structure_report}
        write_report(out, report, started)
    return work.result("trajectory", key)


def _voxel(points: F64, voxel_m: float) -> tuple[F64, NDArray[np.uint16] | None]:
    """Points (K, 3) on a voxel grid, or of (K, 6) points with their unit vectors to the sensor: the voxels and
    the view sectors each was seen from (stages.gpc.voxel_down_sample_sides)."""
    import open3d as o3d

    from stages.gpc import view_sectors, voxel_down_sample_sides

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[:, :3]))
    sides = view_sectors(points[:, 3:]) if points.shape[1] == 6 else None
    down, down_sides = voxel_down_sample_sides(pcd, sides, voxel_m)
    return np.asarray(down.points), down_sides


def _path_xy(poses: Trajectory, step_m: float = 0.25) -> F64:
    """The surveyed path (K, 2) in field ENU, a point every step_m: where plants can be (PlantsConfig.max_path_distance_m)."""
    xy = np.asarray(poses.T_world_base)[:, :2, 3]
    if not len(xy):
        return np.zeros((0, 2))
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
    return xy[np.unique(np.searchsorted(s, np.arange(0.0, s[-1] + step_m, step_m)).clip(0, len(xy) - 1))]


def gpc_step(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, trajectory: StageResult | None) -> StageResult | None:
    """All sweeps placed by the fused trajectory (per-point time) -> build_gpc; gpc.ply, gpc.laz, gpc.png, ground.npz."""
    from stages.gpc import build_gpc
    from stages.gpc.io import write_laz, write_picture, write_ply
    from stages.trajectory import PushbroomReport, assemble_pushbroom

    if trajectory is None:
        return None
    work = ref.work()
    key = gpc_key(config, ingest, trajectory)
    if (done := work.cached("gpc", key)) is not None:
        return done
    started = time.perf_counter()
    survey = open_survey(ref.path, config.validate_, validate=False)
    rig, wanted = _rig(ingest), set(config.gpc.sensors)
    if unknown := sorted(wanted - set(rig.sensors)):
        raise InputError(f"{ref.path / 'rig.yaml'}: gpc.sensors names {', '.join(unknown)}, which the rig does not "
                         f"have (it has {', '.join(sorted(rig.sensors))})")
    sweeps = (s for s in survey.iter_sweeps() if not wanted or s.sensor in wanted)
    pre_voxel = config.gpc.voxel_size_m / 2
    placed, chunks, sides = PushbroomReport(), [], []
    poses = read_trajectory(trajectory)  # frozen Trajectory: TimedPoses declares settable attributes
    views = config.gpc.view_sectors
    for chunk in assemble_pushbroom(sweeps, poses, rig, config.trajectory, placed, views):  # type: ignore[arg-type]
        points, chunk_sides = _voxel(chunk, pre_voxel)
        chunks.append(points)
        sides.append(chunk_sides)
    gpc = build_gpc(np.concatenate(chunks) if chunks else np.zeros((0, 3)), config.gpc,
                    np.concatenate(sides) if views and sides else None)
    frame = _frame(ingest)
    with work.writing("gpc", key, config.gpc) as out:
        write_ply(gpc, out / "gpc.ply")
        if frame is not None:
            write_laz(gpc, out / "gpc.laz", frame)
        renderer = write_picture(gpc, out / "gpc.png")
        g = gpc.ground
        extra = {} if gpc.sides is None else {"sides": gpc.sides}
        np.savez_compressed(out / "ground.npz", is_ground=gpc.is_ground, origin_xy=g.origin_xy, cell_m=g.cell_m,
                            dem=g.dem, slope=g.slope, path_xy=_path_xy(poses), **extra)
        write_report(out, {**gpc.report, "assembly": vars(placed), "n_chunks": len(chunks), "chunk_voxel_m": pre_voxel,
                           "n_after_chunk_voxel": int(sum(len(c) for c in chunks)), "laz": frame is not None,
                           "picture_renderer": renderer}, started)
    return work.result("gpc", key)


def load_gpc(result: StageResult):  # -> stages.gpc.Gpc
    """The G-PC of a gpc result: points and normals from gpc.ply; ground labels, DEM and (when it kept them) the
    points' view sectors from ground.npz."""
    import open3d as o3d

    from stages.gpc import Gpc, GroundModel

    pcd = o3d.io.read_point_cloud(result.path / "gpc.ply")
    z = np.load(result.path / "ground.npz")
    ground = GroundModel(z["origin_xy"], float(z["cell_m"]), z["dem"], z["slope"])
    sides = np.asarray(z["sides"], np.uint16) if "sides" in z.files else None
    return Gpc(np.asarray(pcd.points, float), np.asarray(pcd.normals, float), z["is_ground"].astype(bool), ground,
               sides=sides)


def plants_step(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, gpc: StageResult | None) -> StageResult | None:
    """The G-PC -> detect_plants; plants.csv (first/last seen = the survey date), plants.geojson."""
    from stages.plants import detect_plants, write_plants_csv, write_plants_geojson

    if gpc is None:
        return None
    work = ref.work()
    key = plants_key(config, ingest, gpc)
    if (done := work.cached("plants", key)) is not None:
        return done
    started = time.perf_counter()
    report: dict[str, object] = {}
    with np.load(gpc.path / "ground.npz") as z:
        path_xy = z["path_xy"] if "path_xy" in z.files else None
    voxel_m = float(gpc.report().get("voxel_size_m", 0.0))  # the G-PC's own (it may be chosen from the data)
    plants = detect_plants(load_gpc(gpc), config.plants, report, path_xy=path_xy, voxel_m=voxel_m)
    frame = _frame(ingest)
    with work.writing("plants", key, config.plants) as out:
        write_plants_csv(plants, out / "plants.csv", ref.date)
        if frame is not None:
            write_plants_geojson(plants, out / "plants.geojson", frame, ref.date)
        write_report(out, {**report, "geojson": frame is not None, "date": ref.date}, started)
    return work.result("plants", key)


@dataclass(frozen=True)
class _MappedPlant:  # what evaluate_plants reads of a stages.plants.Plant, as plants.csv gives it back
    plant_id: str
    x: float
    y: float
    radius_m: float
    height_m: float


def _perturbed(T: F64, rng: np.random.Generator) -> F64:
    """T moved by LPC_GUESS_OFFSET_M horizontally and turned by LPC_GUESS_YAW_DEG, in random directions."""
    a, yaw = rng.uniform(0, 2 * np.pi), np.deg2rad(LPC_GUESS_YAW_DEG) * rng.choice([-1.0, 1.0])
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    G = T.copy()
    G[:3, :3] = Rz @ T[:3, :3]
    G[:2, 3] += LPC_GUESS_OFFSET_M * np.array([np.cos(a), np.sin(a)])
    return G


@dataclass(frozen=True, eq=False)
class LpcQuery:
    """One query of a survey as lidar_eval localises it: its sweeps in base_link (the query's own, then the rest of
    its sequence, in time order), the guess and the truths of the first sweep's pose."""

    file: str  # the first sweep's
    sweeps: list[F64]  # each (M_k, 3) base_link
    guess: F64  # (4, 4) the true pose (map frame) perturbed by LPC_GUESS_OFFSET_M / LPC_GUESS_YAW_DEG
    T_true: F64  # (4, 4) in the map frame of the evaluation (`to_map`)
    T_global: F64  # (4, 4) by the global rigid fit alone
    T_first_k: F64  # (K, 4, 4) true pose of each sweep in the first one's base_link frame

    @property
    def points(self) -> F64:
        """The query's own sweep (M, 3), base_link: the single-sweep L-PC."""
        return self.sweeps[0]


def _sequences(sweeps: list) -> list[list]:
    """Query sweeps grouped into sequences: a file named <stem>_<k> (k = 1, 2, ...) right after <stem> and its
    earlier followers continues its sequence (the simulator's stop-and-go stations); any other file starts one."""
    out: list[list] = []
    for q in sweeps:
        stem, _, k = q.path.stem.rpartition("_")
        head = out[-1][0].path.stem if out else None
        if out and k.isdigit() and stem == head and int(k) == len(out[-1]) and q.sensor == out[-1][0].sensor:
            out[-1].append(q)
        else:
            out.append([q])
    return out


def lpc_queries(survey, ingest: StageResult, truth_to_map: F64, to_map: TruthToMap) -> Iterator[LpcQuery]:
    """The survey's queries (sequences of query sweeps with true poses and a known sensor), in order, with the guesses
    lidar_eval uses (the same random stream, one draw per query), so a benchmark times the same calls."""
    from pipeline.survey.clouds import default_lidar_sensor, read_las_cloud, read_open3d_cloud

    rig, rng = _rig(ingest), np.random.default_rng(0)
    for seq in _sequences(survey.query_sweeps()):
        sensor = seq[0].sensor or default_lidar_sensor(rig)
        if any(q.T_world_base is None for q in seq) or sensor is None or sensor not in rig:
            continue
        M = rig[sensor].T_base_sensor
        sweeps = []
        for q in seq:
            pts = (read_las_cloud if q.path.suffix.lower() in (".las", ".laz") else read_open3d_cloud)(q.path)
            sweeps.append(pts[np.isfinite(pts).all(1)] @ M[:3, :3].T + M[:3, 3])
        T0 = np.asarray(seq[0].T_world_base)
        T_global = truth_to_map @ T0
        T_true = T_global.copy()
        T_true[:3, 3] = to_map.apply(T0[:3, 3])
        T_first_k = np.linalg.inv(T0) @ np.array([np.asarray(q.T_world_base) for q in seq])
        yield LpcQuery(seq[0].path.name, sweeps, _perturbed(T_true, rng), T_true, T_global, T_first_k)


def lpc_truth(trajectory: StageResult, truth_trajectory: Trajectory, config: FarmmapConfig
              ) -> tuple[F64, TruthToMap, dict[str, float]]:
    """The global rigid fit truth -> map (4, 4), the evaluation's frame (config.evaluate.query_frame) and the
    trajectory RMSEs."""
    from stages.sfm.sim3 import Similarity

    A, traj = _truth_to_map(trajectory, truth_trajectory)
    if config.evaluate.query_frame == "local":
        return A, _truth_to_map_local(trajectory, truth_trajectory, A, config), traj
    return A, Similarity(1.0, A[:3, :3], A[:3, 3]), traj


def query_odometry(T_first_k: F64, rng: np.random.Generator) -> F64:
    """The platform's odometry over a query sequence (K, 4, 4): the true steps between its sweeps with the errors of
    LPC_ODOMETRY_SCALE_SIGMA (one scale per sequence) and LPC_ODOMETRY_YAW_SIGMA_DEG (a heading random walk per
    step), as a robot's own short-range odometry would give them."""
    scale = 1.0 + rng.normal(0.0, LPC_ODOMETRY_SCALE_SIGMA)
    out = np.empty_like(T_first_k)
    out[0] = np.eye(4)
    for k in range(1, len(T_first_k)):
        step = np.linalg.inv(T_first_k[k - 1]) @ T_first_k[k]
        a = np.deg2rad(rng.normal(0.0, LPC_ODOMETRY_YAW_SIGMA_DEG))
        turn = np.array([[np.cos(a), -np.sin(a), 0, 0], [np.sin(a), np.cos(a), 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        step[:3, 3] *= scale
        out[k] = out[k - 1] @ step @ turn
    return out


def _lpc(survey, ingest: StageResult, gpc: StageResult, config: FarmmapConfig, truth_to_map: F64,
         to_map: TruthToMap) -> dict[str, object]:
    """Each query localised in the G-PC from its true pose (in the map frame) perturbed by LPC_GUESS_OFFSET_M /
    LPC_GUESS_YAW_DEG: the guess stands for the GNSS/odometry prior. The true pose's position is carried by `to_map`
    (the configured frame: the G-PC's own at that place, or the global fit); error_global_mm is against the global
    fit alone.

    A query of several sweeps is the L-PC accumulated as the platform moves (stages.lpc.accumulate_lpc), its sweeps
    placed by the platform's odometry (`query_odometry`: the true motion with a short-range odometry's errors, as the
    guess stands for GNSS). It is localised at 1, 2, 4, ... sweeps and with all of them (seed 001 Fig. 10, the
    error against the L-PC's length) by stages.lpc.lpc_growth_curve: the first from the guess, each later one
    tracked from the last verified answer, and from the guess again when that does not verify (2018-05-15 S02:
    its one sweep, 36 structure points, verified on the ground alone 47 cm off; the L-PC's 125 refuse it). The
    headline lpc_error_* figures are those of the whole L-PC; lpc_single_* those of the query's own sweep."""
    from stages.lpc import accumulate_lpc, lpc_growth_curve, pose_error, prepare_map

    t0 = time.perf_counter()
    cloud, rows, odo_rng = prepare_map(load_gpc(gpc), config.lpc), [], np.random.default_rng(1)  # once for all queries
    prepare_s = time.perf_counter() - t0
    for q in lpc_queries(survey, ingest, truth_to_map, to_map):
        odometry = query_odometry(q.T_first_k, odo_rng)
        acc = accumulate_lpc(q.sweeps, odometry)
        at = sorted({*(n for n in (2**i for i in range(8)) if n < len(q.sweeps)), len(q.sweeps)})
        steps = [{"n_sweeps": g.n_sweeps, "ok": g.ok, "error_mm": g.translation_error_mm,
                  "error_deg": g.rotation_error_deg, "reason": g.reason,
                  "travel_cm": float(np.linalg.norm(acc.poses[g.n_sweeps - 1][:2, 3])) * 100,
                  "error_global_mm": pose_error(g.T_map_local, q.T_global)[0]}
                 for g in lpc_growth_curve(acc.sweeps(), q.T_true, cloud, config.lpc, q.guess, at)]
        row = {"file": q.file, **steps[-1], "steps": steps}
        if len(q.sweeps) > 1:  # the odometry's error at the last sweep
            row["odometry_error_mm"] = float(np.linalg.norm(odometry[-1][:3, 3] - q.T_first_k[-1][:3, 3])) * 1000
        rows.append(row)
    out: dict[str, object] = {"queries": rows, "n_queries": len(rows), "n_ok": sum(r["ok"] for r in rows),
                              "prepare_map_s": round(prepare_s, 2), "seconds": round(time.perf_counter() - t0, 1),
                              "odometry": {"scale_sigma": LPC_ODOMETRY_SCALE_SIGMA,
                                           "yaw_sigma_deg_per_sweep": LPC_ODOMETRY_YAW_SIGMA_DEG}}
    ok = [r for r in rows if r["ok"]]
    if ok:
        out.update(lpc_error_median_mm=float(np.median([r["error_mm"] for r in ok])),
                   lpc_error_max_mm=float(np.max([r["error_mm"] for r in ok])),
                   lpc_error_median_global_mm=float(np.median([r["error_global_mm"] for r in ok])),
                   lpc_sweeps_median=float(np.median([r["n_sweeps"] for r in ok])),
                   lpc_travel_median_cm=float(np.median([r["travel_cm"] for r in ok])))
    single = [r["steps"][0] for r in rows if r["steps"][0]["ok"]]
    if single and any(len(r["steps"]) > 1 for r in rows):
        out.update(lpc_single_error_median_mm=float(np.median([s["error_mm"] for s in single])),
                   lpc_single_error_max_mm=float(np.max([s["error_mm"] for s in single])))
    return out


def _truth_to_map_local(trajectory: StageResult, truth_trajectory: Trajectory, A: F64,
                        config: FarmmapConfig) -> TruthToMap:
    """The global rigid fit A (4, 4) plus the lidar map's own displacement at each place (stages.evaluate
    LocalTruthToMap over the fused trajectory against the truth), as camera_eval judges queries.

    Only the poses whose sweeps build the G-PC carry the map's displacement (map_poses): the stop-and-go stations,
    where the queries are taken, are standstills the G-PC leaves out, and there the fused pose drifts away from
    the map the passes built (2018-05-04 S07: the standing pose 17 / 20 mm off along / across, the G-PC there 0.3 /
    0.6 mm off). Taken one pose per 10 poses in time, a station's standing poses outweighed the passes."""
    from stages.evaluate import LocalTruthToMap
    from stages.sfm.sim3 import Similarity

    fused, gt_t = read_trajectory(trajectory), np.asarray(truth_trajectory.t)
    keep = map_poses(fused, config.trajectory.pushbroom)
    t = fused.t[keep]
    true = np.column_stack([np.interp(t, gt_t, np.asarray(truth_trajectory.T_world_base)[:, k, 3]) for k in range(3)])
    return LocalTruthToMap(Similarity(1.0, A[:3, :3], A[:3, 3]), true, fused.T_world_base[keep, :3, 3],
                           config.evaluate.local_sigma_m)


def map_poses(poses: Trajectory, pushbroom: PushbroomConfig) -> NDArray[np.int64]:
    """Indices of the poses whose sweeps the G-PC keeps (the pushbroom rules, applied to the trajectory itself): not
    turning faster than max_yaw_rate_rad_s, and at least min_travel_m (or 5 mm) on from the last pose kept."""
    from stages.trajectory.pushbroom import yaw_rate

    T = np.asarray(poses.T_world_base)
    ok = np.ones(len(poses), bool)
    if pushbroom.max_yaw_rate_rad_s is not None:
        ok = np.abs(yaw_rate(poses, pushbroom.yaw_rate_window_s)) <= pushbroom.max_yaw_rate_rad_s
    step, out, last = max(pushbroom.min_travel_m, 0.005), [], None
    for i in np.flatnonzero(ok):
        if last is None or np.linalg.norm(T[i, :2, 3] - last) >= step:
            out.append(i)
            last = T[i, :2, 3]
    return np.asarray(out, dtype=np.int64)


def _truth_to_map(trajectory: StageResult, truth_trajectory: Trajectory) -> tuple[F64, dict[str, float]]:
    """Truth -> map transform (4, 4) fitted on the trajectory, no scale, and the RMSEs (cm). A path that spans an area
    (lanes side by side: its narrower extent at least MIN_AREA_SPREAD_M) gets a 3-D rigid fit, so the map is judged
    in its own frame, level included: without an IMU or RTK heights nothing measures the field's mean slope, and
    the map stands level on its mean travel plane (demo date: 0.30 deg from the truth's, which alone gave every L-PC
    query a 0.3 deg error; reported as tilt_deg). A straight path does not fix roll about itself: heading and
    translation only (2-D Kabsch). rmse_cm is the georeferenced error (GNSS-limited offset included),
    rmse_aligned_cm the error left after the fit."""
    from stages.sfm.sim3 import umeyama
    from stages.trajectory import se3
    from stages.trajectory.inputs import align_2d

    fused, gt_t = read_trajectory(trajectory), np.asarray(truth_trajectory.t)
    inside = (gt_t >= fused.t[0]) & (gt_t <= fused.t[-1])
    est = se3.interpolate(fused.t, fused.T_world_base, gt_t[inside])[:, :3, 3]
    true = np.asarray(truth_trajectory.T_world_base)[inside, :3, 3]
    xy = true[:, :2] - true[:, :2].mean(0)
    narrow = 2 * float(np.sqrt(np.linalg.eigvalsh(xy.T @ xy / max(len(xy), 1))[0])) if len(xy) > 2 else 0.0
    if narrow >= MIN_AREA_SPREAD_M:
        S = umeyama(true, est, scale=1.0)
        A = np.eye(4)
        A[:3, :3], A[:3, 3] = S.R, S.t
    else:
        A, _ = align_2d(true, est, np.full(len(est), 0.01), iterations=1)
    rms = lambda d: float(np.sqrt(np.mean(np.sum(d**2, 1)))) * 100  # noqa: E731
    return A, {"n": int(inside.sum()), "rmse_cm": rms(est - true), "rmse_horizontal_cm": rms((est - true)[:, :2]),
               "rmse_aligned_cm": rms(est - se3.transform(A, true)), "max_cm": float(np.linalg.norm(est - true, axis=1).max()) * 100,
               "offset_m": float(np.linalg.norm(A[:3, 3])), "yaw_deg": float(np.degrees(np.arctan2(A[1, 0], A[0, 0]))),
               "tilt_deg": float(np.degrees(np.arccos(np.clip(A[2, 2], -1.0, 1.0)))), "fit": "3d" if narrow >= MIN_AREA_SPREAD_M else "2d"}


def lidar_eval_step(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult, trajectory: StageResult | None,
                    plants: StageResult | None, gpc: StageResult | None = None) -> StageResult | None:
    """metrics.json (MAP_FORMAT.md lidar keys): plants against ground truth, trajectory RMSE, L-PC when gpc is given.

    As camera_eval does, the truth is moved into the map frame by the rigid fit of the trajectory to the true one
    before plants and L-PC are scored (the map's GNSS georeferencing error is reported apart, as rmse_cm and the
    georeferenced plant figures)."""
    from dataclasses import replace

    from stages.plants import evaluate_plants

    if trajectory is None or plants is None:
        return None
    survey = open_survey(ref.path, config.validate_, validate=False)
    truth = survey.ground_truth()
    if truth is None or truth.trajectory is None:
        return None
    work = ref.work()
    key = lidar_eval_key(config, trajectory, plants, gpc)
    if (done := work.cached("lidar_eval", key)) is not None:
        return done
    started = time.perf_counter()
    from stages.sfm.sim3 import Similarity

    A, to_map, traj = lpc_truth(trajectory, truth.trajectory, config)
    mapped = [_MappedPlant(r["plant_id"], float(r["x"]), float(r["y"]), float(r["radius_m"]), float(r["height_m"]))
              for r in read_csv(plants.path / "plants.csv")]

    def moved_by(T: TruthToMap) -> list:
        xy = T.apply(np.array([[g.x, g.y, 0.0] for g in truth.plants]).reshape(-1, 3))[:, :2]
        return [replace(g, x=float(x), y=float(y)) for g, (x, y) in zip(truth.plants, xy)]
    ev = evaluate_plants(mapped, moved_by(to_map), DEFAULT_MATCH_RADIUS_M)  # type: ignore[arg-type]  # duck-typed Plant
    ev_global = evaluate_plants(mapped, moved_by(Similarity(1.0, A[:3, :3], A[:3, 3])), DEFAULT_MATCH_RADIUS_M)  # type: ignore[arg-type]
    keys = ("plant_precision", "plant_recall", "plant_f1", "centre_error_median_cm", "radius_error_median_cm",
            "height_error_median_cm")
    metrics: dict[str, object] = {k: ev[k] for k in keys if k in ev}
    metrics.update({f"{k}_global": ev_global[k] for k in ("plant_f1", "centre_error_median_cm") if k in ev_global})
    metrics["query_frame"] = config.evaluate.query_frame
    report: dict[str, object] = {"plants": ev, "plants_global": ev_global, "match_radius_m": DEFAULT_MATCH_RADIUS_M,
                                 "match_radius_from": "default",
                                 "plants_georeferenced": evaluate_plants(mapped, truth.plants, DEFAULT_MATCH_RADIUS_M),  # type: ignore[arg-type]
                                 "trajectory": traj, "truth_to_map": A}
    if gpc is not None:
        report["lpc"] = lpc = _lpc(survey, ingest, gpc, config, A, to_map)
        metrics.update({k: v for k, v in lpc.items() if k.startswith("lpc_")})
    with work.writing("lidar_eval", key, config.lpc) as out:
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))  # the date's "lidar" block, as camera_eval
        if gpc is not None and any(len(r["steps"]) > 1 for r in lpc["queries"]):  # type: ignore[index]
            from stages.lpc import write_growth_figure

            write_growth_figure([[(s["travel_cm"], s["error_mm"]) for s in r["steps"] if s["ok"]]
                                 for r in lpc["queries"]], out / "lpc_growth.png",  # type: ignore[index]
                                f"{ref.date}: L-PC error against its length ({lpc['n_ok']} of {lpc['n_queries']} "
                                "queries verified)")
        write_report(out, {**report, "metrics": metrics}, started)
    return work.result("lidar_eval", key)
