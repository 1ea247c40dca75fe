"""The world's sections of the team's presets, read from their YAML files without importing the bringup."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import pytest
import yaml

from sim_world.config import WORLD_SECTIONS, WorldScenario

PRESET_DIR = Path(__file__).resolve().parents[2] / 'mtt_bringup' / 'mtt_bringup' / 'presets'
PRESETS = ('default', 'paper')


def world_scenario(preset: str = 'default', overrides: Optional[dict] = None) -> WorldScenario:
    """The world sections of preset ``preset``, each section updated by ``overrides[section]``."""
    data = yaml.safe_load((PRESET_DIR / f'{preset}.yaml').read_text()) or {}
    sections = {k: dict(v) for k, v in data.items() if k in WORLD_SECTIONS}
    for key, value in (overrides or {}).items():
        sections.setdefault(key, {}).update(value)
    return WorldScenario.from_dict(sections)


@pytest.fixture(name='world_scenario')
def world_scenario_fixture():
    """:func:`world_scenario` for the tests."""
    return world_scenario
