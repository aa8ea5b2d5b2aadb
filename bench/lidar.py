"""Lidar-map benchmark (issue 4): our G-PC build beside kiss-icp's own pipeline, L-PC latency, memory against length.

Writes <out>/lidar.json. Everything is measured side by side in one run, on
synthetic demo surveys of one date (`--base-s` seconds and twice that), and
reported as ratios:
- `overhead_vs_kiss_icp`: our G-PC build time over kiss-icp's own pipeline on
  the same sweeps of the `--base-s` survey (goal: <= 1.3). Ours is the
  pipeline's own steps (pipeline.steps.lidar trajectory_step: kiss-icp with
  per-frame conditioning, fused with wheel odometry and GNSS in gtsam; then
  gpc_step: every sweep, 2-D scans included, placed by the fused trajectory,
  SMRF ground, normals, gpc.ply/laz/png/npz). kiss-icp's is
  `kiss_icp.pipeline.OdometryPipeline` with its own rosbag dataloader
  (`kiss_icp.datasets.rosbag.RosbagDataset`) on the 3-D lidar topic our
  trajectory used, with the same kiss-icp config
  (trajectory.kiss_icp through stages.trajectory.kiss_config, written to YAML):
  odometry only, no fusion, no G-PC. `stage_s` shows where our time goes;
- `sweeps_per_s`, `sweeps_per_s_kiss_icp`: 3-D sweeps (the ones kiss-icp
  registers) per second of each; `all_sweeps_per_s` counts the 2-D scans the
  G-PC also places;
- `lpc_p50_ms`, `lpc_p95_ms`: latency of stages.lpc.localize_lpc per query
  against the G-PC prepared once (stages.lpc.prepare_map, `lpc_prepare_map_s`),
  as lidar_eval and a robot run it; `lpc_unprepared_p50_ms` and
  `lpc_prepared_speedup` time the same queries against the bare G-PC in the
  same run (the call alone: not reading the query file, not loading the G-PC) over the
  survey's query sweeps (queries/sweeps/, true poses from ground_truth/) in the
  G-PC of the longer survey, each from its true pose perturbed as
  lidar_eval_step does (0.3 m, 3 degrees). `lpc_ok_fraction` and
  `lpc_error_median_mm` / `lpc_error_max_mm` (over all queries, ok or not) say
  what that latency bought: a fast failure is not a fast localisation;
- `peak_rss_mb`: peak memory of our G-PC build (the larger survey) and of the
  L-PC run; `sizes` holds peak RSS and G-PC points of the build at 1x and 2x
  the survey length, each in a fresh process so that each peak is its own.
Wall times are the figures; `*_cpu` twins (CPU seconds of the process, all
threads), `load_avg_1min` (before, after) and `threads` show how much others
sharing the cores, and how many threads each side used, swayed them. The
heavy imports are done before the clocks start (`import_s`).

The DAG also gives the trajectory the camera map (its keyframe motion as
between-factors). By default the benchmark leaves it out, so that it measures
the lidar path from the sweeps alone, whatever state the camera map is in;
`--camera-map` fuses it as the DAG does (keyframes and SfM are then built
first, untimed, in their own process: `prep`). Each size's
`trajectory_accuracy` (the fused trajectory against the ground truth) tells
whether the G-PC was built on a sound trajectory. The surveys are simulated
first, untimed. `--preset quick` is a smoke run (7 and 14 s surveys: about two
minutes on 2 cores). No number here is asserted anywhere.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing
import os
import resource
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.measure import peak_rss_mb, proc_status, write_result

# No farmmap import at module level: the kiss-icp twin's process imports this module and nothing of the pipeline
# (pipeline.config alone pulls in open3d and pycolmap, ~400 MB), so that its peak memory is kiss-icp's own.

FIELD = "demo"
# base survey length per preset, s: the build runs at 1x and 2x it (the 7 s survey holds one query station)
DEFAULT_BASE_S: dict[str | None, float] = {None: 20.0, "quick": 7.0}


def _cpu_s() -> float:
    """CPU seconds of this process (all its threads) and of its waited-for children."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        usage = resource.getrusage(who)
        total += usage.ru_utime + usage.ru_stime
    return total


def _threads_now() -> int | None:
    """Threads of this process now: the thread pools its libraries started."""
    return proc_status("Threads")


