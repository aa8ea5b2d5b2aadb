"""The lidar steps end to end on a short simulated demo survey (2018-06-02, 15 s, ~3.7 m of driving).

Bounds are measured on this survey (2 shared cores) with margin; the numbers are in the assertions' comments:
- the georeferenced trajectory error is GNSS-limited: 15 s of fixes with h_acc 1.53 m per axis and a common error
  (209 cm horizontal RMSE on this date, 44 cm on 2025-06-01), so it is bounded by 3 sigma of the receiver; the
  error left after a heading + translation fit of the fused trajectory to the true one (the map's own shape)
  measured 9.9 cm (6.1 cm on 2025-06-01) and is bounded at 15 cm;
- plants are scored in the map frame (truth moved by that fit, as camera_eval does): F1 0.47, centre 3.3 cm,
  radius 5.3 cm, height 1.9 cm since the plants stage models the soil band (before: F1 0.18, height 14.1 cm). With
  the true trajectory the full date's G-PC gives F1 1.0, so the fused trajectory (degenerate kiss-icp frames on flat
  ground, no camera map in this test) is what limits the plants here;
- L-PC: the two query sweeps are localised (errors in report.json) but neither passes the stage's verification on
  this small G-PC, so lpc_* is absent from metrics.json (MAP_FORMAT.md: missing figures are absent).
"""

from __future__ import annotations

import datetime as dt
import json
import time
from pathlib import Path

import numpy as np
import pytest

import pipeline.config as pc
from pipeline.errors import InputError
from pipeline.field import FieldConfig
from pipeline.steps import SurveyRef
from pipeline.steps.common import read_csv
from pipeline.steps.lidar import gpc_step, lidar_eval_step, plants_step, trajectory_step
from pipeline.steps.survey import ingest_step, validate_step

DATE = dt.date(2018, 6, 2)


@pytest.mark.slow
def test_lidar_steps_on_a_short_demo_survey(tmp_path: Path) -> None:
    from stages.simulate import simulate_survey

    cfg = pc.load_config(preset="quick")
    pushbroom = cfg.trajectory.pushbroom.model_copy(update={"max_range_m": 12.0})  # a smaller G-PC: SMRF is the cost
    cfg = cfg.model_copy(update={"simulate": cfg.simulate.model_copy(update={"duration_s": 15}),
                                 "trajectory": cfg.trajectory.model_copy(update={"pushbroom": pushbroom})})
    field = FieldConfig.from_yaml(pc.field_config_path("demo"))
    simulate_survey(field, cfg.simulate, DATE, tmp_path / "surveys")
    ref = SurveyRef("demo", DATE.isoformat(), tmp_path / "surveys", tmp_path / "work")
    ingest = ingest_step(ref, cfg, validate_step(ref, cfg)["fingerprint"])

    seconds: dict[str, float] = {}

    def timed(name, fn, *args):
        t0 = time.perf_counter()
        out = fn(ref, cfg, ingest, *args)
        seconds[name] = round(time.perf_counter() - t0, 1)
        return out

    traj = timed("trajectory", trajectory_step)
    gpc = timed("gpc", gpc_step, traj)
    plants = timed("plants", plants_step, gpc)
    ev = timed("lidar_eval", lidar_eval_step, traj, plants, gpc)
    print(f"\nstep seconds: {seconds}")
    assert traj and gpc and plants and ev
    for result, files in [(traj, ["trajectory.csv", "posegraph.g2o"]), (gpc, ["gpc.ply", "gpc.laz", "gpc.png", "ground.npz"]),
                          (plants, ["plants.csv", "plants.geojson"]), (ev, ["metrics.json"])]:
        for name in [*files, "report.json", "config.json"]:
            assert (result.path / name).stat().st_size > 0, f"{result.ref}: {name}"

    tr = traj.report()
    assert tr["source"] == "kiss_icp+wheel" and tr["lidar"]["n_sweeps"] >= 140  # 10 Hz spinning lidar over 15 s
    assert set(tr["sweeps"]) >= {"cloud:lidar_top", "scan:lidar_centre"}
    assert tr["fusion"]["n_gnss"] > 30 and tr["g2o"]["vertices"] == tr["n_keys"]

    report = ev.report()
    t = report["trajectory"]
    print(f"trajectory: {json.dumps(t)}")
    assert t["rmse_aligned_cm"] < 15.0  # measured 5.4 cm (9.9 cm before, 6.1 cm on another date)
    # georeferencing: the fixes' common error over 15 s, within 3 sigma of the receiver's h_acc (1.53 m per axis)
    h_acc = float(np.median([float(r["h_acc_m"]) for r in read_csv(ingest.path / "gnss_enu.csv")]))
    assert t["rmse_horizontal_cm"] < 300 * np.sqrt(2) * h_acc  # measured 209 cm (44 cm on another date)
    metrics = json.loads((ev.path / "metrics.json").read_text())
    print(f"metrics: {json.dumps(metrics)}; L-PC: {json.dumps(report.get('lpc'))}")
    # 15 s see part of the first lane's rows only (recall is against all 82 plants): measured ~200 before the soil
    # model (precision 0.13), 19 with the ground refinement and the G-PC's turn/standstill rules (precision 1.0)
    assert plants.report()["n_plants"] >= 15
    for k in ("plant_precision", "plant_recall", "plant_f1", "centre_error_median_cm", "radius_error_median_cm",
              "height_error_median_cm"):
        assert k in metrics, k
    # measured 0.31 and 0.8 (16 of 20) with the structure refinement's tangential pairs, 0.38 and 1.0 with nearest
    # pairs: on one 15 s straight pass without a camera map the refinement has little to stand on, and its coarse
    # rounds move the pass by 0.3 deg and 3 cm (docs/design.md, "The structure refinement's pairs")
    assert metrics["plant_f1"] > 0.3 and metrics["plant_precision"] >= 0.75
    assert metrics["centre_error_median_cm"] < 10.0  # bounded by the 10 cm match radius; measured 5.9
    assert report["lpc"]["n_queries"] >= 1

    t0 = time.perf_counter()  # cached: the same folders, without recomputing
    assert trajectory_step(ref, cfg, ingest) == traj
    assert gpc_step(ref, cfg, ingest, traj) == gpc
    assert plants_step(ref, cfg, ingest, gpc) == plants
    assert lidar_eval_step(ref, cfg, ingest, traj, plants, gpc) == ev
    assert time.perf_counter() - t0 < 5.0

    # the G-PC of one lidar kind alone (gpc.sensors): its own folder, only that sensor's points
    only = cfg.model_copy(update={"gpc": cfg.gpc.model_copy(update={"sensors": ["lidar_top"]})})
    top = gpc_step(ref, only, ingest, traj)
    assert top is not None and top != gpc
    per_sensor = top.report()["assembly"]["points_per_sensor"]
    assert set(per_sensor) == {"lidar_top"}
    assert per_sensor["lidar_top"] == gpc.report()["assembly"]["points_per_sensor"]["lidar_top"]
    wrong = cfg.model_copy(update={"gpc": cfg.gpc.model_copy(update={"sensors": ["lidar_top", "lidar_rear"]})})
    with pytest.raises(InputError, match=r"rig\.yaml: gpc\.sensors names lidar_rear"):
        gpc_step(ref, wrong, ingest, traj)
