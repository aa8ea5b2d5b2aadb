"""Property-based tests (hypothesis) of config loading: YAML files, presets and `--set` overrides (issue 6).

Whatever a config file, a preset name or an override holds, `load_config`
returns a `FarmmapConfig` or raises `ConfigError` (exit code 2) with a one-line
message that names the file, the preset or the `--set` item to change; never
another exception. Derandomized and bounded, so CI is reproducible and quick.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pipeline.config import FarmmapConfig, load_config
from pipeline.errors import ConfigError, FarmmapError, InputError

FAST = settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])

# (section, key) of every leaf of the root model, e.g. ("validate", "max_jump_m")
LEAVES = sorted(
    (info.alias or name, key)
    for name, info in FarmmapConfig.model_fields.items()
    for key in info.annotation.model_fields  # type: ignore[union-attr]
)
SECTIONS = sorted({s for s, _ in LEAVES})

SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(10**30), max_value=10**30), st.sampled_from([10**400, 2**63]),
    st.floats(), st.text(max_size=10), st.dates(), st.datetimes(),
)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.one_of(st.text(max_size=8), st.integers(), st.none()), inner, max_size=4)),
    max_leaves=10)
# Raw YAML the dumper would never write: impossible dates, tags, anchors, unclosed flows.
FRAGMENTS = st.sampled_from(
    ["2024-13-45", "2024-02-30", "!!python/object:os.system", "!!binary ===", "!!float x", "&a [*a]", "*nope", "[", "{", "'",
     '"\\x"', "? [a]\n: 1", "<<: 1", ".inf", ".nan", "~", "---\n---", "1" * 400, "\t", "[" * 600]
)
# Override text on one line: the shell hands the CLI one argument per item.
ONE_LINE = st.text(alphabet=st.characters(blacklist_categories=["Cs"], blacklist_characters="\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029\x00"), max_size=20)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("hypothesis-config")


def check_error(exc: ConfigError, names: str) -> None:
    text = str(exc)
    assert isinstance(exc, InputError) and exc.exit_code == 2
    assert "\n" not in text and "\r" not in text, f"not one line: {text!r}"
    assert names in text, f"{text!r} does not name {names!r}"


def load(names: str, **kwargs: Any) -> FarmmapConfig | None:
    """load_config(**kwargs); None and a checked message when it raises ConfigError; anything else escapes."""
    try:
        return load_config(**kwargs)
    except ConfigError as exc:
        check_error(exc, names)
        return None


@st.composite
def config_data(draw: st.DrawFn) -> dict[Any, Any]:
    """A mapping of real sections and keys (and some unknown ones) to random values."""
    data: dict[Any, Any] = {}
    for section, key in draw(st.lists(st.sampled_from(LEAVES), min_size=1, max_size=4)):
        data.setdefault(section, {})[key] = draw(VALUES)
    if draw(st.booleans()):
        target = draw(st.sampled_from(SECTIONS))
        data[target] = draw(st.one_of(VALUES, st.dictionaries(st.text(max_size=8), VALUES, max_size=2)))
    if draw(st.booleans()):
        data[draw(st.one_of(st.text(max_size=8), st.integers(), st.none()))] = draw(VALUES)
    return data


@FAST
@given(data=config_data(), fragment=st.one_of(st.none(), FRAGMENTS))
def test_config_file_of_real_keys_and_random_values(scratch: Path, data: dict[Any, Any], fragment: str | None) -> None:
    text = yaml.safe_dump(data, sort_keys=False)
    if fragment is not None:
        text += f"{SECTIONS[0]}x: {fragment}\n"
    path = scratch / "mine.yaml"
    path.write_text(text)
    load(str(path), files=[path])


@FAST
@given(raw=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(lambda s: s.encode("utf-8", "surrogatepass")),
                     st.lists(FRAGMENTS, max_size=3).map(lambda f: "\n".join(f).encode())))
@example(raw=b"validate:\n  max_jump_m: 2024-13-45\n").via("impossible date")
@example(raw=b"\xff\xfe validate: {}\n").via("not UTF-8")
@example(raw=b"[" * 600).via("deep nesting")
def test_arbitrary_bytes_as_config_file(scratch: Path, raw: bytes) -> None:
    path = scratch / "random.yaml"
    path.write_bytes(raw)
    load(str(path), files=[path])


def test_a_folder_or_a_missing_file_as_config(scratch: Path) -> None:
    for path in (scratch, scratch / "missing.yaml"):
        assert load(str(path), files=[path]) is None


@FAST
@given(leaf=st.sampled_from(LEAVES), value=st.one_of(ONE_LINE, FRAGMENTS.filter(lambda f: "\n" not in f),
                                                     VALUES.map(lambda v: yaml.safe_dump(v, default_flow_style=True, width=10**9).strip())
                                                     .filter(lambda v: "\n" not in v)))
@example(leaf=("validate", "max_jump_m"), value="[").via("unclosed flow")
@example(leaf=("validate", "max_jump_m"), value="2024-13-45").via("impossible date")
@example(leaf=("validate", "max_jump_m"), value="'").via("unclosed quote")
def test_set_override_of_a_real_key(leaf: tuple[str, str], value: str) -> None:
    item = f"{leaf[0]}.{leaf[1]}={value}"
    cfg = load(f"--set {item}", overrides=[item])
    if cfg is not None and value.strip() in ("1", "2.5"):
        assert cfg.section(leaf[0]).model_dump()[leaf[1]] == yaml.safe_load(value)


@FAST
@given(items=st.lists(ONE_LINE, min_size=1, max_size=3))
@example(items=["=", ".=", "a.b.c.d=1", "validate.=1", "validate..max_jump_m=1"])
def test_arbitrary_set_overrides(items: list[str]) -> None:
    load("--set", overrides=items)


@FAST
@given(preset=ONE_LINE.filter(bool))
@example(preset="p" * 300).via("name too long for the file system")
@example(preset="../presets/quick").via("a path")
def test_arbitrary_preset_names(preset: str) -> None:
    load(preset, preset=preset)


def test_valid_overrides_still_apply() -> None:
    cfg = load_config(overrides=["validate.max_jump_m=42.5", "keyframes.min_overlap=0.5"])
    assert cfg.validate_.max_jump_m == 42.5
    assert cfg.keyframes.min_overlap == 0.5
    assert issubclass(ConfigError, FarmmapError)
