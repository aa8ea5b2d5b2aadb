"""Seasonal-merge benchmark (issue 5, "cheap updates"): adding one date to a season beside rebuilding all of them.

Writes <out>/season.json. The real pipeline is driven as `farmmap map` drives it
(workflows.run.materialize_survey on a FarmmapResource, the camera DAG and
map_version, which merges the date into the season of the previous version and
publishes it), on the first `--dates` dates of the simulated demo season, each
a `--duration-s` survey. The surveys are simulated first, untimed.

- `rebuild_s`: every date built in order from nothing into a fresh store and
  work area (one fresh process and Dagster instance); `rebuild_dates` holds
  each date's time, stage times and merge time;
- `refresh_s`: adding the last date to a store holding the dates before it
  (a copy of the rebuild's store taken just before its last date): only that
  date's stages, the merge (which starts from the parent version's season.json,
  its optimised graph) and publishing, in another fresh process with an empty
  work area and a new Dagster instance, as a user's next `farmmap map` runs;
- `refresh_vs_rebuild` = refresh_s / rebuild_s (issue 5's target: <= 0.5);
- `merge_s`: the merge step alone in the refresh (the published version's
  metrics.json `timings_s.merge`);
- `trajectory_rmse_cm`: per date, from the refreshed version's metrics.json
  `merge` block (keyframe base_link RMSE against ground truth after one
  similarity over all dates);
- `peak_rss_mb`: the larger of the two processes' peaks.
Wall times are the figures; the heavy imports are done before the clock starts
in each process (`import_s`), so both sides count pipeline work only. `*_cpu_s`
twins and `load_avg_1min` show how much others sharing the cores swayed them.

`--preset quick` is a smoke run (2 dates of 8 s: about three minutes). No number here is asserted anywhere.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.measure import write_result

FIELD = "demo"
# (dates, survey seconds per date) per preset
DEFAULTS = {None: (3, 20.0), "quick": (2, 8.0)}


def _peak_rss_mb() -> float:
    self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # the largest waited-for child
    return round(max(self_kb, children_kb) / 1024.0, 1)


def _cpu_s() -> float:
    """CPU seconds of this process (all its threads) and of its waited-for children."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        usage = resource.getrusage(who)
        total += usage.ru_utime + usage.ru_stime
    return total


def _warm_imports() -> float:
    """Import what the DAG's steps import lazily, so that the first timed date pays no import time."""
    t0 = time.perf_counter()
    import cv2  # noqa: F401
    import dagster  # noqa: F401
    import pycolmap  # noqa: F401

    import stages.sfm  # noqa: F401  (imports zlib before pycolmap: see stages/sfm/__init__.py)
    import stages.grid  # noqa: F401
    import stages.reloc  # noqa: F401
    import stages.season  # noqa: F401
    import stages.evaluate  # noqa: F401
    import stages.report  # noqa: F401
    import pipeline.steps.camera  # noqa: F401
    import pipeline.steps.publish  # noqa: F401
    import pipeline.steps.season  # noqa: F401
    import workflows.assets  # noqa: F401
    import workflows.run  # noqa: F401

    return round(time.perf_counter() - t0, 2)


def _step_seconds(instance: Any, run_id: str) -> dict[str, float]:
    """Each asset's wall time in the run, from its steps' STEP_START and STEP_SUCCESS/FAILURE events: the steps of a
    graph asset (camera_sfm.sfm_plan, camera_sfm.sfm_tile[tile_000], ...) add up under the asset's name."""
    start: dict[str, float] = {}
    took: dict[str, float] = {}
    for record in instance.all_logs(run_id):
        event = record.dagster_event
        if event is None or event.step_key is None:
            continue
        if event.event_type_value == "STEP_START":
            start[event.step_key] = record.timestamp
        elif event.event_type_value in ("STEP_SUCCESS", "STEP_FAILURE") and event.step_key in start:
            asset = event.step_key.split(".")[0]
            took[asset] = round(took.get(asset, 0.0) + record.timestamp - start[event.step_key], 2)
    return took


