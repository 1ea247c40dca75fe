"""The sweep's grid: team sizes x degradation sequences x strategies x fusions, and its cells."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import yaml

from base_station.strategies import STRATEGIES
from sim_world.config import ConfigError
from tracker_node.fusion_rules import RULES

#: The grids shipped with the sweep (``--grid <name>``).
GRIDS = ('paper', 'smoke')
#: The strategy name of the centralised reference's cells.
CENTRALISED = 'centralised'
#: The strategy name of the undegraded arm's cells: the paired world with no degradation, strategy none.
UNDEGRADED = 'undegraded'


@dataclass(frozen=True)
class Grid:
    """What a sweep runs: every combination of ``sizes``, ``sequences``, ``strategies``, ``fusions``.

    Attributes
    ----------
    sizes : tuple of int
        Team sizes ``n``.
    sequences : int
        Degradation sequences per size: sequence ``s`` of size ``n`` is one world (targets,
        clutter, initial positions, degradations), the same for every strategy and fusion.
    strategies, fusions : tuple of str
        Base-station strategies (``none`` is the paired baseline) and fusion rules.
    steps : int
        Time steps per run.
    fault_every : int
        A random robot's sensor degrades every ``fault_every`` steps (first at ``fault_every``).
    preset : str
        Scenario preset; ``scenario_file`` (a YAML path, or ``''``) overrides it key by key.
    edge_budget : int
        Edges a reconfiguration may change.
    base_seed : int
        Root of every run's seed (:func:`run_seed`).
    burn_in : int or None
        Burn-in steps of the summary's ``mean_ospa_after_burn_in`` (None: automatic).
    centralised : bool
        Also run, per (size, sequence), the centralised reference: one GM-PHD filter with every
        robot's scans (:class:`tracker_node.centralised.CentralisedFilter`), robots on the initial
        formation; its cells have strategy ``centralised`` and fusion ``none``.
    undegraded : bool
        Also run, per (size, sequence) and fusion, the undegraded arm: the same world, seed and
        formation with no degradation at all (``degradation.mode: none``) and strategy ``none``;
        its cells have strategy ``undegraded``. The world's random streams are independent of
        the degradations (:mod:`sim_world.world`), so its targets, clutter and scans are those
        of the paired runs; what differs is only the degraded robots' measurement noise. It is
        the yardstick of a strategy's recovered share (:mod:`mtt_bringup.sweep.recovery`).
    degradation_magnitude : float or None
        ``degradation.magnitude`` [m^2] of every run (None: the scenario's). The robots and
        steps a degradation hits do not depend on it, and the added matrices scale with it, so
        sweeps at several magnitudes are paired too.
    """

    sizes: Tuple[int, ...] = (3, 4)
    sequences: int = 2
    strategies: Tuple[str, ...] = ('none', 'greedy', 'tc')
    fusions: Tuple[str, ...] = ('gmf',)
    steps: int = 15
    fault_every: int = 5
    preset: str = 'default'
    scenario_file: str = ''
    edge_budget: int = 1
    base_seed: int = 0
    burn_in: Optional[int] = None
    centralised: bool = True
    undegraded: bool = True
    degradation_magnitude: Optional[float] = None

    def __post_init__(self) -> None:
        if not self.sizes or any(isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 30
                                 for n in self.sizes):
            raise ConfigError(f'sizes: expected team sizes in 1..30, got {list(self.sizes)!r}')
        if len(set(self.sizes)) != len(self.sizes):
            raise ConfigError(f'sizes: a size is given twice in {list(self.sizes)!r}')
        for name in ('sequences', 'steps', 'fault_every', 'edge_budget'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f'{name}: expected an integer >= 1, got {value!r}')
        if isinstance(self.base_seed, bool) or not isinstance(self.base_seed, int) or self.base_seed < 0:
            raise ConfigError(f'base_seed: expected an integer >= 0, got {self.base_seed!r}')
        for name, allowed in (('strategies', tuple(STRATEGIES)), ('fusions', tuple(RULES))):
            values = getattr(self, name)
            bad = [v for v in values if v not in allowed]
            if not values or bad or len(set(values)) != len(values):
                raise ConfigError(f'{name}: expected distinct names from {list(allowed)}, got {list(values)!r}')
        for name in ('centralised', 'undegraded'):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f'{name}: expected true or false, got {getattr(self, name)!r}')
        clash = sorted({CENTRALISED, UNDEGRADED} & set(STRATEGIES))
        if clash:
            raise ConfigError(f'strategies: the strategy table names {clash[0]!r}, which is a reference arm of the sweep')
        m = self.degradation_magnitude
        if m is not None and (isinstance(m, bool) or not isinstance(m, (int, float)) or not np.isfinite(m) or m <= 0):
            raise ConfigError(f'degradation_magnitude: expected a number > 0 [m^2] or null, got {m!r}')
        if m is not None:
            object.__setattr__(self, 'degradation_magnitude', float(m))   # 20 and 20.0: one grid
        if self.burn_in is not None and (isinstance(self.burn_in, bool) or self.burn_in < 0):
            raise ConfigError(f'burn_in: expected an integer >= 0 or null, got {self.burn_in!r}')

    def to_dict(self) -> Dict[str, Any]:
        """Plain dict (JSON- and YAML-able); ``Grid(**g.to_dict()) == g`` after :func:`grid_from_dict`."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

    def fingerprint(self) -> str:
        """A short hash of everything but the cell axes: two grids that share it may share cells.

        ``undegraded`` only adds cells, so it is an axis too; ``degradation_magnitude`` enters
        only when it is set (a grid that leaves it to the scenario keeps its fingerprint).
        """
        d = self.to_dict()
        for axis in ('sizes', 'sequences', 'strategies', 'fusions', 'undegraded'):
            d.pop(axis)
        if d['degradation_magnitude'] is None:
            d.pop('degradation_magnitude')
        if self.scenario_file:
            d['scenario_text'] = Path(self.scenario_file).read_text(encoding='utf-8')
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]

    def cells(self) -> List['Cell']:
        """Every cell, in a fixed order (size, sequence, fusion, strategy; the undegraded arm after a
        fusion's strategies, the centralised reference after a sequence's fusions)."""
        cells = []
        for n in self.sizes:
            for s in range(self.sequences):
                for fusion in self.fusions:
                    cells += [Cell(n, s, strategy, fusion) for strategy in self.strategies]
                    if self.undegraded:
                        cells.append(Cell(n, s, UNDEGRADED, fusion))
                if self.centralised:
                    cells.append(Cell(n, s, CENTRALISED, 'none'))
        return cells


