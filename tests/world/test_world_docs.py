"""docs/world.md documents every field of the data-file schemas (guards against drift)."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_model.world import HARDWARE_SPEC, PROFILE_SPEC, SCENARIO_SPEC, scenario_names
from firmware_model.world._schema import describe

DOC = Path(__file__).resolve().parents[2] / "docs" / "world.md"


@pytest.mark.parametrize("spec", [SCENARIO_SPEC, PROFILE_SPEC, HARDWARE_SPEC])
def test_every_field_is_documented(spec):
    text = DOC.read_text(encoding="utf-8")
    for path, allowed, _default, _doc in describe(spec):
        assert f"`{path}`" in text, path
        assert allowed.split("|")[0].strip() in text, path


def test_every_builtin_scenario_is_documented():
    text = DOC.read_text(encoding="utf-8")
    for name in scenario_names():
        assert f"`{name}`" in text, name
