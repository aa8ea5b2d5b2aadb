"""One simulated survey date, end to end, and the season of them.

The heavy work (camera frames, lidar revolutions and scans, query renders) is
cut into tasks in time order; `workers` spawned processes each build the same
scene from the config (deterministic) and run tasks, while this process
streams the results into the video encoder and the bag as they come back, in
order (Pool.imap). Every random draw is keyed by what it belongs to (frame
index, lidar block, station), so the bytes do not depend on the number of
workers. Ground truth, GNSS and odometry are cheap and computed here.
"""

from __future__ import annotations

import datetime as dt
import multiprocessing as mp
import os
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipeline.errors import InputError
from pipeline.field import FieldConfig
from pipeline.geodesy import LocalFrame
from stages.simulate import texts
from stages.simulate.camera import day_light
from stages.simulate.config import SimulateConfig
from stages.simulate.field import build_scene
from stages.simulate.gnss import nmea_log
from stages.simulate.lidar import RANGE_MIN, SCAN_RANGE_MAX, Pushbroom, SpinningLidar, pcd_bytes
from stages.simulate.odometry import wheel_odometry
from stages.simulate.path import attitude_on_terrain, drive, rot_ypr, serpentine, stations
from stages.simulate.render import Renderer
from stages.simulate.rig import SCAN_TOPICS, TOPIC_TOP, rig
from stages.simulate.rng import key_of, stream
from stages.simulate.texture import Textures
from stages.simulate.writer import BagWriter, SurveyWriter, VideoWriter, cloud_message, scan_message