def _quiet_colmap(verbose: bool) -> None:
    import stages.sfm  # noqa: F401  (imports zlib before pycolmap: see stages/sfm/__init__.py)
    import pycolmap

    if not verbose:  # COLMAP's INFO log is thousands of lines per run
        pycolmap.logging.minloglevel = int(pycolmap.logging.WARNING)


def _config(preset: str | None, length_s: float):  # -> FarmmapConfig
    from pipeline.config import load_config

    return load_config(preset=preset, overrides=[f"simulate.duration_s={length_s}"])


def _ref(root: str, date: str):  # -> SurveyRef
    from pipeline.steps.common import SurveyRef

    return SurveyRef(FIELD, date, Path(root) / "surveys", Path(root) / "work")


def run_prep(root: str, date: str, preset: str | None, length_s: float, camera_map: bool, verbose: bool) -> dict[str, Any]:
    """What the DAG builds before the lidar trajectory (untimed in the comparison): ingest, and the camera map."""
    _quiet_colmap(verbose)
    from pipeline.steps.camera import sfm_step
    from pipeline.steps.survey import ingest_step, keyframes_step

    cfg, ref = _config(preset, length_s), _ref(root, date)
    t0 = time.perf_counter()
    ingest = ingest_step(ref, cfg, survey_key="bench")  # a fresh work root: the survey key only names the result
    out: dict[str, Any] = {"ingest_s": round(time.perf_counter() - t0, 2), "camera_map": camera_map}
    if camera_map:
        t = time.perf_counter()
        keyframes = keyframes_step(ref, cfg, ingest)
        sfm = sfm_step(ref, cfg, ingest, keyframes) if keyframes is not None else None
        out["camera_map_s"] = round(time.perf_counter() - t, 2)
        if sfm is not None:
            rep = sfm.report()
            out.update(keyframes=int(rep["keyframes_in"]), registered_fraction=float(rep["registered_fraction"]))
        out["camera_map_built"] = sfm is not None
    return out


def _camera_map(ref, cfg, ingest, camera_map: bool):  # -> StageResult | None: the cached SfM result of run_prep
    from pipeline.steps.camera import sfm_step
    from pipeline.steps.survey import keyframes_step

    if not camera_map:
        return None
    keyframes = keyframes_step(ref, cfg, ingest)
    return sfm_step(ref, cfg, ingest, keyframes) if keyframes is not None else None


