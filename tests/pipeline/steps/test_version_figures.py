"""The season's figures of a date in a published version, as the map_version asset shows them in Dagster."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.steps.publish import version_figures
from pipeline.store import StoreError


def _version(root: Path, merge: dict) -> None:
    folder = root / "demo" / "versions" / "v0002"
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps({"dates": {}, "merge": merge}))


def test_the_dates_figures_are_read_from_its_version(tmp_path: Path) -> None:
    _version(tmp_path, {
        "trajectory_rmse_cm": {"2018-05-04": 1.27, "2018-06-02": 1.23},
        "plant_centre_consistency_rms_cm": 0.91,
        "localisation": {"2018-06-02": {"cells": {"0.3": {"success_rate": 0.955, "rmse_cm": 6.4, "queries": 22},
                                                  "0.6": {"success_rate": 1.0, "rmse_cm": 0.0}},
                                        "position_error_cm": {"median": 0.2, "max": 0.47}}},
        "lpc": {"2018-06-02": {"success_rate": 1.0, "lpc_error_median_mm": 2.6, "lpc_error_max_mm": 6.9,
                               "queries": []}}})
    assert version_figures(str(tmp_path), "demo", "v0002", "2018-06-02") == {
        "trajectory_rmse_cm": 1.23, "plant_centre_consistency_rms_cm": 0.91,
        "localisation.0.3.success_rate": 0.955, "localisation.0.3.rmse_cm": 6.4,
        "localisation.0.6.success_rate": 1.0, "localisation.0.6.rmse_cm": 0.0,
        "localisation.position_error_median_cm": 0.2, "localisation.position_error_max_cm": 0.47,
        "lpc.success_rate": 1.0, "lpc.lpc_error_median_mm": 2.6, "lpc.lpc_error_max_mm": 6.9}
    # a date the merge did not judge (the season's first, with no other date to merge with): only what there is
    assert version_figures(str(tmp_path), "demo", "v0002", "2018-05-04") == {
        "trajectory_rmse_cm": 1.27, "plant_centre_consistency_rms_cm": 0.91}
    with pytest.raises(StoreError, match="bad version name"):
        version_figures(str(tmp_path), "demo", "../v0002", "2018-06-02")
