"""Camera-map benchmark (issue 3): our camera map beside naive pycolmap, growth with survey length, relocalisation.

Writes <out>/camera.json. Everything is measured side by side in one run, on
synthetic demo surveys of one date (640x480 video, 6 fps), and reported as
ratios and per minute of video:
- `speedup_vs_naive`: naive time over our time on the same survey
  (`--naive-s` seconds long). Ours is the pipeline's own steps from the survey
  folder (ingest, keyframes, SfM with odometry/GNSS, mesh grid); naive is
  every frame written as an image, exhaustive matching and pycolmap's default
  incremental mapper (stages.sfm.naive_reconstruction). Goal: >= 10x at equal
  or better `registered_fraction` (ours: of the keyframes; naive: of all frames);
- `growth_exponent`: least-squares slope of log(our time) against log(video
  length) over surveys of 1x, 2x and 4x length (goal: near 1, linear).
  The three surveys drive one field of six short rows (GROWTH_LAYOUT) and stop
  at the end of their 1st, 2nd and 4th U-turn, so 1x is one lane and one turn
  and 4x is four of each: the same mix of straights and turns at every length.
  A U-turn gives more keyframes per second than a straight, so cutting the
  demo field's long rows at fixed seconds (one straight row at 1x, turns only
  from 2x on) made the path, not the pipeline, grow superlinearly (1.2).
  `--base-s` cuts at fixed seconds instead (the quick smoke run does).
  `growth_exponent_keyframes` is the slope against keyframes;
- `reloc_p50_ms`, `reloc_p95_ms`: relocalisation latency per query (the
  answer's timings_ms["total"]) in the map of the longest survey, over its
  station queries and every `--query-stride`-th video frame that is not a
  keyframe (goal: p95 < 150 ms);
- `peak_rss_mb`: peak memory of our camera map (each measured run is a fresh
  process, so a run's peak is its own), beside the naive one's and reloc's.
Wall times are the figures; `*_cpu` twins (CPU seconds of the process, all
threads) and `load_avg_1min` show how much others sharing the cores swayed them.

`--preset quick` is a smoke run (naive 4 s, growth 4/8/16 s: about two minutes).
Surveys are simulated first, untimed. No number here is asserted anywhere.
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

import stages.sfm  # noqa: F401  (imports zlib before pycolmap: see stages/sfm/__init__.py)
from bench.measure import peak_rss_mb, write_result
from pipeline.config import FarmmapConfig, field_config_path, load_config
from pipeline.field import FieldConfig
from pipeline.steps.common import SurveyRef

FIELD = "demo"
# (naive_s, base_s) per preset: the naive run is quadratic in frames, so its survey stays short.
# base_s None: the growth surveys stop at whole lane + U-turn periods (growth_lengths_s).
DEFAULT_LENGTHS: dict[str | None, tuple[float, float | None]] = {None: (20.0, None), "quick": (4.0, 4.0)}
# The growth runs' field: the demo field's rows, six of them and 4 m long (period about 37 s), so that
# 4x is four lanes and four U-turns inside the demo boundary (lanes at y = 2..10, boundary y <= 12).
GROWTH_LAYOUT = ["simulate.layout.rows=[cabbage,bean,cabbage,bean,cabbage,bean]", "simulate.layout.row_length_m=4"]
GROWTH_FACTORS = (1, 2, 4)




def growth_lengths_s(cfg: FarmmapConfig, factors: tuple[int, ...] = GROWTH_FACTORS) -> list[float]:
    """Survey lengths (s) that end as the robot leaves its k-th U-turn, for k in `factors`.

    The drive is the simulator's own (its serpentine at its speed profile for the first
    date), so a cut at these times holds exactly k lanes and k turns.
    """
    from stages.simulate.field import Terrain
    from stages.simulate.path import DS, _uturn, drive, serpentine
    from stages.simulate.rng import key_of

    sim = cfg.simulate.model_copy(update={"duration_s": None})  # the whole drive, not the preset's cut
    lay = sim.layout
    if len(lay.rows) - 1 <= max(factors):
        raise ValueError(f"the growth layout has {len(lay.rows) - 1} lanes; {max(factors)} lanes and turns need more")
    path = serpentine(sim)
    traj = drive(sim, path, Terrain(sim), key_of(sim.dates[0].isoformat()))
    straight = int(round((lay.row_length_m + 2 * sim.lane_overrun_m) / DS))
    period_m = (straight + len(_uturn(lay.row_spacing_m, sim.turn_ramp_m))) * DS
    return [round(float(np.interp(k * period_m, traj.s, traj.t)), 2) for k in factors]


def _cpu_s() -> float:
    """CPU seconds of this process, all its threads: less swayed than wall time by others sharing the cores."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _video_duration_s(path: Path, cfg: FarmmapConfig) -> tuple[float, int]:
    from pipeline.survey import open_survey

    times = open_survey(path, cfg.validate_, validate=False).frame_times()
    return float(times[-1] - times[0]), int(len(times))


