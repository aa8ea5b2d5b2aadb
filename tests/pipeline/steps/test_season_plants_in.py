"""The merge takes a date's plant centres in 3-D (pipeline.steps.season._plant_centres): x, y from plants.csv and
the ground height z_ground from plants.geojson. At z = 0 a date's correction, which tilts by up to 0.6 deg because
the date's own frame sits metres above or below the field, moved the centres sideways by height x tilt."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.artefacts import StageResult
from pipeline.steps.common import read_csv, write_csv
from pipeline.steps.season import _plant_centres


def _plants(folder: Path, z: list[float | None], ids: list[str] | None = None) -> tuple[StageResult, list[dict[str, str]]]:
    folder.mkdir(parents=True)
    names = ids or [f"p{i + 1:04d}" for i in range(len(z))]
    write_csv(folder / "plants.csv", ["plant_id", "x", "y", "radius_m", "height_m"],
              [(n, f"{i:.1f}", "2.0", "0.05", "0.04") for i, n in enumerate(names)])
    features = [{"type": "Feature", "properties": {"plant_id": f"p{i + 1:04d}", "z_ground": v}} for i, v in enumerate(z)]
    (folder / "plants.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return StageResult("plants", "k", folder), read_csv(folder / "plants.csv")


def test_centres_carry_the_ground_height(tmp_path: Path) -> None:
    plants, rows = _plants(tmp_path / "a", [-1.7, -1.69, -1.71])
    c = _plant_centres(plants, rows)
    np.testing.assert_allclose(c, [[0.0, 2.0, -1.7], [1.0, 2.0, -1.69], [2.0, 2.0, -1.71]])
    # the reason: a correction tilted 0.6 deg moves a centre 1.8 cm sideways per 1.7 m of height
    a = np.radians(0.6)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    assert abs((R @ c[0])[0] - (R @ [0.0, 2.0, 0.0])[0]) > 0.017


def test_without_matching_heights_the_centres_stay_2d(tmp_path: Path) -> None:
    plants, rows = _plants(tmp_path / "none", [-1.7, None])
    assert _plant_centres(plants, rows).shape == (2, 2)
    plants, rows = _plants(tmp_path / "other", [-1.7, -1.7], ids=["p0002", "p0001"])  # not the csv's plants
    assert _plant_centres(plants, rows).shape == (2, 2)
    plants, rows = _plants(tmp_path / "nofile", [-1.7])
    (tmp_path / "nofile" / "plants.geojson").unlink()
    assert _plant_centres(plants, rows).shape == (1, 2)