def build_dates(surveys: str, work: str, store: str, dates: list[str], preset: str | None, overrides: list[str],
                lidar: bool, snapshot_before_last: str | None, verbose: bool) -> dict[str, Any]:
    """Materialise `dates` in order into `store` through the DAG, each timed; with `snapshot_before_last`, copy the
    store there (untimed) just before the last date is built. Runs in a fresh process (see _in_fresh_process)."""
    import pycolmap

    if not verbose:  # COLMAP's INFO log is thousands of lines per run
        pycolmap.logging.minloglevel = pycolmap.logging.WARNING
    import_s = _warm_imports()
    import dagster as dg

    from pipeline.store import load_map
    from workflows.assets import lidar_assets, survey_assets
    from workflows.partitions import partition_key
    from workflows.resources import FarmmapResource
    from workflows.run import materialize_survey

    res = FarmmapResource(surveys_root=surveys, work_root=work, store_root=store, preset=preset, overrides=overrides)
    selection = [a.key.to_user_string() for a in survey_assets if lidar or a not in lidar_assets]
    per_date: list[dict[str, Any]] = []
    total_s = total_cpu = 0.0
    with dg.DagsterInstance.ephemeral() as instance:
        for i, date in enumerate(dates):
            if snapshot_before_last is not None and i == len(dates) - 1:
                if Path(store).exists():
                    shutil.copytree(store, snapshot_before_last)
                else:
                    Path(snapshot_before_last).mkdir(parents=True)
            cpu0, t0 = _cpu_s(), time.perf_counter()
            outcome = materialize_survey(res, partition_key(FIELD, date), instance, selection=selection)
            seconds, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
            total_s += seconds
            total_cpu += cpu
            if outcome.error is not None:
                raise RuntimeError(f"{date}: {outcome.error}")
            failed = [name for name, (passed, _) in outcome.checks.items() if not passed]
            version = outcome.materialized.get("map_version", {}).get("version")
            if failed or version is None or not version.startswith("v"):
                details = {n: m for n, (p, m) in outcome.checks.items() if not p}
                raise RuntimeError(f"{date}: not published (version {version!r}, failed checks {details})")
            metrics = load_map(store, FIELD, version).read_json("metrics.json")
            timings = metrics.get("timings_s", {})
            merge = metrics.get("merge", {})
            per_date.append({"date": date, "seconds": round(seconds, 2), "cpu_s": round(cpu, 2), "version": version,
                             "merge_s": timings.get("merge"), "visual_ok": (merge.get("visual") or {}).get("ok"),
                             "step_s": _step_seconds(instance, outcome.run_id)})
            print(f"  {date}: {seconds:.1f} s -> {version}", flush=True)
    last = load_map(store, FIELD)
    metrics = last.read_json("metrics.json")
    return {"seconds": total_s, "cpu_s": total_cpu, "dates": per_date, "import_s": import_s,
            "version": last.name, "version_dates": list(last.dates), "merge": metrics.get("merge", {}),
            "timings_s": metrics.get("timings_s", {}), "peak_rss_mb": _peak_rss_mb()}