def run_ours(ref: SurveyRef, cfg: FarmmapConfig) -> dict[str, Any]:
    """Our camera map from the survey folder, as `farmmap map` builds it: ingest, keyframes, SfM, grid steps."""
    from pipeline.steps.camera import grid_step, sfm_step
    from pipeline.steps.survey import ingest_step, keyframes_step

    stage_s: dict[str, float] = {}
    cpu0, t0 = _cpu_s(), time.perf_counter()
    ingest = ingest_step(ref, cfg, survey_key="bench")  # a fresh work root: the survey key only names the result
    stage_s["ingest"] = time.perf_counter() - t0
    t = time.perf_counter()
    keyframes = keyframes_step(ref, cfg, ingest)
    stage_s["keyframes"] = time.perf_counter() - t
    t = time.perf_counter()
    sfm = sfm_step(ref, cfg, ingest, keyframes)
    stage_s["sfm"] = time.perf_counter() - t
    t = time.perf_counter()
    grid = grid_step(ref, cfg, ingest, sfm)
    stage_s["grid"] = time.perf_counter() - t
    total, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    assert keyframes is not None and sfm is not None and grid is not None
    rep = sfm.report()
    return {"seconds": total, "cpu_s": cpu, "stage_s": {k: round(v, 2) for k, v in stage_s.items()},
            "keyframes": int(rep["keyframes_in"]), "registered": int(rep["stats"]["registered"]),
            "registered_fraction": float(rep["registered_fraction"]), "peak_rss_mb": peak_rss_mb()}


def run_naive(ref: SurveyRef, cfg: FarmmapConfig, work: Path) -> dict[str, Any]:
    """The baseline: every frame written as PNG, then exhaustive matching + pycolmap's default mapper on all of them."""
    import cv2

    from pipeline.survey import open_survey
    from stages.sfm import naive_reconstruction

    cpu0, t0 = _cpu_s(), time.perf_counter()
    survey = open_survey(ref.path, cfg.validate_, validate=False)
    images = work / "images"
    images.mkdir(parents=True)
    names = []
    for frame in survey.iter_frames():
        names.append(f"{frame.index:06d}.png")
        cv2.imwrite(str(images / names[-1]), cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))
    write_s = time.perf_counter() - t0
    model = naive_reconstruction(images, names, work / "colmap", cfg.sfm, survey.calibration)
    total, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    registered = model.reconstruction.num_reg_images()
    return {"seconds": total, "cpu_s": cpu, "stage_s": {"write_frames": round(write_s, 2), "sfm": round(total - write_s, 2)},
            "frames": len(names), "registered": registered,
            "registered_fraction": round(registered / len(names), 4), "peak_rss_mb": peak_rss_mb()}


