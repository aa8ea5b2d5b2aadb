"""Stage keys: what made a result, including the stage's code version."""

from __future__ import annotations

import pytest

from pipeline import artefacts
from pipeline.artefacts import stage_key


def test_key_follows_config_inputs_and_code_version(monkeypatch: pytest.MonkeyPatch) -> None:
    base = stage_key("sfm", {"tile_keyframes": 600}, {"keyframes": "keyframes-abc"})
    assert base == stage_key("sfm", {"tile_keyframes": 600}, {"keyframes": "keyframes-abc"})  # deterministic
    assert len(base) == 12 and int(base, 16) >= 0
    assert base != stage_key("sfm", {"tile_keyframes": 300}, {"keyframes": "keyframes-abc"})
    assert base != stage_key("sfm", {"tile_keyframes": 600}, {"keyframes": "keyframes-def"})
    assert base != stage_key("grid", {"tile_keyframes": 600}, {"keyframes": "keyframes-abc"})
    monkeypatch.setitem(artefacts.STAGE_VERSIONS, "sfm", artefacts.STAGE_VERSIONS.get("sfm", 1) + 1)
    assert base != stage_key("sfm", {"tile_keyframes": 600}, {"keyframes": "keyframes-abc"})  # new code, new result
    other = stage_key("grid", {}, {})
    monkeypatch.setitem(artefacts.STAGE_VERSIONS, "sfm", 99)
    assert other == stage_key("grid", {}, {})  # another stage's bump leaves this one's results alone