def run_ours(root: str, date: str, preset: str | None, length_s: float, camera_map: bool) -> dict[str, Any]:
    """Our G-PC build from the sweeps with the DAG's steps: trajectory_step (kiss-icp + fusion; the camera map only
    with --camera-map), then gpc_step."""
    t_import = time.perf_counter()
    _quiet_colmap(False)
    from pipeline.steps.lidar import _truth_to_map, gpc_step, trajectory_step
    from pipeline.steps.survey import ingest_step
    from pipeline.survey import open_survey

    cfg, ref = _config(preset, length_s), _ref(root, date)
    ingest = ingest_step(ref, cfg, survey_key="bench")  # cached by run_prep
    sfm = _camera_map(ref, cfg, ingest, camera_map)  # cached by run_prep
    import_s, rss_before = time.perf_counter() - t_import, peak_rss_mb()

    cpu0, t0 = _cpu_s(), time.perf_counter()
    trajectory = trajectory_step(ref, cfg, ingest, sfm)
    trajectory_s = time.perf_counter() - t0
    t = time.perf_counter()
    gpc = gpc_step(ref, cfg, ingest, trajectory)
    gpc_s = time.perf_counter() - t
    seconds, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    peak, threads = peak_rss_mb(), _threads_now()
    assert trajectory is not None and gpc is not None, "the survey has no lidar"

    trep, grep = trajectory.report(), gpc.report()
    lidar, fusion = trep.get("lidar") or {}, trep.get("fusion") or {}
    odometry_loop = float(lidar.get("elapsed_s", 0.0))
    conditioning = float(lidar.get("conditioning_s", 0.0))
    fusion_s = float(fusion.get("elapsed_s", 0.0))
    build = {k: round(float(v), 2) for k, v in (grep.get("timings_s") or {}).items()}
    stage_s = {
        "trajectory": round(trajectory_s, 2),
        # the loop pulls every sweep of the bag (2-D scans too: the stream is filtered inside it) and registers the
        # 3-D ones with kiss-icp; conditioning (our degeneracy check per frame) is apart
        "trajectory.kiss_icp_and_decode": round(odometry_loop - conditioning, 2),
        "trajectory.conditioning": round(conditioning, 2),
        "trajectory.fusion": round(fusion_s, 2),
        "trajectory.other": round(trajectory_s - odometry_loop - fusion_s, 2),  # inputs, disagreement, csv/g2o
        "gpc": round(gpc_s, 2),
        **{f"gpc.{k}": v for k, v in build.items()},  # stages.gpc.build_gpc's own timings
        # the bag decoded again, every sweep deskewed and placed, chunk voxels, writing ply/laz/png/npz
        "gpc.assembly_and_io": round(gpc_s - sum(build.values()), 2),
    }
    counts = trep.get("sweeps") or {}
    sensor = trep.get("odometry_sensor")

    # after the clock: a bare decode of every sweep (how much of the two passes over the bag is reading) and the
    # trajectory's accuracy (what the build bought)
    survey = open_survey(ref.path, cfg.validate_, validate=False)
    t = time.perf_counter()
    n_decoded = sum(1 for _ in survey.iter_sweeps())
    decode_s = time.perf_counter() - t
    truth = survey.ground_truth()
    accuracy = None
    if truth is not None and truth.trajectory is not None:
        _, traj = _truth_to_map(trajectory, truth.trajectory)
        accuracy = {k: round(float(v), 2) for k, v in traj.items() if k in ("rmse_cm", "rmse_aligned_cm", "max_cm")}
    assert sensor is not None and survey.layout.lidar is not None
    return {"seconds": seconds, "cpu_s": cpu, "stage_s": stage_s, "import_s": round(import_s, 2),
            "sweeps_3d": int(counts.get(f"cloud:{sensor}", 0)), "sweeps_all": int(sum(counts.values())),
            "sweeps_by_sensor": counts, "odometry_sensor": sensor, "topic": survey.rig[sensor].topic,
            "bags": [str(p) for _, p in survey.layout.lidar.bags],
            "trajectory_source": trep.get("source"), "gpc_points": int(grep["n_points"]),
            "gpc_points_placed": int((grep.get("assembly") or {}).get("n_points", 0)),
            "trajectory_accuracy": accuracy, "decode_all_sweeps_s": round(decode_s, 2), "decoded_sweeps": n_decoded,
            "peak_rss_mb": peak, "rss_after_imports_mb": rss_before, "threads_at_end": threads}


def run_kiss_icp(bags: list[str], topic: str, kiss_config: dict[str, Any], work: str, verbose: bool) -> dict[str, Any]:
    """kiss-icp's own pipeline (OdometryPipeline + its rosbag dataloader) with our kiss-icp config, nothing else.

    kiss_config: our trajectory.kiss_icp resolved by stages.trajectory.kiss_config (KISSConfig.model_dump), given to
    kiss-icp as its YAML config file. This process imports nothing of farmmap."""
    t_import = time.perf_counter()
    if not verbose:
        os.environ["TQDM_DISABLE"] = "1"  # kiss-icp's progress bar (tqdm >= 4.66 reads it)
    import yaml
    from kiss_icp.datasets.rosbag import RosbagDataset
    from kiss_icp.pipeline import OdometryPipeline

    Path(work).mkdir(parents=True, exist_ok=True)
    config_path = Path(work) / "kiss_icp.yaml"
    config_path.write_text(yaml.safe_dump({**kiss_config, "out_dir": str(Path(work) / "results")}))
    data = Path(bags[0]) if len(bags) == 1 else Path(bags[0]).parent  # RosbagDataset: one bag, or a folder of a split bag
    import_s, rss_before = time.perf_counter() - t_import, peak_rss_mb()

    cpu0, t0 = _cpu_s(), time.perf_counter()
    dataset = RosbagDataset(data, topic)
    pipeline = OdometryPipeline(dataset, config=config_path)
    pipeline.run()
    seconds, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    return {"seconds": seconds, "cpu_s": cpu, "sweeps": int(len(dataset)), "import_s": round(import_s, 2),
            "registration_s": round(float(np.sum(pipeline.times)) * 1e-9, 2),  # register_frame alone, as kiss-icp times it
            "config": pipeline.config.model_dump(mode="json", exclude={"out_dir"}), "peak_rss_mb": peak_rss_mb(),
            "rss_after_imports_mb": rss_before, "threads_at_end": _threads_now()}