def run_reloc(ref: SurveyRef, cfg: FarmmapConfig, query_stride: int) -> dict[str, Any]:
    """Relocalise station queries and held-out video frames in the map that run_ours built for `ref`."""
    import cv2
    import pycolmap

    from pipeline.steps.camera import sfm_step
    from pipeline.steps.survey import ingest_step, keyframes_step
    from pipeline.survey import open_survey
    from stages.reloc import Relocalizer, run_reloc_index

    ingest = ingest_step(ref, cfg, survey_key="bench")  # cached: the results run_ours wrote
    keyframes = keyframes_step(ref, cfg, ingest)
    sfm = sfm_step(ref, cfg, ingest, keyframes)
    assert keyframes is not None and sfm is not None
    survey = open_survey(ref.path, cfg.validate_, validate=False)
    rec = pycolmap.Reconstruction(str(sfm.path / "sfm"))
    index = run_reloc_index(rec, keyframes.path / "images", cfg.reloc, sfm.path / "colmap" / "database.db")
    reloc = Relocalizer(index.index, cfg.reloc, rec)
    latency: dict[str, list[float]] = {"station": [], "frame": []}
    ok = {"station": 0, "frame": 0}
    truth = survey.ground_truth()
    for q in truth.queries if truth is not None else []:
        path = survey.path / "queries" / q.file
        if path.suffix.lower() in (".png", ".jpg", ".jpeg"):
            bgr = cv2.imread(str(path))
            assert bgr is not None, path
            answer = reloc.localize(np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8), survey.calibration)
            latency["station"].append(answer.timings_ms["total"])
            ok["station"] += answer.ok
    keyframe_indices = {int(n.split(".")[0]) for n in (p.name for p in (keyframes.path / "images").glob("*.png"))}
    held_out = [i for i in range(len(survey.frame_times())) if i not in keyframe_indices][::query_stride]
    for frame in survey.iter_frames(indices=held_out):
        answer = reloc.localize(frame.image, survey.calibration)
        latency["frame"].append(answer.timings_ms["total"])
        ok["frame"] += answer.ok
    every = latency["station"] + latency["frame"]
    return {"p50_ms": float(np.percentile(every, 50)), "p95_ms": float(np.percentile(every, 95)),
            "max_ms": float(np.max(every)), "queries": len(every), "station_queries": len(latency["station"]),
            "frame_queries": len(latency["frame"]), "ok_fraction": (ok["station"] + ok["frame"]) / len(every),
            "station_ok_fraction": round(ok["station"] / len(latency["station"]), 3) if latency["station"] else None,
            "index_keyframes": len(index.index.names), "index_build_s": index.report["build_s"],
            "peak_rss_mb": peak_rss_mb()}


def _job(fn: Any, verbose: bool, *args: Any) -> dict[str, Any]:
    import pycolmap

    if not verbose:  # COLMAP's INFO log is thousands of lines per run
        pycolmap.logging.minloglevel = int(pycolmap.logging.WARNING)
    return fn(*args)


def _in_fresh_process(fn: Any, verbose: bool, *args: Any) -> dict[str, Any]:
    """fn(*args) in a new spawned process: its peak RSS and its imports are its own."""
    with cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(_job, fn, verbose, *args).result()


def growth_exponent(sizes: list[float], seconds: list[float]) -> float:
    """Least-squares slope of log(seconds) against log(size), e.g. video length: 1 is linear, 2 quadratic."""
    return float(np.polyfit(np.log(sizes), np.log(seconds), 1)[0])


