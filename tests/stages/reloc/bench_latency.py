"""Latency of relocalisation on the walk benchmark (a script, not a test): p50 / p95 per query and per step.

    python tests/stages/reloc/bench_latency.py [--work DIR] [--repeats 3]

Builds the 40-keyframe walk map (reloc_walk.build_walk; reused from --work if it is there), then localises the
15 held-out frames at 848x480 (the video) and as central 640x480 crops (the robot's 6 fps stream, camera cx moved),
with the default half-resolution query SIFT and with full-resolution (first_octave 0) for comparison. Prints wall
and process-CPU time; the machine's load average is printed too, because other jobs share the cores.
"""

from __future__ import annotations

import zlib  # noqa: F401  (before pycolmap: see stages/sfm/__init__.py)

import argparse
import json
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np
import pycolmap

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from reloc_walk import FAST_SIFT, build_walk, interpolated_pose  # noqa: E402

from stages.reloc import RelocConfig, Relocalizer, build_reloc_index  # noqa: E402


def load_or_build(work: Path) -> tuple[pycolmap.Reconstruction, dict[str, float], dict[int, np.ndarray], dict[int, float]]:
    cache = work / "bench.pkl"
    if cache.is_file():
        times, queries, qtimes = pickle.loads(cache.read_bytes())
        return pycolmap.Reconstruction(str(work / "sfm")), times, queries, qtimes
    walk = build_walk(work)
    (work / "sfm").mkdir(exist_ok=True)
    walk.reconstruction.write(str(work / "sfm"))
    cache.write_bytes(pickle.dumps((walk.times, walk.queries, walk.query_times)))
    return walk.reconstruction, walk.times, walk.queries, walk.query_times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--work", type=Path, default=Path("/tmp/farmmap_reloc_bench"))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    pycolmap.logging.minloglevel = 2
    rec, times, queries, qtimes = load_or_build(args.work)
    base = RelocConfig(extraction_options=FAST_SIFT)
    index = build_reloc_index(rec, args.work / "images", base, args.work / "work" / "database.db")
    full_cam = index.map_camera()
    crop_cam = pycolmap.Camera.create_from_model_name(1, full_cam.model_name, 1.0, 640, 480)
    params = [float(p) for p in full_cam.params]
    params[1] -= 104.0
    crop_cam.params = params
    report = {}
    for label, query_sift in [("half-res query SIFT (default)", base.query_extraction_options),
                              ("full-res query SIFT", {"sift": {"first_octave": 0}})]:
        cfg = base.model_copy(update={"query_extraction_options": query_sift})
        loc = Relocalizer(index, cfg)
        for size, cam, cut in [("848x480", full_cam, slice(None)), ("640x480", crop_cam, slice(104, 744))]:
            imgs = {i: np.ascontiguousarray(img[:, cut]) for i, img in queries.items()}
            loc.localize(next(iter(imgs.values())), cam)  # warm-up
            wall, cpu, ok, err = [], [], 0, []
            steps: dict[str, list[float]] = {}
            for _ in range(args.repeats):
                for i, img in imgs.items():
                    c0, t0 = time.process_time(), time.perf_counter()
                    r = loc.localize(img, cam)
                    wall.append((time.perf_counter() - t0) * 1000)
                    cpu.append((time.process_time() - c0) * 1000)
                    for k, v in r.timings_ms.items():
                        steps.setdefault(k, []).append(v)
                    ok += r.ok
                    truth = interpolated_pose(rec, times, i, qtimes[i])
                    if r.position is not None and truth is not None:
                        err.append(float(np.linalg.norm(r.position - truth[:3, 3])))
            n = len(wall)
            key = f"{label}, {size}"
            report[key] = {
                "queries": n, "success": round(ok / n, 3), "position_error_median_cm": round(float(np.median(err)) * 100, 2),
                "wall_ms_p50": round(float(np.percentile(wall, 50)), 1), "wall_ms_p95": round(float(np.percentile(wall, 95)), 1),
                "cpu_ms_p50": round(float(np.percentile(cpu, 50)), 1), "cpu_ms_p95": round(float(np.percentile(cpu, 95)), 1),
                "steps_ms_p50": {k: round(float(np.percentile(v, 50)), 1) for k, v in steps.items()},
                "steps_ms_p95": {k: round(float(np.percentile(v, 95)), 1) for k, v in steps.items()},
                "load_average_1min": round(os.getloadavg()[0], 2),
            }
            print(key, json.dumps(report[key]), flush=True)


if __name__ == "__main__":
    main()
