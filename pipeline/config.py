"""The root config: one pydantic model per stage, composed into `FarmmapConfig`.

Loading follows kiss-icp's `config/parser.py` without its sys.exit (CONVENTIONS.md
§4, §6, §11): the packaged defaults (`configs/default.yaml`), then a named preset
(`configs/presets/<name>.yaml`), then the user's files, then `key=value`
overrides. Every leaf remembers the file that set it, so an unknown key or a
wrong type is reported as one line naming the key and that file. The resolved
config is written beside every output (`write_resolved`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from pipeline.errors import ConfigError
from pipeline.survey.config import ValidateConfig
from stages.evaluate.config import EvaluateConfig
from stages.gpc.config import GpcConfig
from stages.grid.config import GridConfig
from stages.lpc.config import LpcConfig
from stages.plants.config import PlantsConfig
from stages.reloc.config import RelocConfig
from stages.season.config import SeasonConfig
from stages.ingest.config import IngestConfig
from stages.keyframes.config import KeyframesConfig
from stages.sfm.config import SfmConfig
from stages.simulate.config import SimulateConfig
from stages.trajectory.config import TrajectoryConfig

PROJECT_ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = PROJECT_ROOT / "configs"
DEFAULT_FILE = CONFIG_DIR / "default.yaml"
PRESET_DIR = CONFIG_DIR / "presets"
FIELD_DIR = CONFIG_DIR / "fields"


class FarmmapConfig(BaseModel):
    """Every stage's settings. Each section is the stage's own model."""

    model_config = ConfigDict(extra="forbid")

    validate_: ValidateConfig = Field(
        default_factory=ValidateConfig, alias="validate", description="Survey validation thresholds (pipeline.survey)."
    )
    simulate: SimulateConfig = Field(
        default_factory=SimulateConfig, description="The synthetic season (stages.simulate)."
    )
    ingest: IngestConfig = Field(default_factory=IngestConfig, description="Survey ingest (stages.ingest).")
    keyframes: KeyframesConfig = Field(
        default_factory=KeyframesConfig, description="Keyframe selection from the survey video (stages.keyframes)."
    )
    sfm: SfmConfig = Field(
        default_factory=SfmConfig, description="Structure from motion with pycolmap and georegistration (stages.sfm)."
    )
    reloc: RelocConfig = Field(
        default_factory=RelocConfig, description="Visual relocalisation of a query image in the camera map (stages.reloc)."
    )
    grid: GridConfig = Field(
        default_factory=GridConfig, description="The mn-scaled mesh occupancy grid, directions and routes (stages.grid)."
    )
    trajectory: TrajectoryConfig = Field(
        default_factory=TrajectoryConfig,
        description="Lidar trajectory: kiss-icp odometry, pushbroom assembly, gtsam fusion (stages.trajectory).",
    )
    gpc: GpcConfig = Field(
        default_factory=GpcConfig, description="The general point cloud G-PC: downsampling, outliers, ground, normals (stages.gpc)."
    )
    plants: PlantsConfig = Field(
        default_factory=PlantsConfig, description="Plant detection and geometry from the G-PC (stages.plants)."
    )
    lpc: LpcConfig = Field(default_factory=LpcConfig, description="Localisation of a local cloud L-PC in the G-PC (stages.lpc).")

    season: SeasonConfig = Field(
        default_factory=SeasonConfig, description="The seasonal merge of each published date into the season (stages.season)."
    )
    evaluate: EvaluateConfig = Field(
        default_factory=EvaluateConfig, description="Thresholds of the blocking accuracy checks (stages.evaluate)."
    )

    def section(self, name: str) -> BaseModel:
        """The config model of one stage, by its section name."""
        return getattr(self, "validate_" if name == "validate" else name)

    def as_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json", by_alias=True)

    def sha256(self) -> str:
        """Hash of the resolved config, as manifests and stage keys record it."""
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:  # a folder, no permission, not UTF-8
        raise ConfigError(f"{path}: cannot read the config file ({exc})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}{where}: not valid YAML ({_yaml_reason(exc)})") from None
    except (ValueError, RecursionError) as exc:  # PyYAML builds 2024-13-45 as a date and fails; too deep
        raise ConfigError(f"{path}: not valid YAML ({type(exc).__name__}: {exc})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of section names, got {type(data).__name__}")
    return data


def _yaml_reason(exc: yaml.YAMLError) -> str:
    return getattr(exc, "problem", None) or (str(exc).splitlines() or [type(exc).__name__])[0]


def _merge(base: dict[str, Any], new: dict[str, Any], origin: dict[tuple[str, ...], str], source: str,
           prefix: tuple[str, ...] = ()) -> None:
    """Deep-merge `new` into `base`, recording which source set each leaf."""
    for key, value in new.items():
        path = (*prefix, str(key))
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value, origin, source, path)
        else:
            base[key] = value
            origin[path] = source
            if isinstance(value, dict):
                for sub in _leaves(value, path):
                    origin[sub] = source


def _leaves(d: dict[str, Any], prefix: tuple[str, ...]) -> list[tuple[str, ...]]:
    out: list[tuple[str, ...]] = []
    for k, v in d.items():
        p = (*prefix, str(k))
        out.extend(_leaves(v, p) if isinstance(v, dict) else [p])
    return out


def _parse_override(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected section.key=value")
    key, raw = item.split("=", 1)
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {item}: the value is not valid YAML ({_yaml_reason(exc)})") from None
    except (ValueError, RecursionError) as exc:  # e.g. 2024-13-45, which YAML reads as a date
        raise ConfigError(f"--set {item}: the value is not valid YAML ({type(exc).__name__}: {exc})") from None
    return key.strip().split("."), value


def load_config(files: list[Path] | None = None, preset: str | None = None,
                overrides: list[str] | None = None) -> FarmmapConfig:
    """Load and validate the config: defaults, preset, files, then `key=value` overrides."""
    merged: dict[str, Any] = {}
    origin: dict[tuple[str, ...], str] = {}
    sources: list[tuple[str, dict[str, Any]]] = [(str(DEFAULT_FILE), _read_yaml(DEFAULT_FILE))]
    if preset:
        preset_file = PRESET_DIR / f"{preset}.yaml"
        try:
            found = preset_file.is_file()
        except (OSError, ValueError):  # a name too long for the file system, or with a NUL
            found = False
        if not found:
            known = ", ".join(sorted(p.stem for p in PRESET_DIR.glob("*.yaml")))
            raise ConfigError(f"--preset {preset}: no such preset in {PRESET_DIR} (known: {known})")
        sources.append((str(preset_file), _read_yaml(preset_file)))
    for f in files or []:
        sources.append((str(f), _read_yaml(Path(f))))
    for item in overrides or []:
        keys, value = _parse_override(item)
        nested: dict[str, Any] = {}
        cur = nested
        for k in keys[:-1]:
            cur = cur.setdefault(k, {})
        cur[keys[-1]] = value
        sources.append((f"--set {item}", nested))
    for source, data in sources:
        _merge(merged, data, origin, source)
    try:
        return FarmmapConfig.model_validate(merged)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(str(p) for p in err["loc"])
        source = _source_of(loc, origin)
        what = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
        raise ConfigError(f"{source}: key {'.'.join(loc)}: {what}{more}") from None


def _source_of(loc: tuple[str, ...], origin: dict[tuple[str, ...], str]) -> str:
    for n in range(len(loc), 0, -1):
        if loc[:n] in origin:
            return origin[loc[:n]]
    return str(DEFAULT_FILE)


def write_resolved(config: FarmmapConfig, folder: Path, sections: list[str] | None = None) -> Path:
    """Write the resolved config (or some sections of it) as config.json in `folder`."""
    data = config.as_dict()
    if sections is not None:
        data = {s: data[s] for s in sections}
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "config.json"
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    return path


def field_config_path(field: str) -> Path:
    """configs/fields/<field>.yaml of the project."""
    return FIELD_DIR / f"{field}.yaml"
