"""The field config (`configs/fields/<field>.yaml`, SURVEY_FORMAT.md "Field config").

A field fixes the ENU origin that every survey of every date is expressed in, the
cell sizes of the mesh grid, the named destinations and the edge-node regions
(seed 000 §III.A). A survey of a field without a config takes `--field-config
FILE`, or else the defaults of `FieldConfig.default_for`: origin at the first
GNSS fix, or an unreferenced local frame when there is no GNSS (flagged).
Like pipeline.types, this module is pure and stages may import it.
"""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pipeline.errors import ConfigError


class Origin(BaseModel):
    model_config = ConfigDict(extra="forbid")
    lat: float = Field(ge=-90, le=90, description="Latitude of the ENU origin, WGS84 degrees.")
    lon: float = Field(ge=-180, le=180, description="Longitude of the ENU origin, WGS84 degrees.")
    alt: float = Field(0.0, description="Ellipsoidal height of the ENU origin, metres.")


class Destination(BaseModel):
    """A named place: WGS84 (lat, lon) or field ENU (x, y)."""

    model_config = ConfigDict(extra="forbid")
    lat: float | None = Field(None, ge=-90, le=90, description="WGS84 latitude, degrees.")
    lon: float | None = Field(None, ge=-180, le=180, description="WGS84 longitude, degrees.")
    x: float | None = Field(None, description="Field ENU east, metres.")
    y: float | None = Field(None, description="Field ENU north, metres.")

    @model_validator(mode="after")
    def _one_form(self) -> Destination:
        geo = self.lat is not None and self.lon is not None
        enu = self.x is not None and self.y is not None
        if geo == enu:
            raise ValueError("give either lat+lon or x+y")
        return self


class EdgeNode(BaseModel):
    """The region of the field served by one edge node (seed 000 Fig. 2), with its margin."""

    model_config = ConfigDict(extra="forbid")
    polygon: list[tuple[float, float]] = Field(min_length=3, description="Region outline in field ENU [[x, y], ...].")
    margin_m: float = Field(5.0, ge=0, description="Extra map kept around the region for seamless hand-over.")


class FieldConfig(BaseModel):
    """One field: its ENU origin, outline, grid cell sizes, destinations and edge nodes."""

    model_config = ConfigDict(extra="forbid")
    field: str = Field(min_length=1, description="Field name; equals the survey folder's parent name.")
    origin: Origin | None = Field(None, description="ENU origin. None: first GNSS fix of the survey.")
    boundary: list[tuple[float, float]] | None = Field(None, description="Optional outline [[lat, lon], ...].")
    cell_sizes_m: list[float] = Field([0.3, 0.6], min_length=1, description="Mesh grid cell sizes, metres.")
    destinations: dict[str, Destination] = Field(default_factory=dict, description="Named destinations.")
    edge_nodes: dict[str, EdgeNode] = Field(default_factory=dict, description="Regions served by one edge node each.")
    referenced: bool = Field(True, description="False when the frame is local and unreferenced (no origin, no GNSS).")

    @classmethod
    def from_yaml(cls, path: Path) -> FieldConfig:
        """Read and validate a field config file; errors name the file and the key."""
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except FileNotFoundError:
            raise ConfigError(f"{path}: field config not found") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: not valid YAML ({exc})") from None
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
            what = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
            raise ConfigError(f"{path}: key {loc}: {what}") from None

    @classmethod
    def default_for(cls, field: str, first_fix: tuple[float, float, float] | None) -> FieldConfig:
        """Defaults for a field without a config: origin at the first GNSS fix, else unreferenced."""
        if first_fix is None:
            return cls(field=field, origin=None, referenced=False)
        lat, lon, alt = first_fix
        return cls(field=field, origin=Origin(lat=lat, lon=lon, alt=alt))