def _per_min(seconds: float, duration_s: float) -> float:
    return round(seconds / (duration_s / 60.0), 2)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--preset", default=None, help="config preset (quick: a smoke run with tiny surveys)")
    parser.add_argument("--naive-s", type=float, default=None,
                        help="survey length for the naive comparison, s (default 20; quick 4): naive is quadratic")
    parser.add_argument("--base-s", type=float, default=None,
                        help="growth runs at 1x, 2x and 4x this survey length, s (default: whole lane + "
                             "U-turn periods of the growth field, about 39/76/151 s; quick 4)")
    parser.add_argument("--verbose", action="store_true", help="show COLMAP's INFO log")
    parser.add_argument("--query-stride", type=int, default=4,
                        help="every N-th non-keyframe video frame is also a relocalisation query")
    args = parser.parse_args()
    naive_s, base_s = DEFAULT_LENGTHS.get(args.preset, DEFAULT_LENGTHS[None])
    naive_s = args.naive_s or naive_s
    base_s = args.base_s or base_s
    growth_cfg = load_config(preset=args.preset, overrides=GROWTH_LAYOUT)
    growth_s = ([base_s * k for k in GROWTH_FACTORS] if base_s is not None
                else growth_lengths_s(growth_cfg))
    spec = FieldConfig.from_yaml(field_config_path(FIELD))
    started, load_before = time.perf_counter(), os.getloadavg()[0]

    with tempfile.TemporaryDirectory(prefix="farmmap-bench-camera-") as tmp:
        from stages.simulate import simulate_survey

        refs: dict[float, SurveyRef] = {}
        cfgs: dict[float, FarmmapConfig] = {}
        videos: dict[float, tuple[float, int]] = {}
        for length in sorted({naive_s, *growth_s}):
            # the comparison with naive drives the demo field; the growth runs drive the growth field
            layout = [] if length == naive_s and length not in growth_s else GROWTH_LAYOUT
            cfg = load_config(preset=args.preset, overrides=[*layout, f"simulate.duration_s={length}"])
            root = Path(tmp) / f"{length:g}s"
            date = cfg.simulate.dates[0]
            print(f"simulating a {length:g} s survey", flush=True)
            simulate_survey(spec, cfg.simulate, date, root / "surveys")
            refs[length] = SurveyRef(FIELD, date.isoformat(), root / "surveys", root / "work")
            cfgs[length], videos[length] = cfg, _video_duration_s(refs[length].path, cfg)

        ours: dict[float, dict[str, Any]] = {}
        for length in sorted({naive_s, *growth_s}):
            print(f"our camera map, {length:g} s survey", flush=True)
            ours[length] = _in_fresh_process(run_ours, args.verbose, refs[length], cfgs[length])
        print(f"naive pycolmap, {naive_s:g} s survey ({videos[naive_s][1]} frames, exhaustive)", flush=True)
        naive = _in_fresh_process(run_naive, args.verbose, refs[naive_s], cfgs[naive_s], Path(tmp) / "naive")
        longest = growth_s[-1]
        print(f"relocalisation in the {longest:g} s map", flush=True)
        reloc = _in_fresh_process(run_reloc, args.verbose, refs[longest], cfgs[longest], args.query_stride)

    video_s, frames = videos[naive_s]
    mine = ours[naive_s]
    result: dict[str, Any] = {
        "date": refs[naive_s].date,
        "speedup_vs_naive": round(naive["seconds"] / mine["seconds"], 2),
        "registered_fraction": mine["registered_fraction"],
        "registered_fraction_naive": naive["registered_fraction"],
        "growth_exponent": round(growth_exponent([videos[g][0] for g in growth_s], [ours[g]["seconds"] for g in growth_s]), 3),
        "reloc_p50_ms": round(reloc["p50_ms"], 1),
        "reloc_p95_ms": round(reloc["p95_ms"], 1),
        "peak_rss_mb": max(r["peak_rss_mb"] for r in [*ours.values(), reloc]),
        "speedup_vs_naive_cpu": round(naive["cpu_s"] / mine["cpu_s"], 2),
        # the same slope against keyframes: apart from how many keyframes the path gives (turns give more per minute)
        "growth_exponent_keyframes": round(growth_exponent([ours[g]["keyframes"] for g in growth_s],
                                                           [ours[g]["seconds"] for g in growth_s]), 3),
        "growth_exponent_cpu": round(growth_exponent([videos[g][0] for g in growth_s], [ours[g]["cpu_s"] for g in growth_s]), 3),
        "comparison": {
            "video_s": round(video_s, 2), "frames": frames, "keyframes": mine["keyframes"],
            "ours_s": round(mine["seconds"], 2), "naive_s": round(naive["seconds"], 2),
            "ours_cpu_s": round(mine["cpu_s"], 2), "naive_cpu_s": round(naive["cpu_s"], 2),
            "ours_s_per_video_min": _per_min(mine["seconds"], video_s),
            "naive_s_per_video_min": _per_min(naive["seconds"], video_s),
            "ours_stage_s": mine["stage_s"], "naive_stage_s": naive["stage_s"],
            "registered": mine["registered"], "registered_naive": naive["registered"],
            "peak_rss_mb_ours": mine["peak_rss_mb"], "peak_rss_mb_naive": naive["peak_rss_mb"],
        },
        "growth_layout": GROWTH_LAYOUT,
        "growth_cut": "fixed seconds (--base-s)" if base_s is not None else "whole lane + U-turn periods",
        "growth": [
            {"video_s": round(videos[g][0], 2), "frames": videos[g][1], "keyframes": ours[g]["keyframes"],
             "seconds": round(ours[g]["seconds"], 2), "cpu_s": round(ours[g]["cpu_s"], 2),
             "s_per_video_min": _per_min(ours[g]["seconds"], videos[g][0]),
             "registered_fraction": ours[g]["registered_fraction"], "stage_s": ours[g]["stage_s"],
             "peak_rss_mb": ours[g]["peak_rss_mb"]}
            for g in growth_s
        ],
        "reloc": {**{k: v for k, v in reloc.items() if k not in ("p50_ms", "p95_ms")},
                  "max_ms": round(reloc["max_ms"], 1), "ok_fraction": round(reloc["ok_fraction"], 3),
                  "video_s": round(videos[longest][0], 2)},
        "threads": cfgs[naive_s].sfm.num_threads, "cpus": os.cpu_count(),
    }
    write_result(args.out, "camera", result, started, load_before)


if __name__ == "__main__":
    main()