@dataclass(frozen=True)
class Cell:
    """One run of the sweep: team size, sequence, strategy and fusion."""

    n: int
    sequence: int
    strategy: str
    fusion: str

    @property
    def key(self) -> str:
        """The cell's name on disk and in the tables, e.g. ``n05-s003-tc-gmf``."""
        return f'n{self.n:02d}-s{self.sequence:03d}-{self.strategy}-{self.fusion}'


def run_seed(base_seed: int, n: int, sequence: int) -> int:
    """The seed of every run of (``n``, ``sequence``): the same world for every strategy and fusion.

    ``SeedSequence((base_seed, n, sequence))``'s first 31-bit word: independent streams per cell
    of the (size, sequence) plane, reproducible from the three numbers alone.
    """
    return int(np.random.SeedSequence((int(base_seed), int(n), int(sequence))).generate_state(1)[0] & 0x7FFFFFFF)


#: The paper's grid. The paper gives sizes, 30 sequences and the strategies; the steps (200),
#: the fault period (one degradation every 40 steps, so four per run after a filled box), the
#: preset (``paper``) and the edge budget (1) are our choices (docs/DECISIONS.md).
_PAPER = dict(sizes=(5, 6, 7, 10, 12, 15, 20, 25, 30), sequences=30,
              strategies=('none', 'random', 'greedy', 'rc', 'tc'), fusions=('gmf', 'amf'), steps=200,
              fault_every=40, preset='paper', edge_budget=1)
#: A grid small enough for the tests: two small teams, 2 sequences, 3 strategies, 15 steps.
_SMOKE = dict(sizes=(3, 4), sequences=2, strategies=('none', 'greedy', 'tc'), fusions=('gmf',), steps=15,
              fault_every=5, preset='default', edge_budget=1)


def grid_from_dict(d: Dict[str, Any]) -> Grid:
    """Build a grid from a mapping; ``grid: paper|smoke`` names a grid whose values the rest override.

    Raises
    ------
    ConfigError
        Unknown grid or key, or a bad value (naming the key and the value).
    """
    if not isinstance(d, dict):
        raise ConfigError(f'grid: expected a mapping, got {d!r}')
    d = dict(d)
    base = d.pop('grid', 'smoke')
    if base not in GRIDS:
        raise ConfigError(f'grid: expected one of {list(GRIDS)}, got {base!r}')
    merged = dict(_PAPER if base == 'paper' else _SMOKE)
    fields = {f.name for f in dataclasses.fields(Grid)}
    unknown = sorted(set(d) - fields)
    if unknown:
        raise ConfigError(f'{unknown[0]}: unknown grid key (value {d[unknown[0]]!r}); allowed: {", ".join(sorted(fields))}')
    merged.update(d)
    for axis in ('sizes', 'strategies', 'fusions'):
        if not isinstance(merged[axis], (list, tuple)):
            raise ConfigError(f'{axis}: expected a list, got {merged[axis]!r}')
        merged[axis] = tuple(merged[axis])
    return Grid(**merged)


def load_grid(spec: str) -> Grid:
    """``'paper'``, ``'smoke'`` or the path of a grid YAML file (which may name ``grid: paper``)."""
    if spec in GRIDS:
        return grid_from_dict({'grid': spec})
    try:
        data = yaml.safe_load(Path(spec).read_text(encoding='utf-8')) or {}
    except OSError as exc:
        raise ConfigError(f'--grid: cannot read {spec!r} ({exc.strerror or exc}); or give one of {list(GRIDS)}') from None
    except yaml.YAMLError as exc:
        raise ConfigError(f'--grid: {spec!r} is not valid YAML ({exc})') from None
    return grid_from_dict(data)


__all__ = ['GRIDS', 'CENTRALISED', 'UNDEGRADED', 'Grid', 'Cell', 'run_seed', 'grid_from_dict', 'load_grid']