Progress = Callable[[str, int, int], None]
LIDAR_BLOCK_S = 5.0  # seconds of lidar per task
FRAMES_PER_TASK = 8
QUERY_SEQUENCE_DT_S = 1.0  # a query sequence's sweeps are this far apart in time (stop and go)
VIDEO, BAG, NMEA = "camera/front.mp4", "lidar/sensors.bag", "gnss/receiver.nmea"
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class Context:
    """Everything one process needs to simulate a date; built identically in every worker."""

    def __init__(self, config: SimulateConfig, field: FieldConfig, date: dt.date) -> None:
        self.cfg, self.field, self.date = config, field, date
        self.key = key_of(date.isoformat())
        local = dt.datetime.combine(date, config.start_time_local)
        self.start_utc = local - dt.timedelta(hours=config.utc_offset_hours)
        self.epoch0 = self.start_utc.replace(tzinfo=dt.timezone.utc).timestamp()
        self.scene = build_scene(config, date)
        self.path = serpentine(config)
        self.traj = drive(config, self.path, self.scene.terrain, self.key)
        self.mounts = rig(config)
        self.frame_t = np.arange(0.0, self.traj.duration - 0.5 * config.blur_exposure_s, 1.0 / config.camera_fps)
        self.blur = stream(config.seed, "blur", self.key).random(len(self.frame_t)) < config.motion_blur_fraction
        self.spin = SpinningLidar(config, self.mounts["lidar_top"], self.scene)
        self.broom = Pushbroom(config, [self.mounts[k] for k in ("lidar_left", "lidar_centre", "lidar_right")],
                               self.scene)
        self._renderer: Renderer | None = None

    @property
    def renderer(self) -> Renderer:
        if self._renderer is None:  # only processes that render pay for textures and the shadow bake
            o = self.field.origin
            assert o is not None  # simulate_survey checked it
            light = day_light(self.cfg, self.date, o.lat, o.lon, self.start_utc)
            self._renderer = Renderer(self.cfg, self.scene, Textures(self.cfg.seed), light, self.key)
        return self._renderer

    def ns(self, t: float) -> int:
        """Survey-clock nanoseconds (UTC epoch) of t seconds from the start."""
        return int(round(self.epoch0 * 1e9)) + int(round(t * 1e9))

    def camera_task(self, k0: int, k1: int) -> list[np.ndarray]:
        return [self.renderer.frame(self.traj, float(self.frame_t[k]), k, bool(self.blur[k])) for k in range(k0, k1)]

    def lidar_task(self, block: int) -> list[tuple[str, int, bytes]]:
        cfg, out = self.cfg, []
        rng = stream(cfg.seed, "lidar", self.key, block)
        lo, hi = block * LIDAR_BLOCK_S, (block + 1) * LIDAR_BLOCK_S
        period = 1.0 / cfg.lidar_top_rate_hz
        for k in range(int(np.ceil(lo / period - 1e-9)), int(np.ceil(hi / period - 1e-9))):
            t0 = k * period
            if t0 + period > self.traj.duration:
                break
            sw = self.spin.sweep(self.traj, t0, rng)
            out.append((TOPIC_TOP, self.ns(t0), cloud_message(self.ns(t0), "lidar_top", k, sw.xyz, sw.dt)))
        b = self.broom
        ks = np.arange(int(np.ceil(lo / b.scan_time - 1e-9)), int(np.ceil(hi / b.scan_time - 1e-9)))
        ks = ks[ks * b.scan_time + b.scan_time <= self.traj.duration]
        topic = {m.name: str(m.topic) for m in b.mounts}
        for i, scan in enumerate(b.scans(self.traj, ks * b.scan_time, rng)):
            k = int(ks[i // len(b.mounts)])
            ns = self.ns(scan.t)
            out.append((topic[scan.sensor], ns, scan_message(
                ns, scan.sensor, k, b.angle_min, b.angle_max, b.inc, b.time_increment, b.scan_time, RANGE_MIN,
                SCAN_RANGE_MAX, scan.ranges, scan.intensities)))
        out.sort(key=lambda m: m[1])  # stable: same-stamp messages keep their order
        return out

    def query_task(self, index: int, p: np.ndarray, R: np.ndarray) -> tuple[bytes, bytes]:
        img = self.renderer.frame_at(p, R, 1_000_000 + index)
        ok, png = cv2.imencode(".png", img[:, :, ::-1])
        rng = stream(self.cfg.seed, "query-sweep", self.key, index)
        return png.tobytes(), pcd_bytes(self.spin.static_sweep(p, R, rng))

    def query_sweep_task(self, index: int, k: int, p: np.ndarray, R: np.ndarray) -> bytes:
        """Sweep k >= 1 of query `index`'s sequence (its own random stream: sweep 0 stays the query's)."""
        return pcd_bytes(self.spin.static_sweep(p, R, stream(self.cfg.seed, "query-sequence", self.key, index, k)))


_CTX: Context | None = None


def _init_worker(config_json: str, field_json: str, date_iso: str) -> None:
    global _CTX
    # A worker spawned from a process that loaded pycolmap inherits glog's failure handler, which
    # prints a stack trace when the pool ends the worker; the default action ends it quietly.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    cv2.setNumThreads(1)  # the processes are the parallelism
    _CTX = Context(SimulateConfig.model_validate_json(config_json), FieldConfig.model_validate_json(field_json),
                   dt.date.fromisoformat(date_iso))


def _run(task: tuple) -> Any:
    assert _CTX is not None
    kind, *args = task
    return getattr(_CTX, f"{kind}_task")(*args)


def _results(ctx: Context, tasks: list[tuple], workers: int) -> Iterator[Any]:
    """Task results in task order, from `workers` spawned processes (0: this process)."""
    if workers == 0 or mp.current_process().daemon:  # a daemonic process may not have children
        for kind, *args in tasks:
            yield getattr(ctx, f"{kind}_task")(*args)
        return
    init = (ctx.cfg.model_dump_json(), ctx.field.model_dump_json(), ctx.date.isoformat())
    with _single_threaded_children():
        pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=init)
    try:
        yield from pool.imap(_run, tasks)
        pool.close()  # let the workers exit on their own: a terminated worker that loaded
        pool.join()  # pycolmap (glog's signal handler) would print a stack trace
    finally:
        pool.terminate()


@contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Spawned workers start with one BLAS/OpenMP thread each: the processes are the parallelism, and idle
    BLAS threads spinning in two workers would take the CPU from each other."""
    saved = {k: os.environ.get(k) for k in THREAD_VARS}
    os.environ.update({k: "1" for k in THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def query_poses(ctx: Context) -> list[tuple[str, float, np.ndarray, np.ndarray]]:
    """(station name, t, position (3,), R (3, 3)) of each query: near the path, slightly off it."""
    out = []
    for i, st in enumerate(stations(ctx.cfg, ctx.traj, ctx.path)):
        rng = stream(ctx.cfg.seed, "query-pose", ctx.key, i)
        yaw = np.deg2rad(st.heading_deg)
        lat = rng.normal(0.0, ctx.cfg.query_lateral_sigma_m)
        x, y = st.x - np.sin(yaw) * lat, st.y + np.cos(yaw) * lat
        yaw += np.deg2rad(rng.normal(0.0, ctx.cfg.query_yaw_sigma_deg))
        z, pitch, roll = attitude_on_terrain(ctx.scene.terrain, np.array([x]), np.array([y]), np.array([yaw]))
        R = rot_ypr(np.array([[yaw, pitch[0], roll[0]]]))[0]
        out.append((st.name, st.t, np.array([x, y, z[0]]), R))
    return out


def query_sequence(ctx: Context, query: tuple[str, float, np.ndarray, np.ndarray]
                   ) -> list[tuple[str, float, np.ndarray, np.ndarray]]:
    """The sweeps k = 1 .. query_sequence_sweeps - 1 after a query (name, t, position, R): (f"{name}_{k}", t, position,
    R), k query_sequence_step_m steps forward along the query's heading, standing on the terrain (stop and go)."""
    name, t, p, R = query
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    k = np.arange(1, ctx.cfg.query_sequence_sweeps)
    xy = p[:2] + np.outer(k * ctx.cfg.query_sequence_step_m, [np.cos(yaw), np.sin(yaw)])
    yaws = np.full(len(k), yaw)
    z, pitch, roll = attitude_on_terrain(ctx.scene.terrain, xy[:, 0], xy[:, 1], yaws)
    Rs = rot_ypr(np.column_stack([yaws, pitch, roll]))
    return [(f"{name}_{j}", t + j * QUERY_SEQUENCE_DT_S, np.array([x, y, zj]), Rj)
            for j, (x, y), zj, Rj in zip(k.tolist(), xy, z, Rs)]


def simulate_survey(field: FieldConfig, config: SimulateConfig, date: dt.date, out_root: Path,
                    progress: Progress | None = None) -> Path:
    """Simulate one date into <out_root>/<field>/<date>/ and return that folder."""
    report = progress or (lambda stage, done, total: None)
    o = field.origin
    if o is None:
        raise InputError(f"field {field.field}: the simulator needs `origin` in the field config (its ENU origin)")
    report("setup", 0, 1)
    ctx = Context(config, field, date)
    frame = LocalFrame(o.lat, o.lon, o.alt)
    w = SurveyWriter(out_root, field.field, date)
    try:
        texts.write_static(w, ctx)
        t_ep = ctx.epoch0
        odo = wheel_odometry(config, ctx.traj, ctx.key)
        w.csv("odometry.csv", "t,x,y,yaw_rad", [odo[0] + t_ep, *odo[1:]], ["%.6f", "%.5f", "%.5f", "%.6f"])
        log = nmea_log(config, ctx.traj, ctx.mounts["gnss"], frame, ctx.start_utc, ctx.key)
        w.text(NMEA, log.text)
        queries = query_poses(ctx)
        sequences = [query_sequence(ctx, q) for q in queries]
        texts.write_ground_truth(w, ctx, queries, sequences)
        report("setup", 1, 1)
        n_frames = len(ctx.frame_t)
        cam = [("camera", k, min(k + FRAMES_PER_TASK, n_frames)) for k in range(0, n_frames, FRAMES_PER_TASK)]
        lid = [("lidar", b) for b in range(int(np.ceil(ctx.traj.duration / LIDAR_BLOCK_S)))]
        qry = [("query", i, p, R) for i, (_, _, p, R) in enumerate(queries)]
        qry += [("query_sweep", i, k + 1, p, R) for i, seq in enumerate(sequences) for k, (_, _, p, R) in enumerate(seq)]
        tasks = _interleave(cam, lid) + qry
        video = VideoWriter(w.path(VIDEO), config.camera_fps, config.image_width, config.image_height,
                            config.video_codec, config.video_crf)
        bag = BagWriter(w.path(BAG), {TOPIC_TOP: "sensor_msgs/msg/PointCloud2",
                                      **{t: "sensor_msgs/msg/LaserScan" for t in SCAN_TOPICS.values()}})
        done = {"camera": 0, "lidar": 0, "query": 0}
        totals = {"camera": len(cam), "lidar": len(lid), "query": len(qry)}
        for task, result in zip(tasks, _results(ctx, tasks, config.workers)):
            kind = task[0]
            if kind == "camera":
                for img in result:
                    video.write(img)
            elif kind == "lidar":
                for topic, ns, data in result:
                    bag.write(topic, ns, data)
            elif kind == "query":
                name = queries[task[1]][0]
                w.binary(f"queries/images/{name}.png", result[0])
                w.binary(f"queries/sweeps/{name}.pcd", result[1])
            else:
                w.binary(f"queries/sweeps/{sequences[task[1]][task[2] - 1][0]}.pcd", result)
            kind = "query" if kind == "query_sweep" else kind
            done[kind] += 1
            report(kind, done[kind], totals[kind])
        video.close()
        bag.close()
        w.csv("camera/front.csv", "frame,t", [np.arange(n_frames), ctx.frame_t + t_ep], ["%d", "%.6f"])
        texts.write_query_lists(w, ctx, queries, sequences)
    except BaseException:
        w.abort()
        raise
    return w.finish()


def _interleave(cam: list[tuple], lid: list[tuple]) -> list[tuple]:
    """Camera and lidar tasks merged by time, so both outputs grow together."""
    out: list[tuple] = []
    ratio = len(cam) / max(len(lid), 1)
    j = 0
    for i, task in enumerate(lid):
        while j < len(cam) and j < (i + 1) * ratio:
            out.append(cam[j])
            j += 1
        out.append(task)
    return out + cam[j:]


def simulate_season(field: FieldConfig, config: SimulateConfig, out_root: Path,
                    progress: Progress | None = None) -> list[Path]:
    """Simulate every date of `config.dates` (same field layout; plants, light and noise change)."""
    out = []
    for i, date in enumerate(config.dates):
        if progress is not None:
            progress("season", i, len(config.dates))
        out.append(simulate_survey(field, config, date, out_root, progress))
    if progress is not None:
        progress("season", len(config.dates), len(config.dates))
    return out