def run_lpc(root: str, date: str, preset: str | None, length_s: float, camera_map: bool) -> dict[str, Any]:
    """L-PC localisation of the survey's query sweeps in its G-PC, as lidar_eval_step runs it, each call timed."""
    _quiet_colmap(False)
    from pipeline.steps.lidar import gpc_step, load_gpc, lpc_queries, lpc_truth, trajectory_step
    from pipeline.steps.survey import ingest_step
    from pipeline.survey import open_survey
    from stages.lpc import localize_lpc, pose_error, prepare_map

    cfg, ref = _config(preset, length_s), _ref(root, date)
    t = time.perf_counter()
    ingest = ingest_step(ref, cfg, survey_key="bench")  # all cached by run_prep and run_ours
    trajectory = trajectory_step(ref, cfg, ingest, _camera_map(ref, cfg, ingest, camera_map))
    gpc = gpc_step(ref, cfg, ingest, trajectory)
    cached_s = time.perf_counter() - t
    assert trajectory is not None and gpc is not None
    survey = open_survey(ref.path, cfg.validate_, validate=False)
    truth = survey.ground_truth()
    assert truth is not None and truth.trajectory is not None, "the survey has no ground truth"
    A, to_map, _ = lpc_truth(trajectory, truth.trajectory, cfg)  # the frame lidar_eval judges in
    t = time.perf_counter()
    cloud = load_gpc(gpc)
    load_s = time.perf_counter() - t
    t = time.perf_counter()
    prepared = prepare_map(cloud, cfg.lpc)  # once per map, as lidar_eval and a robot do
    prepare_s = time.perf_counter() - t
    rows = []
    cpu0 = _cpu_s()
    for q in lpc_queries(survey, ingest, A, to_map):  # the same queries and guesses as lidar_eval_step's
        t = time.perf_counter()
        res = localize_lpc(q.points, prepared, q.guess, cfg.lpc)
        ms = (time.perf_counter() - t) * 1000.0
        t = time.perf_counter()  # the same query against the bare G-PC (a one-off query, `farmmap localize`)
        bare = localize_lpc(q.points, cloud, q.guess, cfg.lpc)
        ms_bare = (time.perf_counter() - t) * 1000.0
        mm, deg = pose_error(res.T_map_local, q.T_true)
        rows.append({"file": q.file, "ms": round(ms, 1), "ok": bool(res.ok), "error_mm": round(mm, 1),
                     "error_deg": round(deg, 3), "points": int(len(q.points)), "reason": res.reason,
                     "ms_unprepared": round(ms_bare, 1), "ok_unprepared": bool(bare.ok),
                     "error_mm_unprepared": round(pose_error(bare.T_map_local, q.T_true)[0], 1)})
    cpu = _cpu_s() - cpu0
    return {"queries": rows, "cached_steps_s": round(cached_s, 2), "load_gpc_s": round(load_s, 2),
            "prepare_map_s": round(prepare_s, 2),
            "gpc_points": int(len(cloud)), "cpu_s": cpu, "peak_rss_mb": peak_rss_mb(), "threads_at_end": _threads_now()}


def _kiss_config(preset: str | None, length_s: float) -> dict[str, Any]:
    """Our trajectory.kiss_icp as the KISSConfig our trajectory builds (kiss-icp's derived defaults filled in)."""
    from stages.trajectory.config import kiss_config

    return kiss_config(_config(preset, length_s).trajectory.kiss_icp).model_dump(mode="json", exclude={"out_dir"})


