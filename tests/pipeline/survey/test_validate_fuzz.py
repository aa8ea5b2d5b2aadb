"""A bounded fuzz run of survey validation over mutated copies of valid surveys (issue 6, "Hardening").

Each example copies a valid survey (tests/support/survey_builders.py), then
truncates, flips bytes in, empties, deletes, or replaces with garbage a few of
its files (text files also get line-level edits), and validates the copy. The
properties:

- `validate_survey` returns a list of problems and raises nothing;
- every problem is one line naming a file (or the folder) of that survey;
- no problem comes from validation's safety net (`Problems.guard`, "could not
  read ...: <exception>") for a source that the project parses itself (YAML,
  CSV, NMEA, GPX, the survey structure): those must report their own problems.
  Media decoders (PyAV, rosbags, open3d, laspy, Pillow) may fail in their own
  ways on mangled bytes, and the guard turning that into a problem is the design;
- a deleted survey.yaml or rig.yaml is always a problem, and a copy without
  problems opens with `open_survey`;
- validation writes nothing: the tree around the copy is unchanged, byte for byte.

Derandomized, bounded to a few dozen examples.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
import survey_builders as b
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from survey_builders import Variant, build_survey
from typer.testing import CliRunner

from pipeline.survey import open_survey, validate_survey
from pipeline.survey.problems import Problem

VARIANTS = {
    "video-nmea-rosbag1": Variant(),
    "images-gpx-sweeps": Variant(camera="images", gnss="gpx", lidar="sweeps"),
    "nocamera-track-rosbag2": Variant(camera=None, gnss="track", lidar="rosbag2"),
}
TEXT_SUFFIXES = {".yaml", ".csv", ".nmea", ".gpx"}
# `Problems.guard` contexts whose reader is the project's own text parsing (validate.py, sources.py):
# an exception reaching these guards is a crash of our code, not a broken media file.
OWN_PARSERS = {"survey", "nmea GNSS file", "gpx GNSS file", "track-csv GNSS file", "calibration", "odometry", "ground truth", "queries"}
GUARD = re.compile(r"^could not read (?P<what>.+?): (?P<exc>[A-Za-z_][\w.]*): ")


@pytest.fixture(scope="module")
def templates(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Path]:
    cache: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in cache:
            cache[name] = build_survey(tmp_path_factory.mktemp(f"fuzz-template-{name}"), VARIANTS[name])
        return cache[name]

    return get


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz-copies")


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


def _snapshot(root: Path) -> dict[str, tuple[int, bytes]]:
    """Every entry under root: (mode, content) of files, (mode, b"") of folders."""
    out: dict[str, tuple[int, bytes]] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st_ = p.lstat()
            out[str(p.relative_to(root))] = (st_.st_mode, p.read_bytes() if p.is_file() and not p.is_symlink() else b"")
    return out


def _mutate_file(path: Path, data: st.DataObject) -> str:
    """Mutate one file in place; returns what was done (for the failure report)."""
    raw = path.read_bytes()
    ops = ["truncate", "flip", "delete", "garbage", "empty", "splice"]
    if path.suffix in TEXT_SUFFIXES:
        ops += ["lines", "lines", "lines"]
    op = data.draw(st.sampled_from(ops), label=f"op {path.name}")
    if op == "truncate":
        path.write_bytes(raw[: data.draw(st.integers(0, max(0, len(raw) - 1)))])
    elif op == "flip" and raw:
        buf = bytearray(raw)
        for _ in range(data.draw(st.integers(1, 8))):
            i = data.draw(st.integers(0, len(buf) - 1))
            buf[i] ^= 1 << data.draw(st.integers(0, 7))
        path.write_bytes(bytes(buf))
    elif op == "delete":
        path.unlink()
    elif op == "garbage":
        path.write_bytes(data.draw(st.binary(max_size=200)))
    elif op == "empty":
        path.write_bytes(b"")
    elif op == "splice":
        i = data.draw(st.integers(0, len(raw)))
        path.write_bytes(raw[:i] + data.draw(st.binary(min_size=1, max_size=16)) + raw[i:])
    elif op == "lines":
        lines = raw.split(b"\n")
        for _ in range(data.draw(st.integers(1, 3))):
            k = data.draw(st.integers(0, len(lines) - 1))
            edit = data.draw(st.sampled_from(["drop", "duplicate", "swap", "replace", "cell"]))
            if edit == "drop" and len(lines) > 1:
                del lines[k]
            elif edit == "duplicate":
                lines.insert(k, lines[k])
            elif edit == "swap":
                j = data.draw(st.integers(0, len(lines) - 1))
                lines[k], lines[j] = lines[j], lines[k]
            elif edit == "replace":
                lines[k] = data.draw(st.text(max_size=40)).encode("utf-8", "surrogatepass")
            else:  # one comma-separated cell (CSV, NMEA) or YAML value
                cells = lines[k].split(b",")
                c = data.draw(st.integers(0, len(cells) - 1))
                cells[c] = data.draw(st.sampled_from([b"", b"nan", b"inf", b"-1", b"1e400", b"9" * 30, b"x", b"2024-13-45", b"[", b"\xff"]))
                lines[k] = b",".join(cells)
        path.write_bytes(b"\n".join(lines))
    return f"{op} {path.name}"


def check_problems(problems: list[Problem], survey: Path) -> None:
    assert isinstance(problems, list) and all(isinstance(p, Problem) for p in problems)
    for p in problems:
        text = str(p)
        assert "\n" not in text and "\r" not in text, f"problem is not one line: {text!r}"
        file = Path(p.file)
        assert file == survey or survey in file.parents or survey.resolve() in file.resolve().parents, f"names {file}, outside {survey}"
        m = GUARD.match(p.message)
        if m is not None:
            assert m["what"] not in OWN_PARSERS, f"a parser of ours crashed and only the safety net caught it: {text}"


@settings(max_examples=45, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(variant=st.sampled_from(sorted(VARIANTS)), data=st.data())
def test_validate_mutated_surveys(templates: Callable[[str], Path], scratch: Path, variant: str, data: st.DataObject) -> None:
    template = templates(variant)
    base = scratch / "copy"
    if base.exists():
        shutil.rmtree(base)
    survey = base / b.FIELD / b.DATE
    shutil.copytree(template, survey)
    files = _files(survey)
    chosen = data.draw(st.lists(st.sampled_from(files), min_size=1, max_size=4, unique=True), label="files")
    done = [_mutate_file(p, data) for p in chosen]
    if data.draw(st.booleans(), label="also remove a folder"):
        folders = sorted({p.parent for p in _files(survey)} - {survey})
        if folders:
            gone = data.draw(st.sampled_from(folders), label="folder")
            shutil.rmtree(gone)
            done.append(f"rmtree {gone.relative_to(survey)}")
    before = _snapshot(base)
    problems = validate_survey(survey)
    assert _snapshot(base) == before, "validation wrote, changed or removed something"
    check_problems(problems, survey)
    if not (survey / "survey.yaml").exists() or not (survey / "rig.yaml").exists():
        assert problems, f"{done}: a survey without survey.yaml or rig.yaml validated"
    if not problems:
        assert open_survey(survey).date.isoformat() == b.DATE, done


def test_cli_validate_of_a_mutated_survey(templates: Callable[[str], Path], tmp_path: Path) -> None:
    """`farmmap validate` prints one line per problem, each naming a file, and exits 2."""
    from pipeline.cli import app

    survey = tmp_path / b.FIELD / b.DATE
    shutil.copytree(templates("video-nmea-rosbag1"), survey)
    (survey / "odometry.csv").write_bytes(b"t,x,y,yaw_rad\n1,2,3\nnan,1,1,1\n\xff\n")
    nmea = survey / "gnss" / "receiver.nmea"
    nmea.write_bytes(nmea.read_bytes()[:-20])
    result = CliRunner().invoke(app, ["validate", str(survey)])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.stdout.splitlines() if line.strip()]
    assert lines and all(line.startswith(str(survey)) for line in lines), result.stdout
