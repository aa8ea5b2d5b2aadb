"""The notebooks (notebooks/*.py, jupytext percent scripts) run headless on the published demo season (slow).

The season is the session's demo_season (tests/support/demo_season.py, shared with the end-to-end tests): v0001
is the first date with the lidar map (G-PC, plants, lidar metrics), the later versions merge the refreshed dates
into it. Each notebook is converted with jupytext and executed by nbclient in a python3 kernel (jupyter_client
starts the kernelspec's "python" as sys.executable, so the kernel runs this interpreter: the repo's venv), on v0001
and on the latest version, with its inputs in the FARMMAP_* environment variables the kernel inherits. The figures
must exist and be real images.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from demo_season import DemoSeason

from pipeline import load_map

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
FIGURES = {
    "accuracy": ["table_iv", "seed001_plants_lpc", "error_maps", "error_cdf"],
    "season": ["grid_changes", "merge"],
    "map_viewer": ["map_oblique", "map_top"],
}
PLANT_FIGURES = ["growth_per_plant", "growth_per_row", "plants_appeared_lost"]  # season.py, when the version has plants


@pytest.fixture(scope="module")
def season(demo_season: DemoSeason) -> Path:
    """The map store of the session's demo season (tests/support/demo_season.py): v0001 with the lidar map, then
    the refreshed dates merged into it."""
    assert demo_season.first.returncode == 0, demo_season.first.stdout[-3000:] + demo_season.first.stderr[-3000:]
    latest = load_map(demo_season.store, "demo")
    assert latest.name != "v0001" and latest.parent is not None, "the season has one version: nothing to compare"
    return demo_season.store


def _execute(name: str, store: Path, version: str, figures: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run notebooks/<name>.py headless; returns its printed output."""
    import jupytext
    from nbclient import NotebookClient

    for key, value in (("FARMMAP_STORE", str(store)), ("FARMMAP_FIELD", "demo"), ("FARMMAP_VERSION", version),
                       ("FARMMAP_FIGURES", str(figures)), ("MPLBACKEND", "Agg")):
        monkeypatch.setenv(key, value)  # the kernel inherits this process's environment
    nb = jupytext.read(NOTEBOOKS / f"{name}.py")
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(REPO)}}).execute()
    return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                   if o.get("output_type") == "stream")


def _assert_images(folder: Path, names: list[str]) -> None:
    from PIL import Image

    for stem in names:
        path = folder / f"{stem}.png"
        assert path.is_file(), f"{path} missing; {sorted(p.name for p in folder.glob('*'))}"
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            assert im.format == "PNG" and im.size[0] > 100 and im.size[1] > 100, (path, im.size)
            lo, hi = im.convert("L").getextrema()
            assert hi - lo > 50, f"{path}: a blank image"


@pytest.mark.slow
@pytest.mark.parametrize("version", ["v0001", "latest"])
@pytest.mark.parametrize("name", sorted(FIGURES))
def test_notebook_runs_and_saves_its_figures(season: Path, name: str, version: str, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch):
    out = _execute(name, season, version, tmp_path, monkeypatch)
    loaded = load_map(season, "demo", version)
    expected = list(FIGURES[name])
    if name == "season":
        if loaded.has("plants.csv"):
            expected += PLANT_FIGURES
        else:
            assert "has no plants" in out
    _assert_images(tmp_path / name, expected)
    if name == "map_viewer":
        # a version with a G-PC draws the cloud, one without (camera only) the grid cells
        assert ("points" in out.split("G-PC:")[1].splitlines()[0]) == loaded.has("gpc.ply")
    if name == "accuracy":
        assert "84.7 %" in out and "absent" in out  # the paper's row, and figures the version lacks shown as absent
