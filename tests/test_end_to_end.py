"""End to end on the demo season (slow): `farmmap map` from nothing, then the scheduled refresh adds two dates.

The season is built once per session (tests/support/demo_season.py); each test reads what it left.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from demo_season import FIRST, REFRESHED, DemoSeason
from pipeline import load_map
from pipeline.survey import validate_survey
from stages.report import figure_count

pytestmark = pytest.mark.slow


def test_map_demo_date_from_nothing(demo_season: DemoSeason):
    run = demo_season.first
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    survey = demo_season.surveys / "demo" / FIRST
    assert (survey / "READY").exists()
    assert validate_survey(survey) == []  # the simulator's output passes validation
    for asset in ("survey_validated", "survey_ingested", "keyframes", "camera_sfm", "mesh_grid", "camera_eval",
                  "lidar_trajectory", "gpc", "plants", "lidar_eval", "map_version"):
        assert asset in run.stdout
    assert "check camera_accuracy" in run.stdout
    reports = {p.parent.name.split("-")[0]: json.loads(p.read_text())
               for p in (demo_season.work / "demo" / FIRST).glob("*/report.json")}
    assert reports["ingest"]["referenced"] is True
    assert reports["ingest"]["gnss"]["fixes"] > 50
    assert reports["keyframes"]["keyframes"] >= 10
    assert reports["sfm"]["registered_fraction"] >= 0.9
    assert reports["grid"]["grids"]["0.3"]["accessible_cells"] > 0
    assert reports["camera_eval"]["cells"]["0.6"]["queries"] >= 1  # camera_eval: the stations of a 20 s survey
    # the checks passed, so the date was published as the season's first version
    assert "check camera_accuracy: passed" in run.stdout
    # a 20 s survey sees a quarter of the plants: the lidar check fails on them, and blocks nothing downstream
    assert re.search(r"check lidar_accuracy: FAILED plant_f1 0\.\d+ < 0\.995", " ".join(run.stdout.split()))
    assert "the lidar map misses its thresholds" in " ".join(run.stderr.split())
    first = load_map(demo_season.store, "demo", "v0001")
    assert first.dates == [FIRST] and first.parent is None
    # --lidar builds the lidar map before publishing, so the version holds it (the refreshed dates' do not)
    assert {"gpc.ply", "gpc.laz", "plants.csv", "plants.geojson"} <= set(first.files)
    assert "lidar" in first.read_json("metrics.json")["dates"][FIRST]
    # the date's L-PC queries judged in the version's G-PC too (merge.lpc): the same queries as its lidar_eval's
    lpc = first.read_json("metrics.json")["merge"]["lpc"][FIRST]
    assert lpc["gpc_date"] == FIRST and lpc["n_queries"] == reports["lidar_eval"]["lpc"]["n_queries"] >= 1
    assert [q["file"] for q in lpc["queries"]] == [q["file"] for q in reports["lidar_eval"]["lpc"]["queries"]]
    assert figure_count(first.read_text("report.html")) >= 2  # the grid with routes, the localisation errors
    for node in ("node-west", "node-east"):  # the demo field's edge nodes, each with its extract
        assert f"tiles/{node}/edge_node.json" in first.files
    # a 20 s survey drives only the west part of the field: the west node's extract has its grid and keyframes
    assert "tiles/node-west/grid/occupancy_30cm.json" in first.files and "tiles/node-west/keyframes.csv" in first.files


def test_a_robot_localises_a_query_image(demo_season: DemoSeason):
    image = demo_season.surveys / "demo" / FIRST / "queries" / "images" / "S02.png"
    loc = subprocess.run([sys.executable, "-m", "pipeline.cli", "localize", "--store", str(demo_season.store),
                          "--version", "v0001", "--image", str(image)],
                         capture_output=True, text=True, env=demo_season.env, timeout=300)
    assert loc.returncode == 0, loc.stdout + loc.stderr[-2000:]
    answer = json.loads(loc.stdout)
    assert answer["ok"] and answer["map_version"] == "v0001" and set(answer["cell"]) == {"0.3", "0.6"}
    assert 0 <= answer["direction"] <= 7
    assert answer["frame"] == "base_link"  # the version keeps the rig: the answer is the robot, not the camera


def test_refresh_adds_each_ready_date_and_merges_the_season(demo_season: DemoSeason):
    assert demo_season.first.returncode == 0
    # each new READY survey is requested once, when it appears
    assert demo_season.sensor_requests == [[f"demo/{d}"] for d in REFRESHED]
    assert demo_season.refresh_ok == {d: True for d in REFRESHED}, demo_season.refresh_errors
    latest = load_map(demo_season.store, "demo")
    lineage = [latest.name]
    version = latest
    while version.parent is not None:
        version = load_map(demo_season.store, "demo", version.parent)
        lineage.append(version.name)
    assert lineage == ["v0003", "v0002", "v0001"]
    assert latest.dates == [FIRST, *REFRESHED]
    assert load_map(demo_season.store, "demo", "v0002").dates == [FIRST, REFRESHED[0]]
    merge = latest.read_json("metrics.json")["merge"]
    assert merge["parent"] == "v0002"
    assert merge["visual"]["ok"] and merge["visual"]["inliers"] >= 6  # the new date relocalised in v0002's map
    # one alignment fits every date (each date alone carries its own ~2 m GNSS bias)
    assert set(merge["trajectory_rmse_cm"]) == set(latest.dates)
    assert max(merge["trajectory_rmse_cm"].values()) < 5.0  # issue 5's target per date (1.0 / 0.6 / 0.5 cm measured)
    # every date's queries relocalised in the merged version, judged where the merge put that date
    assert set(merge["localisation"]) == set(latest.dates)
    for date, loc in merge["localisation"].items():
        assert loc["cells"]["0.3"]["localised"] == loc["cells"]["0.3"]["queries"] >= 1, date
        assert loc["position_error_cm"]["max"] < 5.0, (date, loc["position_error_cm"])
    # each earlier date keeps its relocalisation index, moved into the season frame
    assert all(f"dates/{d}/reloc/reloc_index.npz" in latest.files for d in latest.dates[:-1])
    assert f"dates/{latest.dates[-1]}/reloc/reloc_index.npz" not in latest.files  # the newest is reloc/
    assert {"season.json", "posegraph.g2o"} <= set(latest.files)
    # the refreshed dates have no lidar map: the first date's G-PC is carried forward, so clouds still localise
    first = load_map(demo_season.store, "demo", "v0001")
    assert all(latest.files[f]["sha256"] == first.files[f]["sha256"] for f in ("gpc.ply", "gpc.laz"))
    assert merge["lpc"] == first.read_json("metrics.json")["merge"]["lpc"]  # and so its L-PC figures
    assert all(f"dates/{d}/grid/occupancy_30cm.json" in latest.files for d in latest.dates)
    dates_in_keyframes = {line.split(",")[2] for line in latest.read_text("keyframes.csv").splitlines()[1:]}
    assert dates_in_keyframes == set(latest.dates)


def test_rerunning_a_date_recomputes_and_publishes_nothing(demo_season: DemoSeason):
    assert demo_season.first.returncode == 0
    before = sorted(p.name for p in (demo_season.store / "demo" / "versions").iterdir())
    args = [a for a in demo_season.map_args if a != "--lidar"]
    args[args.index("--date") + 1] = REFRESHED[-1]  # the newest date, built by the refresh
    again = subprocess.run(args, capture_output=True, text=True, env=demo_season.env, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert sorted(p.name for p in (demo_season.store / "demo" / "versions").iterdir()) == before
    # and a date older than the season's newest is refused, not merged out of order
    args[args.index("--date") + 1] = REFRESHED[0]
    older = subprocess.run(args, capture_output=True, text=True, env=demo_season.env, timeout=600)
    assert older.returncode != 0 and "older than the map's dates" in (older.stdout + older.stderr)
