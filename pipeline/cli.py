"""The `farmmap` command line (typer + rich).

Only this module turns the project's exceptions into exit codes: bad input
(InputError) exits 2 with one line naming the file and what is wrong.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from pipeline.errors import FarmmapError

app = typer.Typer(add_completion=False, no_args_is_help=True, help="farmmap: maps for farm robots from survey folders.")
config_app = typer.Typer(no_args_is_help=True, help="Inspect the resolved config.")
app.add_typer(config_app, name="config")
console = Console()
err_console = Console(stderr=True)

ConfigFiles = Annotated[Optional[list[Path]], typer.Option("--config", "-c", help="Config YAML files, applied in order.")]
Preset = Annotated[Optional[str], typer.Option("--preset", help="A named preset of configs/presets/.")]
Overrides = Annotated[Optional[list[str]], typer.Option("--set", help="Override one key: section.key=value.")]


def _progress() -> Progress:
    return Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=console, transient=False)


@config_app.command("show")
def config_show(config: ConfigFiles = None, preset: Preset = None, set_: Overrides = None,
                field: Annotated[Optional[str], typer.Option(help="Also show this field's config.")] = None) -> None:
    """Print the resolved config (defaults, preset, files, overrides) as JSON."""
    from pipeline.config import field_config_path, load_config

    cfg = load_config(config, preset, set_)
    out = cfg.as_dict()
    if field:
        from pipeline.field import FieldConfig

        out["field"] = FieldConfig.from_yaml(field_config_path(field)).model_dump(mode="json")
    console.print_json(json.dumps(out))


@app.command()
def validate(survey: Annotated[Path, typer.Argument(help="The survey folder <root>/<field>/<date>.")],
             config: ConfigFiles = None, preset: Preset = None) -> None:
    """Check a survey folder against SURVEY_FORMAT.md; print every problem, one line each. Writes nothing."""
    from pipeline.config import field_config_path, load_config

    from pipeline.survey import validate_survey

    cfg = load_config(config, preset)
    problems = validate_survey(survey, cfg.validate_)
    for problem in problems:
        print(str(problem))
    if problems:
        err_console.print(f"[red]{len(problems)} problem(s)[/red] in {survey}")
        raise typer.Exit(2)
    console.print(f"[green]ok[/green] {survey}")


@app.command()
def simulate(field: Annotated[str, typer.Option(help="Field config name (configs/fields/).")] = "demo",
             out: Annotated[Path, typer.Option(help="Surveys root to write into.")] = Path("data/surveys"),
             dates: Annotated[Optional[int], typer.Option(help="Simulate only the first N dates.")] = None,
             date: Annotated[Optional[list[str]], typer.Option(help="Simulate these dates (YYYY-MM-DD).")] = None,
             seed: Annotated[Optional[int], typer.Option(help="Random seed (default from config).")] = None,
             config: ConfigFiles = None, preset: Preset = None, set_: Overrides = None) -> None:
    """Simulate a synthetic strip-cropping season (camera, GNSS, lidar, odometry, ground truth)."""
    from pipeline.config import field_config_path, load_config

    from pipeline.field import FieldConfig
    from stages.simulate import simulate_survey

    cfg = load_config(config, preset, set_)
    sim = cfg.simulate
    if seed is not None:
        sim = sim.model_copy(update={"seed": seed})
    spec = FieldConfig.from_yaml(field_config_path(field))
    chosen = [dt.date.fromisoformat(d) for d in date] if date else list(sim.dates)[: dates or None]
    started = time.perf_counter()
    written = []
    with _progress() as progress:
        for day in chosen:
            task = progress.add_task(f"simulate {field} {day}", total=None)

            def report(stage: str, done: int, total: int, task=task, day=day) -> None:
                progress.update(task, description=f"simulate {field} {day}: {stage}", completed=done, total=total)

            written.append(simulate_survey(spec, sim, day, out, progress=report))
            progress.update(task, description=f"simulated {field} {day}")
    for path in written:
        console.print(f"  {path}")
    console.print(f"simulated {len(written)} survey(s) in {time.perf_counter() - started:.1f} s")


@app.command("map")
def map_(date: Annotated[str, typer.Option(help="Survey date YYYY-MM-DD.")],
         field: Annotated[str, typer.Option(help="Field name.")] = "demo",
         surveys: Annotated[Path, typer.Option(help="Surveys root.")] = Path("data/surveys"),
         store: Annotated[Path, typer.Option(help="Map store root.")] = Path("data/maps"),
         work: Annotated[Path, typer.Option(help="Stage results root.")] = Path("data/work"),
         field_config: Annotated[Optional[Path], typer.Option(help="Field config for a field without one in configs/fields/.")] = None,
         strict: Annotated[bool, typer.Option(help="Exit 3 when a blocking accuracy check fails.")] = False,
         lidar: Annotated[bool, typer.Option(help="Also build the lidar map (trajectory, G-PC, plants, evaluation), before publishing, so that the version holds it.")] = False,
         config: ConfigFiles = None, preset: Preset = None, set_: Overrides = None) -> None:
    """Build the map of one survey date through the Dagster DAG, in-process.

    Exit codes: 0 built (failed blocking checks are printed), 2 bad input or a failed stage,
    3 with --strict when a blocking accuracy check failed.
    """
    from pipeline.config import field_config_path, load_config

    import dagster as dg

    from workflows.partitions import partition_key
    from workflows.resources import FarmmapResource
    from workflows.assets import GRAPH_ASSETS, lidar_assets, survey_assets, survey_checks
    from workflows.run import ensure_dagster_home, materialize_survey

    dt.date.fromisoformat(date)
    started = time.perf_counter()
    load_config(config, preset, set_)  # fail fast on a bad config, before anything runs
    survey_path = surveys / field / date
    if not survey_path.exists():
        if field != "demo":
            raise typer.BadParameter(f"{survey_path}: no such survey folder", param_hint="--date")
        console.print(f"{survey_path} is missing: simulating it first")
        simulate(field=field, out=surveys, dates=None, date=[date], seed=None, config=config, preset=preset, set_=set_)
    os.environ.setdefault("DAGSTER_HOME", str(Path("data/dagster").resolve()))
    ensure_dagster_home(Path(os.environ["DAGSTER_HOME"]))
    resource = FarmmapResource(surveys_root=str(surveys), work_root=str(work), store_root=str(store),
                               config_files=[str(c) for c in config or []], preset=preset, overrides=list(set_ or []),
                               field_config=str(field_config) if field_config else None)
    key = partition_key(field, date)
    # map_version takes the lidar map that is already built (the refresh job is camera-only, so the lidar assets are
    # not its inputs and one run would not order them): with --lidar, a first run builds the lidar map (and the
    # camera map it fuses), then the second run, the same as without --lidar, checks and publishes it. The camera
    # stages the first run built are reused by key in the second.
    phases = [("lidar map", lidar_assets)] if lidar else []
    phases.append(("map", [a for a in survey_assets if a not in lidar_assets]))
    materialized: dict[str, dict[str, str]] = {}
    checks: dict[str, tuple[bool, dict[str, str]]] = {}
    run_ids: list[str] = []
    with dg.DagsterInstance.get() as instance, _progress() as progress:
        for label, assets in phases:
            selection = [a.key.to_user_string() for a in assets]
            keys = dg.AssetSelection.assets(*selection).upstream().resolve(survey_assets)
            ops = sum(len(list(a.node_def.iterate_node_defs())) - (a.node_def.name in GRAPH_ASSETS)
                      for a in survey_assets if a.key in keys)  # a graph asset's ops, each SfM tile one more
            total = ops + sum(k.asset_key in keys for c in survey_checks for k in c.check_keys)  # steps
            task = progress.add_task(f"{label} {key}", total=total)
            seen_steps: set[str] = set()

            def on_step(step: str, status: str, task=task, label=label, seen=seen_steps) -> None:
                seen.add(step)
                if len(seen) > progress.tasks[task].total:  # the tiles of a fanned-out SfM
                    progress.update(task, total=len(seen))
                progress.update(task, description=f"{label} {key}: {step} {status}", advance=1 if status == "done" else 0)

            outcome = materialize_survey(resource, key, instance, on_step=on_step, selection=selection)
            run_ids.append(outcome.run_id[:8])
            materialized.update(outcome.materialized)
            checks.update(outcome.checks)
            if outcome.error is not None:  # a failed lidar stage stops before publishing: --lidar asks for it
                err_console.print(f"[red]error[/red] {outcome.error}")
                raise typer.Exit(2)
    table = Table(title=f"built {key} in {time.perf_counter() - started:.1f} s (run {', '.join(run_ids)})")
    table.add_column("asset")
    table.add_column("what")
    for asset, meta in materialized.items():
        shown = {k: v for k, v in meta.items() if k not in ("path", "folder") and not k.startswith("fingerprint")}
        what = ", ".join(f"{k}={v}" for k, v in list(shown.items())[:8])
        table.add_row(asset, (meta["folder"] + "\n" if "folder" in meta else "") + what)
    console.print(table)
    for name, (passed, meta) in checks.items():
        mark = "[green]passed[/green]" if passed else "[red]FAILED[/red]"
        console.print(f"check {name}: {mark} {meta.get('failures', '')}")
    failed = [name for name, (passed, _) in checks.items() if not passed]
    if failed:  # the lidar check blocks nothing downstream (a version takes the lidar map with its figures)
        why = ("this map must not be published" if any(n != "lidar_accuracy" for n in failed)
               else "the lidar map misses its thresholds (the version holds it with these figures)")
        err_console.print(f"[red]blocking checks failed[/red] ({', '.join(failed)}): {why}")
        if strict:
            raise typer.Exit(3)


@app.command("surveys")
def list_surveys(root: Annotated[Path, typer.Option(help="Surveys root.")] = Path("data/surveys")) -> None:
    """List the survey folders under a surveys root and whether they are READY."""
    from pipeline.survey import discover_surveys

    for field, day, path, ready in discover_surveys(root):
        console.print(f"{field} {day} {'READY' if ready else 'incomplete'} {path}")


@app.command()
def route(start: Annotated[str, typer.Option("--from", help="A destination name or 'x,y' in field ENU.")],
          goal: Annotated[str, typer.Option("--to", help="A destination name or 'x,y' in field ENU.")],
          date: Annotated[str, typer.Option(help="Survey date whose mesh grid to route on.")],
          field: Annotated[str, typer.Option(help="Field name.")] = "demo",
          cell: Annotated[float, typer.Option(help="Cell size in metres.")] = 0.3,
          work: Annotated[Path, typer.Option(help="Stage results root.")] = Path("data/work"),
          picture: Annotated[Optional[Path], typer.Option(help="Where to draw the route (PNG).")] = None) -> None:
    """Shortest 8-connected route between two places on a date's mesh grid; prints the cells, draws the route.

    Until map versions are published from the DAG, the grid is the newest mesh grid built for the date.
    """
    from pipeline.errors import InputError
    from stages.grid import cell_of, shortest_route
    from stages.grid import io as grid_io
    from stages.grid.picture import write_png

    results = sorted((work / field / date).glob("grid-*/grid"), key=lambda p: p.stat().st_mtime)
    if not results:
        raise InputError(f"{work / field / date}: no mesh grid built for this date (run farmmap map --date {date})")
    folder = results[-1]
    path = folder / f"occupancy_{round(cell * 100)}cm.json"
    if not path.exists():
        raise InputError(f"{path}: no grid of {cell} m cells")
    grid = grid_io.read_grid_json(path)
    places = json.loads((folder.parent / "destinations.json").read_text()).get(grid.key, {})

    def cell_for(text: str) -> tuple[int, int]:
        if text in places:
            return places[text]["row"], places[text]["col"]
        try:
            x, y = (float(v) for v in text.split(","))
        except ValueError:
            raise InputError(f"--from/--to {text!r}: not a destination ({', '.join(sorted(places))}) nor x,y") from None
        return cell_of(grid, np.array([x, y]))

    import numpy as np

    result = shortest_route(grid, cell_for(start), cell_for(goal))
    out = {"ok": result.ok, "cell_size_m": grid.cell_size_m, "length_m": None if not result.ok else round(result.length_m, 3),
           "cells": [list(c) for c in result.cells], "grid": str(path)}
    if not result.ok:
        out["reason"] = result.reason
    if picture is not None and result.ok:
        write_png(grid, picture, route=result, destinations={n: (p["row"], p["col"]) for n, p in places.items()})
        out["picture"] = str(picture)
    console.print_json(json.dumps(out))
    if not result.ok:
        raise typer.Exit(1)


StoreRoot = Annotated[str, typer.Option("--store", help="Map store root (a folder or an fsspec URL).")]
FieldName = Annotated[str, typer.Option("--field", help="Field name.")]


def _guess(text: str) -> tuple[float, float, float]:
    from pipeline.errors import InputError

    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--guess {text!r}: expected x,y,yaw_deg (metres in field ENU, degrees CCW from east)") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise InputError(f"--guess {text!r}: not finite")
    return x, y, yaw


@app.command()
def localize(image: Annotated[Optional[Path], typer.Option("--image", help="Query image (PNG/JPEG).")] = None,
             cloud: Annotated[Optional[Path], typer.Option(
                 "--cloud", help="Local point cloud (.ply/.pcd/.las/.laz), in the platform's local/odometry frame.")] = None,
             guess: Annotated[Optional[str], typer.Option(
                 help="With --cloud: initial guess x,y,yaw_deg of the cloud's frame in the map; without it, global registration.")] = None,
             field: FieldName = "demo", store: StoreRoot = "data/maps",
             version: Annotated[str, typer.Option(help="Map version, or latest.")] = "latest") -> None:
    """Localise a query image (relocalisation index) or a local point cloud (against the G-PC) in a published map
    version; prints the localisation answer JSON, exit 1 when it fails."""
    from pipeline.errors import InputError
    from pipeline.localize import localize_cloud, localize_image

    if (image is None) == (cloud is None):
        raise InputError("farmmap localize: give exactly one of --image FILE or --cloud FILE")
    if guess is not None and cloud is None:
        raise InputError("farmmap localize: --guess goes with --cloud")
    if cloud is not None:
        answer = localize_cloud(store, field, cloud, version, _guess(guess) if guess is not None else None)
    else:
        assert image is not None
        answer = localize_image(store, field, image, version)
    print(json.dumps(answer))
    if not answer["ok"]:
        raise typer.Exit(1)


@app.command()
def versions(field: FieldName = "demo", store: StoreRoot = "data/maps") -> None:
    """List the published versions of a field, newest last, with their parents and dates."""
    from pipeline.store import MapStore

    ms = MapStore(store)
    latest = ms.latest(field)
    table = Table(title=f"{field} in {store}")
    for col in ("version", "parent", "dates", "created (UTC)", ""):
        table.add_column(col)
    for v in ms.versions(field):
        table.add_row(v.name, v.parent or "-", ", ".join(v.dates), v.created_utc, "LATEST" if v.name == latest else "")
    console.print(table)


@app.command()
def diff(version_a: Annotated[str, typer.Argument(help="Older version, e.g. v0001.")],
         version_b: Annotated[str, typer.Argument(help="Newer version, e.g. v0002.")],
         field: FieldName = "demo", store: StoreRoot = "data/maps") -> None:
    """What changed between two versions: files, plants added/removed/grown, grid cells."""
    from pipeline.store import diff_versions, load_map

    console.print_json(json.dumps(diff_versions(load_map(store, field, version_a), load_map(store, field, version_b))))


@app.command()
def rollback(to: Annotated[str, typer.Argument(help="The version LATEST should name.")],
             field: FieldName = "demo", store: StoreRoot = "data/maps") -> None:
    """Move LATEST to another complete version (nothing is deleted or rewritten)."""
    from pipeline.store import MapStore

    console.print(f"LATEST of {field} is now {MapStore(store).rollback(field, to)}")


def _quiet_libraries() -> None:
    """pycolmap logs every image at INFO through glog; the CLI shows progress bars instead."""
    os.environ.setdefault("GLOG_minloglevel", "1")
    import pycolmap

    pycolmap.logging.minloglevel = 1


def _run_app() -> tuple[int, str | None]:
    """Run the typer app; project errors become one line and an exit code: (code, that line)."""
    try:
        rc = app(standalone_mode=False)
        return (rc if isinstance(rc, int) else 0), None
    except FarmmapError as exc:
        err_console.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
        return exc.exit_code, str(exc)
    except typer.Exit as exc:
        return exc.exit_code, None
    except Exception as exc:  # click's usage errors
        import click

        if isinstance(exc, click.exceptions.ClickException):
            exc.show()
            return exc.exit_code, exc.format_message()
        if isinstance(exc, click.exceptions.Abort):
            return 130, "aborted"
        raise


def main() -> None:
    """Console entry point: every command is logged as JSON lines (pipeline.runlog) and ends with a summary line.

    The summary goes to stderr, so that commands printing JSON (localize, route, diff) stay parseable; a command
    that fails prints only its one-line error, as bad input must.
    """
    from pipeline.runlog import run_log, summary_line

    _quiet_libraries()
    args = sys.argv[1:]
    command = next((a for a in args if not a.startswith("-")), None)
    if command is None or command not in {c.name or c.callback.__name__ for c in app.registered_commands} | {"config"} \
            or any(a in ("--help", "-h") for a in args):
        sys.exit(_run_app()[0])  # help and unknown commands: nothing to log
    with run_log(command, args) as log:
        log.exit_code, log.error = _run_app()
    if log.exit_code == 0:  # a failure ends with its own one line (the log still records how it ended)
        err_console.print(summary_line(log.summary(), "ok"), markup=False, highlight=False, soft_wrap=True)
    sys.exit(log.exit_code)


if __name__ == "__main__":
    main()
