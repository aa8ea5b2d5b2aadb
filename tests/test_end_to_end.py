"""End to end: `farmmap map` on the demo field simulates a missing date, then builds it (slow)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import load_map
from pipeline.survey import validate_survey
from stages.report import figure_count


@pytest.mark.slow
def test_map_demo_date_from_nothing(tmp_path: Path):
    env = {**os.environ, "DAGSTER_HOME": str(tmp_path / "dagster")}
    args = [sys.executable, "-m", "pipeline.cli", "map", "--date", "2018-05-15", "--field", "demo",
            "--surveys", str(tmp_path / "surveys"), "--work", str(tmp_path / "work"),
            "--store", str(tmp_path / "maps"), "--preset", "quick", "--lidar"]
    run = subprocess.run(args, capture_output=True, text=True, env=env, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    survey = tmp_path / "surveys" / "demo" / "2018-05-15"
    assert (survey / "READY").exists()
    assert validate_survey(survey) == []  # the simulator's output passes validation
    for asset in ("survey_validated", "survey_ingested", "keyframes", "camera_sfm", "mesh_grid", "camera_eval",
                  "lidar_trajectory", "gpc", "plants", "lidar_eval", "map_version"):
        assert asset in run.stdout
    assert "check camera_accuracy" in run.stdout
    reports = {p.parent.name.split("-")[0]: json.loads(p.read_text())
               for p in (tmp_path / "work" / "demo" / "2018-05-15").glob("*/report.json")}
    assert reports["ingest"]["referenced"] is True
    assert reports["ingest"]["gnss"]["fixes"] > 50
    assert reports["keyframes"]["keyframes"] >= 10
    assert reports["sfm"]["registered_fraction"] >= 0.9
    assert reports["grid"]["grids"]["0.3"]["accessible_cells"] > 0
    assert reports["camera_eval"]["cells"]["0.6"]["queries"] >= 1  # camera_eval: the stations of a 20 s survey
    # the checks passed, so the date was published, and a robot can localise a query image in it
    assert "check camera_accuracy: passed" in run.stdout
    loc = subprocess.run([sys.executable, "-m", "pipeline.cli", "localize", "--store", str(tmp_path / "maps"),
                          "--image", str(survey / "queries" / "images" / "S02.png")],
                         capture_output=True, text=True, env=env, timeout=300)
    assert loc.returncode == 0, loc.stdout + loc.stderr[-2000:]
    answer = json.loads(loc.stdout)
    assert answer["ok"] and answer["map_version"] == "v0001" and set(answer["cell"]) == {"0.3", "0.6"}
    assert 0 <= answer["direction"] <= 7
    assert answer["frame"] == "base_link"  # the version keeps the rig: the answer is the robot, not the camera
    version = load_map(tmp_path / "maps", "demo")
    assert figure_count(version.read_text("report.html")) >= 2  # the grid with routes, the localisation errors
    for node in ("node-west", "node-east"):  # the demo field's edge nodes, each with its extract
        assert f"tiles/{node}/edge_node.json" in version.files
    # a 20 s survey drives only the west part of the field: the west node's extract has its grid and keyframes
    assert "tiles/node-west/grid/occupancy_30cm.json" in version.files and "tiles/node-west/keyframes.csv" in version.files
    # a rerun with nothing changed recomputes nothing and publishes no duplicate version
    again = subprocess.run(args, capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    versions = subprocess.run([sys.executable, "-m", "pipeline.cli", "versions", "--store", str(tmp_path / "maps"),
                               "--field", "demo"], capture_output=True, text=True, env=env, timeout=120)
    assert versions.returncode == 0 and "v0001" in versions.stdout and "v0002" not in versions.stdout
    # the next date is merged into the season: one version with both dates, tied by relocalising its keyframes
    second = [*args[:args.index("--date") + 1], "2018-06-02", *args[args.index("--date") + 2:-1]]  # no --lidar
    run2 = subprocess.run(second, capture_output=True, text=True, env=env, timeout=900)
    assert run2.returncode == 0, run2.stdout[-3000:] + run2.stderr[-3000:]
    merged = load_map(tmp_path / "maps", "demo")
    assert merged.name == "v0002" and merged.parent == "v0001" and merged.dates == ["2018-05-15", "2018-06-02"]
    merge = merged.read_json("metrics.json")["merge"]
    assert merge["visual"]["ok"] and merge["visual"]["inliers"] >= 6
    # one alignment fits both dates (each date alone carries its own ~2 m GNSS bias)
    assert max(merge["trajectory_rmse_cm"].values()) < 15.0
    assert {"season.json", "posegraph.g2o", "dates/2018-05-15/grid/occupancy_30cm.json",
            "dates/2018-06-02/grid/occupancy_30cm.json"} <= set(merged.files)
