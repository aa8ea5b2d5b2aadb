"""The root config: defaults, presets, files and overrides, with errors that name the key and the file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.config import PRESET_DIR, FarmmapConfig, field_config_path, load_config, write_resolved
from pipeline.errors import ConfigError
from pipeline.field import FieldConfig


def test_defaults_load_and_every_field_is_documented():
    cfg = load_config()
    assert isinstance(cfg, FarmmapConfig)
    for name in ("validate", "simulate", "ingest", "keyframes", "sfm", "reloc", "grid", "trajectory", "gpc", "plants", "lpc", "evaluate"):
        model = type(cfg.section(name))
        undocumented = [f for f, info in model.model_fields.items() if not info.description]
        assert not undocumented, f"{name}: fields without description: {undocumented}"


@pytest.mark.parametrize("preset", sorted(p.stem for p in PRESET_DIR.glob("*.yaml")))
def test_every_preset_validates(preset):
    load_config(preset=preset)


def test_unknown_key_names_key_and_file(tmp_path: Path):
    f = tmp_path / "mine.yaml"
    f.write_text("keyframes:\n  min_parallax: 3\n")
    with pytest.raises(ConfigError, match=r"mine\.yaml: key keyframes\.min_parallax: unknown key"):
        load_config([f])


def test_unknown_section_names_file(tmp_path: Path):
    f = tmp_path / "mine.yaml"
    f.write_text("keyfrmes: {}\n")
    with pytest.raises(ConfigError, match=r"mine\.yaml: key keyfrmes: unknown key"):
        load_config([f])


def test_wrong_type_names_key_and_file(tmp_path: Path):
    f = tmp_path / "bad.yaml"
    f.write_text("validate:\n  max_jump_m: far\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: key validate\.max_jump_m: .*number"):
        load_config([f])


def test_bad_yaml_names_file_and_line(tmp_path: Path):
    f = tmp_path / "broken.yaml"
    f.write_text("keyframes:\n  min_overlap: [0.5\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml:\d+: not valid YAML"):
        load_config([f])


def test_override_wins_and_is_named_in_errors():
    assert load_config(overrides=["keyframes.min_overlap=0.7"]).keyframes.min_overlap == 0.7
    with pytest.raises(ConfigError, match=r"--set keyframes\.min_overlap=2: key keyframes\.min_overlap"):
        load_config(overrides=["keyframes.min_overlap=2"])


def test_files_apply_in_order_over_preset(tmp_path: Path):
    f = tmp_path / "a.yaml"
    f.write_text("keyframes:\n  max_gap_s: 9.0\n")
    cfg = load_config([f], preset="ground-robot-rgb")
    assert cfg.keyframes.max_gap_s == 9.0
    assert cfg.keyframes.min_parallax_px == 14.0  # from the preset


def test_unknown_preset():
    with pytest.raises(ConfigError, match="no such preset"):
        load_config(preset="nope")


def test_resolved_config_is_written_and_hash_changes(tmp_path: Path):
    a, b = load_config(), load_config(overrides=["keyframes.min_overlap=0.7"])
    path = write_resolved(a, tmp_path)
    assert json.loads(path.read_text())["keyframes"]["min_overlap"] == a.keyframes.min_overlap
    assert a.sha256() != b.sha256()


def test_demo_field_config():
    field = FieldConfig.from_yaml(field_config_path("demo"))
    assert field.field == "demo" and field.cell_sizes_m == [0.3, 0.6]
    assert field.origin is not None and field.referenced


def test_field_config_errors(tmp_path: Path):
    f = tmp_path / "f.yaml"
    f.write_text("field: x\ndestinations: {a: {x: 1}}\n")
    with pytest.raises(ConfigError, match=r"f\.yaml: key destinations\.a"):
        FieldConfig.from_yaml(f)
    assert not FieldConfig.default_for("x", None).referenced