def _in_fresh_process(fn: Any, *args: Any) -> dict[str, Any]:
    """fn(*args) in a new spawned process: its peak RSS and its imports are its own."""
    with cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def _r(x: float, nd: int = 3) -> float:
    return round(float(x), nd)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--preset", default=None, help="config preset (quick: a smoke run with short surveys)")
    parser.add_argument("--base-s", type=float, default=None,
                        help="survey length of the comparison, s (default 20; quick 7); the build also runs at 2x")
    parser.add_argument("--camera-map", action="store_true",
                        help="fuse the camera map into the trajectory as the DAG does (built first, untimed)")
    parser.add_argument("--verbose", action="store_true", help="show COLMAP's INFO log and kiss-icp's progress bar")
    args = parser.parse_args()
    base_s = args.base_s or DEFAULT_BASE_S.get(args.preset, DEFAULT_BASE_S[None])
    camera_map = bool(args.camera_map)
    lengths = [base_s, 2 * base_s]

    from pipeline.config import field_config_path
    from pipeline.field import FieldConfig
    from stages.simulate import simulate_survey

    spec = FieldConfig.from_yaml(field_config_path(FIELD))
    started, load_before = time.perf_counter(), os.getloadavg()[0]

    with tempfile.TemporaryDirectory(prefix="farmmap-bench-lidar-") as tmp:
        roots: dict[float, str] = {}
        date, sim_s = "", 0.0
        for length in lengths:
            cfg = _config(args.preset, length)
            day = cfg.simulate.dates[0]
            date, roots[length] = day.isoformat(), str(Path(tmp) / f"{length:g}s")
            print(f"simulating a {length:g} s survey", flush=True)
            t0 = time.perf_counter()
            simulate_survey(spec, cfg.simulate, day, Path(roots[length]) / "surveys")
            sim_s += time.perf_counter() - t0

        prep: dict[float, dict[str, Any]] = {}
        ours: dict[float, dict[str, Any]] = {}
        kiss: dict[float, dict[str, Any]] = {}
        for length in lengths:
            what = "ingest and camera map" if camera_map else "ingest"
            print(f"{length:g} s survey: {what} (untimed)", flush=True)
            prep[length] = _in_fresh_process(run_prep, roots[length], date, args.preset, length, camera_map, args.verbose)
            print(f"{length:g} s survey: our G-PC build (trajectory + gpc)", flush=True)
            ours[length] = _in_fresh_process(run_ours, roots[length], date, args.preset, length, camera_map)
            print(f"{length:g} s survey: kiss-icp's pipeline on {ours[length]['topic']}", flush=True)
            kiss[length] = _in_fresh_process(run_kiss_icp, ours[length]["bags"], ours[length]["topic"],
                                             _kiss_config(args.preset, length), str(Path(tmp) / f"kiss-{length:g}s"),
                                             args.verbose)
        longest = lengths[-1]
        print(f"L-PC localisation in the {longest:g} s survey's G-PC", flush=True)
        lpc = _in_fresh_process(run_lpc, roots[longest], date, args.preset, longest, camera_map)

    mine, theirs = ours[base_s], kiss[base_s]
    if theirs["sweeps"] != mine["sweeps_3d"]:
        raise RuntimeError(f"kiss-icp read {theirs['sweeps']} sweeps, our trajectory {mine['sweeps_3d']}: not the same sweeps")
    queries = lpc["queries"]
    ms = [q["ms"] for q in queries]
    ms_bare = [q["ms_unprepared"] for q in queries]
    errors = [q["error_mm"] for q in queries]
    ok_errors = [q["error_mm"] for q in queries if q["ok"]]
    sizes = []
    for length in lengths:
        o, k = ours[length], kiss[length]
        sizes.append({"survey_s": length, "sweeps_3d": o["sweeps_3d"], "sweeps_all": o["sweeps_all"],
                      "gpc_points": o["gpc_points"], "gpc_points_placed": o["gpc_points_placed"],
                      "peak_rss_mb": o["peak_rss_mb"], "rss_after_imports_mb": o["rss_after_imports_mb"],
                      "peak_rss_mb_kiss_icp": k["peak_rss_mb"], "seconds": _r(o["seconds"], 2),
                      "seconds_kiss_icp": _r(k["seconds"], 2), "cpu_s": _r(o["cpu_s"], 2),
                      "cpu_s_kiss_icp": _r(k["cpu_s"], 2), "overhead_vs_kiss_icp": _r(o["seconds"] / k["seconds"]),
                      "overhead_vs_kiss_icp_cpu": _r(o["cpu_s"] / k["cpu_s"]), "stage_s": o["stage_s"],
                      "trajectory_source": o["trajectory_source"], "trajectory_accuracy": o["trajectory_accuracy"],
                      "prep": prep[length]})
    small, large = sizes[0], sizes[-1]
    result: dict[str, Any] = {
        "date": date,
        "survey_s": base_s,
        "overhead_vs_kiss_icp": _r(mine["seconds"] / theirs["seconds"]),
        "sweeps_per_s": _r(mine["sweeps_3d"] / mine["seconds"], 2),
        "sweeps_per_s_kiss_icp": _r(theirs["sweeps"] / theirs["seconds"], 2),
        "lpc_p50_ms": _r(np.percentile(ms, 50), 1) if ms else None,
        "lpc_p95_ms": _r(np.percentile(ms, 95), 1) if ms else None,
        # the same queries against the bare G-PC, in the same run: what prepare_map buys per query
        "lpc_unprepared_p50_ms": _r(np.percentile(ms_bare, 50), 1) if ms_bare else None,
        "lpc_prepared_speedup": _r(float(np.sum(ms_bare)) / float(np.sum(ms))) if ms else None,
        "lpc_prepare_map_s": lpc["prepare_map_s"],
        "lpc_ok_fraction": _r(len(ok_errors) / len(queries)) if queries else None,
        "lpc_error_median_mm": _r(np.median(errors), 1) if errors else None,  # all queries, failed ones included
        "lpc_error_max_mm": _r(np.max(errors), 1) if errors else None,
        "lpc_ok_error_median_mm": _r(np.median(ok_errors), 1) if ok_errors else None,  # the ok ones (lidar_eval's)
        "peak_rss_mb": max(*(o["peak_rss_mb"] for o in ours.values()), lpc["peak_rss_mb"]),
        "peak_rss_mb_kiss_icp": max(k["peak_rss_mb"] for k in kiss.values()),
        "peak_rss_ratio_2x": _r(large["peak_rss_mb"] / small["peak_rss_mb"]),  # 2 means memory grows with length
        "gpc_points_ratio_2x": _r(large["gpc_points"] / small["gpc_points"]),
        "overhead_vs_kiss_icp_cpu": _r(mine["cpu_s"] / theirs["cpu_s"]),
        "sweeps_per_s_cpu": _r(mine["sweeps_3d"] / mine["cpu_s"], 2),
        "sweeps_per_s_kiss_icp_cpu": _r(theirs["sweeps"] / theirs["cpu_s"], 2),
        "all_sweeps_per_s": _r(mine["sweeps_all"] / mine["seconds"], 2),
        "comparison": {
            "survey_s": base_s, "sweeps_3d": mine["sweeps_3d"], "sweeps_all": mine["sweeps_all"],
            "sweeps_by_sensor": mine["sweeps_by_sensor"], "topic": mine["topic"],
            "ours_s": _r(mine["seconds"], 2), "kiss_icp_s": _r(theirs["seconds"], 2),
            "ours_cpu_s": _r(mine["cpu_s"], 2), "kiss_icp_cpu_s": _r(theirs["cpu_s"], 2),
            "ours_realtime_factor": _r(mine["seconds"] / base_s),  # build seconds per second of survey
            "kiss_icp_realtime_factor": _r(theirs["seconds"] / base_s),
            "ours_stage_s": mine["stage_s"],
            "kiss_icp_registration_s": theirs["registration_s"],  # register_frame alone; the rest is its bag reading
            "decode_all_sweeps_s": mine["decode_all_sweeps_s"],  # one bare pass over the bag: ours makes two
            "trajectory_source": mine["trajectory_source"], "trajectory_accuracy": mine["trajectory_accuracy"],
            "camera_map": camera_map, "import_s": mine["import_s"], "import_s_kiss_icp": theirs["import_s"],
            "kiss_icp_config": theirs["config"],
        },
        "sizes": sizes,
        "lpc": {"survey_s": longest, "gpc_points": lpc["gpc_points"], "n_queries": len(queries),
                "n_ok": len(ok_errors), "max_ms": _r(max(ms), 1) if ms else None, "load_gpc_s": lpc["load_gpc_s"],
                "cached_steps_s": lpc["cached_steps_s"], "cpu_s": _r(lpc["cpu_s"], 2),
                "peak_rss_mb": lpc["peak_rss_mb"], "queries": queries},
        "threads": {
            "cpus": os.cpu_count(),
            "ours_at_end": mine["threads_at_end"], "kiss_icp_at_end": theirs["threads_at_end"],
            "lpc_at_end": lpc["threads_at_end"],
            "kiss_icp_max_num_threads": theirs["config"]["registration"]["max_num_threads"],  # 0: all cores
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        },
        "simulate_s_untimed": _r(sim_s, 1),
    }
    write_result(args.out, "lidar", result, started, load_before)


if __name__ == "__main__":
    main()
