"""The team's scenario: the world's sections plus the filter, reconfiguration and formation ones.

A scenario is one :class:`Scenario` made of sections. Nine describe the world
(:mod:`sim_world.config`: ``world``, ``targets``, ``sensor``, ``robots``, ``degradation``,
``metrics``, ``faults``, ``failures``, ``team``); three belong to the packages that use them (``filter``: :class:`tracker_node.params.FilterParams`, ``reconfig``:
:class:`base_station.params.ReconfigParams`, ``formation``:
:class:`base_station.params.FormationParams`).

Loading
-------
:func:`load_scenario` reads a YAML file whose keys override a preset (``default`` unless the
file says ``preset: paper`` at its top level); keys the file omits come from the preset. The
presets are ``presets/<name>.yaml`` in this package (installed also under
``share/mtt_bringup/config``). Errors are :class:`sim_world.config.ConfigError` naming the full
key (``sensor.p_detect``) and the value.

Linked keys
-----------
Some filter and formation settings mirror a world setting (``filter.p_detect`` and
``sensor.p_detect``, ``formation.d_sen`` and ``sensor.fov_radius``, ...; see ``LINKED_KEYS``).
``filter.process_noise`` is not linked: it is a filter tuning knob, usually set above the
truth's ``targets.process_noise``.
When an override sets the world key but not its mirror, the mirror follows; when the world
geometry or the birth process change and the override gives no ``filter.birth_*`` key, the
filter's birth model is re-derived with :func:`corner_birth_model`. The geometric links
(FOV radius, robot box, ``dt``) must agree and are checked; the others may differ on purpose
(a filter with a mismatched model).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np
import yaml

from base_station.params import FormationParams, ReconfigParams
from sim_world.config import ConfigError, TargetsConfig, WorldConfig, WorldScenario, build_dataclass, corner_birth_model, plain
from tracker_node.params import FilterParams

PRESET_DIR = Path(__file__).resolve().parent / 'presets'
PRESETS = ('default', 'paper')


SECTIONS = ('world', 'targets', 'sensor', 'robots', 'degradation', 'filter', 'reconfig', 'formation', 'metrics',
            'faults', 'failures', 'team')

#: (source, mirror): an override of ``source`` without ``mirror`` also sets ``mirror``.
LINKED_KEYS = (
    ('world.dt', 'filter.dt'),
    ('sensor.p_detect', 'filter.p_detect'),
    ('sensor.clutter_rate', 'filter.clutter_rate'),
    ('sensor.fov_radius', 'formation.d_sen'),
    ('targets.p_survival', 'filter.p_survival'),
    ('robots.box_min', 'formation.box_min'),
    ('robots.box_max', 'formation.box_max'),
)
_BIRTH_SOURCES = ('world.box_min', 'world.box_max', 'targets.birth_rate', 'targets.birth_spread', 'targets.speed')
_BIRTH_KEYS = ('filter.birth_means', 'filter.birth_std', 'filter.birth_weight')


@dataclass(frozen=True)
class Scenario(WorldScenario):
    """A whole scenario: world, targets, sensors, robots, faults, filter, reconfiguration, metrics.

    Cross-section rules (checked here): ``formation.d_sen == sensor.fov_radius``, the formation
    box equals the robot box, ``filter.dt == world.dt``, and ``formation.d_safe <=
    robots.initial_spacing <= formation.d_comm`` (the initial line graph is feasible).
    """

    filter: FilterParams = FilterParams()
    reconfig: ReconfigParams = ReconfigParams()
    formation: FormationParams = FormationParams()

    def __post_init__(self) -> None:
        def fail(key: str, msg: str) -> None:
            raise ConfigError(f'{key}: {msg}')

        if not math.isclose(self.formation.d_sen, self.sensor.fov_radius, rel_tol=1e-12):
            fail('formation.d_sen', f'must equal sensor.fov_radius ({self.sensor.fov_radius!r}), '
                                    f'got {self.formation.d_sen!r}')
        for name in ('box_min', 'box_max'):
            f_box, r_box = getattr(self.formation, name), getattr(self.robots, name)
            if not np.allclose(f_box, r_box, rtol=0, atol=1e-12):
                fail(f'formation.{name}', f'must equal robots.{name} ({tuple(r_box)!r}), got {tuple(f_box)!r}')
        if not math.isclose(self.filter.dt, self.world.dt, rel_tol=1e-12):
            fail('filter.dt', f'must equal world.dt ({self.world.dt!r}), got {self.filter.dt!r}')
        s = self.robots.initial_spacing
        if not (self.formation.d_safe <= s <= self.formation.d_comm):
            fail('robots.initial_spacing', f'must lie in [formation.d_safe, formation.d_comm] = '
                                           f'[{self.formation.d_safe!r}, {self.formation.d_comm!r}], got {s!r}')

    @classmethod
    def from_dict(cls, d: Optional[Dict[str, Any]] = None) -> 'Scenario':
        """Build a scenario from a nested dict of overrides.

        ``d`` may name a ``preset`` at its top level (default ``'default'``); every key it
        gives overrides the preset's (see the module docstring for linked keys).

        Raises
        ------
        ConfigError
            On an unknown preset or key, a wrong type or an invalid value.
        """
        if d is not None and not isinstance(d, dict):
            raise ConfigError(f'scenario: expected a mapping, got {d!r}')
        d = {} if d is None else dict(d)
        preset = d.pop('preset', 'default')
        merged = merge_overrides(preset_dict(preset), d)
        return build_dataclass(cls, merged, '')

    def to_dict(self) -> Dict[str, Any]:
        """Plain nested dict of lists, floats, ints, strings and None (JSON- and YAML-able).

        ``Scenario.from_dict(s.to_dict()) == s``.
        """
        return plain(dataclasses.asdict(self))


def preset_dict(name: str) -> Dict[str, Any]:
    """The nested dict of preset ``name`` (``'default'`` or ``'paper'``)."""
    if name not in PRESETS:
        raise ConfigError(f'preset: expected one of {PRESETS}, got {name!r}')
    with open(PRESET_DIR / f'{name}.yaml', encoding='utf-8') as fh:
        data = yaml.safe_load(fh) or {}
    return data


def _has(d: Dict[str, Any], dotted: str) -> bool:
    sec, key = dotted.split('.')
    return isinstance(d.get(sec), dict) and key in d[sec]


def merge_overrides(base: Dict[str, Any], override: Dict[str, Any]) -> Dict[str, Any]:
    """Deep-merge ``override`` over ``base`` and propagate linked keys (module docstring)."""
    merged = copy.deepcopy(base)
    for sec, val in override.items():
        if isinstance(val, dict) and isinstance(merged.get(sec), dict):
            merged[sec].update(copy.deepcopy(val))
        else:
            merged[sec] = copy.deepcopy(val)
    for src, dst in LINKED_KEYS:
        if _has(override, src) and not _has(override, dst) and _has(merged, src):
            s_sec, s_key = src.split('.')
            d_sec, d_key = dst.split('.')
            if isinstance(merged.get(d_sec, {}), dict):
                merged.setdefault(d_sec, {})[d_key] = copy.deepcopy(merged[s_sec][s_key])
    if any(_has(override, k) for k in _BIRTH_SOURCES) and not any(_has(override, k) for k in _BIRTH_KEYS):
        world = build_dataclass(WorldConfig, merged.get('world', {}), 'world')
        targets = build_dataclass(TargetsConfig, merged.get('targets', {}), 'targets')
        if isinstance(merged.get('filter', {}), dict):
            merged.setdefault('filter', {}).update(plain(corner_birth_model(world, targets)))
    if not _has(override, 'reconfig.prior_std') and _has(merged, 'filter.birth_std') \
            and isinstance(merged.get('reconfig', {}), dict):
        # a robot that has seen nothing knows what the birth model knows
        merged.setdefault('reconfig', {})['prior_std'] = copy.deepcopy(merged['filter']['birth_std'])
    return merged


def load_scenario(path: Optional[str] = None, preset: str = 'default') -> Scenario:
    """Load a scenario: preset ``preset`` overridden by the YAML file ``path`` (if given).

    A ``preset:`` key at the top of the file takes precedence over the ``preset`` argument.

    Raises
    ------
    ConfigError
        Unreadable YAML, unknown preset or key, wrong type or invalid value.
    """
    data: Dict[str, Any] = {}
    if path is not None:
        with open(path, encoding='utf-8') as fh:
            try:
                data = yaml.safe_load(fh) or {}
            except yaml.YAMLError as exc:
                raise ConfigError(f'{path}: not valid YAML ({exc})') from None
        if not isinstance(data, dict):
            raise ConfigError(f'{path}: expected a mapping at the top level, got {data!r}')
    data = dict(data)
    data.setdefault('preset', preset)
    return Scenario.from_dict(data)


__all__ = ['Scenario', 'load_scenario', 'preset_dict', 'merge_overrides', 'PRESETS', 'PRESET_DIR', 'SECTIONS',
           'LINKED_KEYS']