def _in_fresh_process(fn: Any, *args: Any) -> dict[str, Any]:
    """fn(*args) in a new spawned process: its peak RSS, its imports and its Dagster instance are its own."""
    with cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def _rmse(merge: dict[str, Any]) -> dict[str, float]:
    return {d: round(float(v), 2) for d, v in (merge.get("trajectory_rmse_cm") or {}).items()}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--preset", default=None, help="config preset (quick: a smoke run, 2 dates of 8 s)")
    parser.add_argument("--dates", type=int, default=None,
                        help="number of dates of the demo season, N >= 2 (default 3; quick 2): refresh adds the N-th")
    parser.add_argument("--duration-s", type=float, default=None,
                        help="survey length per date, s (simulate.duration_s; default 20; quick 8)")
    parser.add_argument("--lidar", action="store_true", help="also build the lidar map of each date (much slower)")
    parser.add_argument("--verbose", action="store_true", help="show COLMAP's INFO log")
    args = parser.parse_args()
    n_default, duration_default = DEFAULTS.get(args.preset, DEFAULTS[None])
    n = args.dates or n_default
    duration = args.duration_s or duration_default
    if n < 2:
        parser.error("--dates must be at least 2 (a refresh adds a date to a season)")

    from pipeline.config import field_config_path, load_config
    from pipeline.field import FieldConfig
    from stages.simulate import simulate_survey

    overrides = [f"simulate.duration_s={duration}"]
    cfg = load_config(preset=args.preset, overrides=overrides)
    if n > len(cfg.simulate.dates):
        parser.error(f"--dates {n}: the simulated season has {len(cfg.simulate.dates)} dates")
    days = list(cfg.simulate.dates)[:n]
    dates = [d.isoformat() for d in days]
    spec = FieldConfig.from_yaml(field_config_path(FIELD))
    started, load_before = time.perf_counter(), os.getloadavg()[0]

    with tempfile.TemporaryDirectory(prefix="farmmap-bench-season-") as tmp:
        root = Path(tmp)
        os.environ["DAGSTER_HOME"] = str(root / "dagster")  # never data/dagster; the instances are ephemeral anyway
        (root / "dagster").mkdir()
        (root / "dagster" / "dagster.yaml").write_text("telemetry:\n  enabled: false\n")
        surveys = root / "surveys"
        sim_s = 0.0
        for day in days:
            print(f"simulating {FIELD} {day} ({duration:g} s survey)", flush=True)
            t0 = time.perf_counter()
            simulate_survey(spec, cfg.simulate, day, surveys)
            sim_s += time.perf_counter() - t0

        print(f"rebuild: {n} dates from nothing", flush=True)
        snapshot = root / "store-before-last"
        rebuild = _in_fresh_process(build_dates, str(surveys), str(root / "rebuild" / "work"),
                                    str(root / "rebuild" / "maps"), dates, args.preset, overrides, args.lidar,
                                    str(snapshot), args.verbose)
        print(f"refresh: {dates[-1]} added to the store of {', '.join(dates[:-1])}", flush=True)
        refresh = _in_fresh_process(build_dates, str(surveys), str(root / "refresh" / "work"), str(snapshot),
                                    dates[-1:], args.preset, overrides, args.lidar, None, args.verbose)

    added = refresh["dates"][0]
    result: dict[str, Any] = {
        "n_dates": n,
        "dates": dates,
        "survey_duration_s": duration,
        "refresh_s": round(refresh["seconds"], 2),
        "rebuild_s": round(rebuild["seconds"], 2),
        "refresh_vs_rebuild": round(refresh["seconds"] / rebuild["seconds"], 3),
        "merge_s": refresh["timings_s"].get("merge"),
        "trajectory_rmse_cm": _rmse(refresh["merge"]),
        "peak_rss_mb": max(rebuild["peak_rss_mb"], refresh["peak_rss_mb"]),
        "refresh_vs_rebuild_cpu": round(refresh["cpu_s"] / rebuild["cpu_s"], 3),
        "refresh": {"date": added["date"], "seconds": added["seconds"], "cpu_s": added["cpu_s"],
                    "version": refresh["version"], "version_dates": refresh["version_dates"],
                    "merge_s": added["merge_s"], "visual_ok": added["visual_ok"], "step_s": added["step_s"],
                    "import_s": refresh["import_s"], "peak_rss_mb": refresh["peak_rss_mb"]},
        "rebuild": {"seconds": round(rebuild["seconds"], 2), "cpu_s": round(rebuild["cpu_s"], 2),
                    "version": rebuild["version"], "version_dates": rebuild["version_dates"],
                    "import_s": rebuild["import_s"], "peak_rss_mb": rebuild["peak_rss_mb"],
                    "trajectory_rmse_cm": _rmse(rebuild["merge"])},
        "rebuild_dates": rebuild["dates"],  # per date: its time, its steps' times, the merge's time
        "date_s": {d["date"]: d["seconds"] for d in rebuild["dates"]},
        "lidar": args.lidar,
        "simulate_s_untimed": round(sim_s, 1),
        "cpus": os.cpu_count(),
    }
    write_result(args.out, "season", result, started, load_before)


if __name__ == "__main__":
    main()
