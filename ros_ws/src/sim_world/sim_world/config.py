"""The world's configuration: frozen dataclasses, one per section, and the generic builder.

Nine sections describe the simulated world and its team's faults (``world``, ``targets``, ``sensor``, ``robots``,
``degradation``, ``metrics``, ``faults``, ``failures``, ``team``); :class:`WorldScenario` holds them together. The team's whole
scenario (these plus the filter, reconfiguration and formation sections, presets and YAML
loading) is :class:`mtt_bringup.scenario.Scenario`, a subclass, so the world never needs the
tracker or the solver.

The generic builder (:func:`build_dataclass`) converts lists to tuples and integers to floats as
each field's type suggests, rejects unknown keys and wrong types, and turns every ``ValueError``
of a section into a :class:`ConfigError` naming the full key (``sensor.p_detect``) and the value.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

import numpy as np
import yaml



DEGRADATION_MODES = ('none', 'every', 'list')
METRIC_REGIONS = ('team_fov', 'all')

#: Smallest filter birth weight :func:`corner_birth_model` returns (``FilterParams`` needs > 0).
MIN_BIRTH_WEIGHT = 1e-9


class ConfigError(ValueError):
    """A scenario key is unknown, has the wrong type or an invalid value.

    The message starts with the full key (``section.field``) and names the value.
    """


def _finite_array(name: str, value: object, shape: tuple) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ValueError(f'{name}: expected {shape[0] if len(shape) == 1 else shape} finite numbers, got {value!r}')
    return arr


def _check_box(lo_name: str, lo: object, hi: object, dim: int, strict: bool) -> None:
    a = _finite_array(lo_name, lo, (dim,))
    b = _finite_array(lo_name.replace('min', 'max'), hi, (dim,))
    bad = a >= b if strict else a > b
    if np.any(bad):
        raise ValueError(f'{lo_name}: must be {"<" if strict else "<="} box_max elementwise, '
                         f'got {tuple(lo)!r} vs {tuple(hi)!r}')


def _check_positive(obj: object, names: tuple, allow_zero: bool = False) -> None:
    for name in names:
        v = getattr(obj, name)
        ok = np.isfinite(v) and (v >= 0 if allow_zero else v > 0)
        if not ok:
            raise ValueError(f'{name}: must be {">= 0" if allow_zero else "positive"}, got {v!r}')


@dataclass(frozen=True)
class WorldConfig:
    """The ground region and the clock.

    Attributes
    ----------
    box_min, box_max : tuple of 2 floats
        Ground bounding box ``[x, y]`` [m]; targets live (and are removed outside) here.
    dt : float
        Time step [s].
    steps : int
        Default run length (number of time steps) for runners that do not set one.
    """

    box_min: Tuple[float, float] = (-50.0, -50.0)
    box_max: Tuple[float, float] = (50.0, 50.0)
    dt: float = 1.0
    steps: int = 100

    def __post_init__(self) -> None:
        _check_box('box_min', self.box_min, self.box_max, 2, strict=True)
        _check_positive(self, ('dt',))
        if self.steps < 1:
            raise ValueError(f'steps: must be >= 1, got {self.steps!r}')

    @property
    def corners(self) -> np.ndarray:
        """The four box corners, shape (4, 2), in the order (min,min), (max,min), (max,max), (min,max).

        Corner ``c`` is opposite corner ``(c + 2) % 4``.
        """
        (x0, y0), (x1, y1) = self.box_min, self.box_max
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


@dataclass(frozen=True)
class TargetsConfig:
    """True target births, motion and survival (see :mod:`sim_world.targets`).

    Attributes
    ----------
    birth_rate : float
        Poisson mean of the number of births per step, over all four corners [1/step].
    birth_spread : float
        Standard deviation ``sigma`` [m] of the Gaussian about each corner from which births
        are drawn (folded into the box).
    speed : float
        Initial speed [m/s] toward the opposite corner.
    process_noise : float
        Acceleration noise spectral density ``q`` [m^2/s^3] of the constant-velocity model.
    p_survival : float
        Probability that a target present at ``k - 1`` survives to ``k`` (in [0, 1]).
    """

    birth_rate: float = 0.25
    birth_spread: float = 10.0
    speed: float = 2.0
    process_noise: float = 0.001
    p_survival: float = 0.98

    def __post_init__(self) -> None:
        _check_positive(self, ('birth_rate', 'process_noise'), allow_zero=True)
        _check_positive(self, ('birth_spread', 'speed'))
        if not (0.0 <= self.p_survival <= 1.0):
            raise ValueError(f'p_survival: must be in [0, 1], got {self.p_survival!r}')


@dataclass(frozen=True)
class SensorConfig:
    """Downward-looking sensor of every robot (see :mod:`sim_world.sensors`).

    Attributes
    ----------
    p_detect : float
        Detection probability ``p_D`` inside the FOV disc (0 outside), in [0, 1].
    R : tuple of 2 tuples of 2 floats
        Initial measurement noise covariance ``R_0`` [m^2], symmetric positive definite.
    clutter_rate : float
        Poisson mean of clutter returns per scan, uniform over the FOV disc.
    fov_radius : float
        FOV disc radius ``d_sen`` [m] on the ground (altitude is ignored).
    """

    p_detect: float = 0.95
    R: Tuple[Tuple[float, float], Tuple[float, float]] = ((1.0, 0.0), (0.0, 1.0))
    clutter_rate: float = 1.0
    fov_radius: float = 20.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.p_detect <= 1.0):
            raise ValueError(f'p_detect: must be in [0, 1], got {self.p_detect!r}')
        r = _finite_array('R', self.R, (2, 2))
        if abs(r[0, 1] - r[1, 0]) > 1e-12 * max(1.0, np.abs(r).max()):
            raise ValueError(f'R: must be symmetric, got {self.R!r}')
        if np.linalg.eigvalsh(r).min() <= 0.0:
            raise ValueError(f'R: must be positive definite, got {self.R!r}')
        _check_positive(self, ('clutter_rate',), allow_zero=True)
        _check_positive(self, ('fov_radius',))

    @property
    def R_matrix(self) -> np.ndarray:
        """``R_0`` as a (2, 2) array."""
        return np.array(self.R, dtype=float)


@dataclass(frozen=True)
class RobotsConfig:
    """Robot bodies (see :mod:`sim_world.robots`).

    Attributes
    ----------
    box_min, box_max : tuple of 3 floats
        Robot bounding box ``[x, y, z]`` [m].
    max_speed : float
        Largest distance a robot flies in one step [m/step].
    initial_spacing : float
        Lattice spacing of the initial snake formation [m]; must lie in
        ``[formation.d_safe, formation.d_comm]``.
    altitude : float
        Altitude of the initial formation [m].
    """

    box_min: Tuple[float, float, float] = (-50.0, -50.0, 0.0)
    box_max: Tuple[float, float, float] = (50.0, 100.0, 100.0)
    max_speed: float = 5.0
    initial_spacing: float = 20.0
    altitude: float = 20.0

    def __post_init__(self) -> None:
        _check_box('box_min', self.box_min, self.box_max, 3, strict=False)
        _check_positive(self, ('max_speed', 'initial_spacing'))
        if not (np.isfinite(self.altitude) and self.box_min[2] <= self.altitude <= self.box_max[2]):
            raise ValueError(f'altitude: must lie in the box z range [{self.box_min[2]}, {self.box_max[2]}], '
                             f'got {self.altitude!r}')


@dataclass(frozen=True)
class DegradationConfig:
    """Sensor-degradation schedule (see :mod:`sim_world.degradation`).

    Attributes
    ----------
    mode : {'none', 'every', 'list'}
        No events; a uniformly random robot at steps ``every, 2 every, ...``; or ``events``.
    every : int
        Period ``f`` [steps] of mode ``'every'`` (>= 1).
    events : tuple of (step, robot) pairs
        Explicit events of mode ``'list'`` (step >= 0, robot >= 0; the robot index is checked
        against the team size when the world is built).
    magnitude : float
        Scale [m^2] of the random positive-definite matrix added to ``R``: its eigenvalues are
        drawn uniformly from ``[0.5, 1.5] * magnitude``.
    """

    mode: str = 'every'
    every: int = 25
    events: Tuple[Tuple[int, int], ...] = ()
    magnitude: float = 5.0

    def __post_init__(self) -> None:
        if self.mode not in DEGRADATION_MODES:
            raise ValueError(f'mode: expected one of {DEGRADATION_MODES}, got {self.mode!r}')
        if isinstance(self.every, bool) or not isinstance(self.every, (int, np.integer)) or self.every < 1:
            raise ValueError(f'every: must be an integer >= 1, got {self.every!r}')
        for i, ev in enumerate(self.events):
            if (len(ev) != 2 or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in ev)
                    or ev[0] < 0 or ev[1] < 0):
                raise ValueError(f'events: entry {i} must be [step >= 0, robot >= 0] integers, got {ev!r}')
        _check_positive(self, ('magnitude',))


@dataclass(frozen=True)
class MetricsConfig:
    """Evaluation settings.

    Attributes
    ----------
    ospa_c, ospa_p : float
        OSPA cut-off ``c`` [m] and order ``p`` (paper: 5 and 1).
    region : {'team_fov', 'all'}
        Evaluate only inside the union of the robots' FOV discs, or over the whole box.
    """

    ospa_c: float = 5.0
    ospa_p: float = 1.0
    region: str = 'team_fov'

    def __post_init__(self) -> None:
        _check_positive(self, ('ospa_c',))
        if not (np.isfinite(self.ospa_p) and self.ospa_p >= 1.0):
            raise ValueError(f'ospa_p: must be >= 1, got {self.ospa_p!r}')
        if self.region not in METRIC_REGIONS:
            raise ValueError(f'region: expected one of {METRIC_REGIONS}, got {self.region!r}')


@dataclass(frozen=True)
class FaultsConfig:
    """Communication faults injected into the team (see :mod:`tracker_node.packet_drop`).

    Attributes
    ----------
    drop_rate : float
        Probability ``P`` in ``[0, 1]`` that a tracker drops its T-GC packet of a consensus
        round at the sender (for every receiver), decided by the seeded rule keyed by
        ``(seed, step, round, sender)``; receivers fuse the round without it (renormalising).
    """

    drop_rate: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.drop_rate) and 0.0 <= self.drop_rate <= 1.0):
            raise ValueError(f'drop_rate: must be a probability in [0, 1], got {self.drop_rate!r}')


FAILURE_MODES = ('none', 'list', 'every')

#: First entropy word of the stream that picks the robots of failure mode 'every'.
_FAILURE_STREAM = 0x524F_424F_544C_4F53  # 'ROBOTLOS' in ASCII


@dataclass(frozen=True)
class FailuresConfig:
    """Scheduled robot losses: a lost robot takes no part in the team from its loss step on.

    Attributes
    ----------
    mode : {'none', 'list', 'every'}
        No losses; the explicit ``events``; or a robot drawn uniformly from those still in the
        team at steps ``every, 2 every, ...`` while more than one remains.
    events : tuple of (step, robot) pairs
        Losses of mode ``'list'``: robot ``robot`` is lost from step ``step`` (>= 1) on. A robot
        is lost at most once and one robot at least stays (both checked against the team size
        by :meth:`schedule`).
    every : int
        Period ``F`` [steps] of mode ``'every'`` (>= 1).
    """

    mode: str = 'none'
    events: Tuple[Tuple[int, int], ...] = ()
    every: int = 50

    def __post_init__(self) -> None:
        if self.mode not in FAILURE_MODES:
            raise ValueError(f'mode: expected one of {FAILURE_MODES}, got {self.mode!r}')
        if isinstance(self.every, bool) or not isinstance(self.every, (int, np.integer)) or self.every < 1:
            raise ValueError(f'every: must be an integer >= 1, got {self.every!r}')
        for i, ev in enumerate(self.events):
            if (len(ev) != 2 or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in ev)
                    or ev[0] < 1 or ev[1] < 0):
                raise ValueError(f'events: entry {i} must be [step >= 1, robot >= 0] integers, got {ev!r}')

    def schedule(self, n: int, seed: int, steps: int) -> list:
        """The losses of a run of ``steps`` steps of a team of ``n``: ``[(step, robot), ...]``,
        ordered by step, then robot.

        Mode ``'every'`` draws its robots from a stream of its own (seeded by ``seed``), so the
        world's streams do not change.

        Raises
        ------
        ValueError
            For a robot outside ``0 .. n-1``, a robot lost twice, or a list that loses every robot.
        """
        if self.mode == 'none':
            return []
        if self.mode == 'list':
            out, seen = [], set()
            for step, robot in sorted((int(k), int(r)) for k, r in self.events):
                if robot >= n:
                    raise ValueError(f'failures.events: robot {robot} is outside a team of {n}')
                if robot in seen:
                    raise ValueError(f'failures.events: robot {robot} is lost twice')
                seen.add(robot)
                if step < steps:
                    out.append((step, robot))
            if len(seen) >= n:
                raise ValueError(f'failures.events: every robot of the team of {n} is lost; one must stay')
            return out
        rng = np.random.default_rng([_FAILURE_STREAM, int(seed)])
        remaining, out = list(range(n)), []
        for step in range(self.every, steps, self.every):
            if len(remaining) <= 1:
                break
            out.append((step, remaining.pop(int(rng.integers(len(remaining))))))
        return out


#: The node timeout of a team whose scenario leaves ``team.node_timeout_s`` unset [s].
DEFAULT_NODE_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class TeamConfig:
    """Liveness of the team's nodes in a ROS run (the headless engine has no nodes to lose).

    Attributes
    ----------
    node_timeout_s : float or None
        How long the world waits at a step for a robot's estimate and done marker (or the base
        station's done marker) before it checks the node's liveness [s]; the nodes' done
        publishers assert DDS liveliness with this lease. A node that missed the wait and whose
        liveliness has lapsed is declared lost (a robot) or down (the base station). It must be
        shorter than the run's ``step_timeout_s`` (:meth:`node_timeout`). None: the default,
        :data:`DEFAULT_NODE_TIMEOUT_S`, or no liveness rule when ``step_timeout_s`` is not
        longer than that (the step deadline then comes first).
    """

    node_timeout_s: Optional[float] = None

    def __post_init__(self) -> None:
        v = self.node_timeout_s
        if v is not None and not (isinstance(v, (int, float, np.integer, np.floating)) and np.isfinite(v) and v > 0):
            raise ValueError(f'node_timeout_s: must be a positive number of seconds or null, got {v!r}')

    def node_timeout(self, step_timeout_s: float) -> Optional[float]:
        """The node timeout of a run whose step timeout is ``step_timeout_s`` [s]; None = no liveness rule.

        Raises
        ------
        ValueError
            If ``node_timeout_s`` is set and not shorter than ``step_timeout_s``.
        """
        if self.node_timeout_s is None:
            return DEFAULT_NODE_TIMEOUT_S if DEFAULT_NODE_TIMEOUT_S < step_timeout_s else None
        if not float(self.node_timeout_s) < float(step_timeout_s):
            raise ValueError(f'team.node_timeout_s: must be shorter than step_timeout_s ({step_timeout_s!r}), '
                             f'got {self.node_timeout_s!r}')
        return float(self.node_timeout_s)


WORLD_SECTIONS = ('world', 'targets', 'sensor', 'robots', 'degradation', 'metrics', 'faults', 'failures', 'team')


@dataclass(frozen=True)
class WorldScenario:
    """The world's sections together: what :class:`sim_world.world.World`, the metrics and the
    fault injection read."""

    world: WorldConfig = WorldConfig()
    targets: TargetsConfig = TargetsConfig()
    sensor: SensorConfig = SensorConfig()
    robots: RobotsConfig = RobotsConfig()
    degradation: DegradationConfig = DegradationConfig()
    metrics: MetricsConfig = MetricsConfig()
    faults: FaultsConfig = FaultsConfig()
    failures: FailuresConfig = FailuresConfig()
    team: TeamConfig = TeamConfig()

    @classmethod
    def from_dict(cls, d: Optional[Dict[str, Any]] = None) -> 'WorldScenario':
        """Build from a nested dict of sections; omitted keys take the dataclass defaults.

        Raises
        ------
        ConfigError
            On an unknown section or key, a wrong type or an invalid value.
        """
        return build_dataclass(cls, {} if d is None else d, '')

    def to_dict(self) -> Dict[str, Any]:
        """Plain nested dict of lists, floats, ints, strings and None (JSON- and YAML-able)."""
        return plain(dataclasses.asdict(self))


def load_world_file(path: str) -> Tuple[WorldScenario, Dict[str, Any]]:
    """The world's sections of a resolved scenario file, and the whole file as a dict.

    A resolved scenario names every key (``mtt_bringup`` writes one per run); its other
    sections are for the other nodes and are returned untouched. A ``preset:`` key is refused:
    resolving presets and linked keys is the bringup's job.

    Raises
    ------
    ConfigError
        Unreadable file or YAML, a ``preset`` key, or a bad world key or value.
    """
    try:
        with open(path, encoding='utf-8') as fh:
            data = yaml.safe_load(fh) or {}
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read ({exc.strerror or exc})') from None
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML ({exc})') from None
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: expected a mapping at the top level, got {data!r}')
    if 'preset' in data:
        raise ConfigError(f"{path}: preset: {data['preset']!r} is not resolved here; give a resolved scenario "
                          '(mtt_bringup.scenario.load_scenario(...).to_dict(), as start_team.py writes)')
    return WorldScenario.from_dict({k: v for k, v in data.items() if k in WORLD_SECTIONS}), data


def plain(v: Any) -> Any:
    """``v`` with tuples as lists and numpy scalars as Python ones, recursively."""
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def corner_birth_model(world: WorldConfig, targets: TargetsConfig) -> Dict[str, Any]:
    """Filter birth intensity matching :mod:`sim_world.targets`' birth process.

    One Gaussian component per corner ``c`` (order of :attr:`WorldConfig.corners`): mean
    position the mean of the folded Gaussian, ``corner + sigma sqrt(2/pi)`` inward on each
    axis; mean velocity ``speed`` along the diagonal toward the opposite corner; standard
    deviations ``(sigma, sigma, speed / 4, speed / 4)`` (the position std is the unfolded
    ``sigma``, wider than the folded ``0.6 sigma``, so the birth term covers every birth);
    weight ``birth_rate / 4`` (births are spread evenly over the corners), floored at
    ``MIN_BIRTH_WEIGHT`` because the filter needs a positive birth weight even when the
    truth has no births.

    Returns
    -------
    dict
        ``{'birth_means': ((x, y, vx, vy),) * 4, 'birth_std': (4 floats,), 'birth_weight': float}``.
    """
    corners = world.corners
    centre = corners.mean(axis=0)
    inward = np.sign(centre - corners)
    pos = corners + inward * targets.birth_spread * math.sqrt(2.0 / math.pi)
    diag = corners[[2, 3, 0, 1]] - corners
    vel = targets.speed * diag / np.linalg.norm(diag, axis=1, keepdims=True)
    means = tuple(tuple(float(v) for v in np.concatenate([p, u])) for p, u in zip(pos, vel))
    sigma, speed = float(targets.birth_spread), float(targets.speed)
    return {'birth_means': means, 'birth_std': (sigma, sigma, speed / 4.0, speed / 4.0),
            'birth_weight': max(float(targets.birth_rate) / 4.0, MIN_BIRTH_WEIGHT)}


# --- generic builder ---------------------------------------------------------------------

def _type_error(key: str, expected: str, value: Any) -> ConfigError:
    return ConfigError(f'{key}: expected {expected}, got {value!r} ({type(value).__name__})')


def _leaf_hint(default: Any) -> Any:
    """Element type suggested by a default value (for bare ``tuple`` annotations)."""
    if isinstance(default, (tuple, list)):
        for item in default:
            hint = _leaf_hint(item)
            if hint is not None:
                return hint
        return None
    if isinstance(default, bool):
        return bool
    if isinstance(default, int):
        return int
    if isinstance(default, float):
        return float
    return None


def _convert(hint: Any, value: Any, key: str, default: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Union:
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        return _convert(rest[0], value, key, default)
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        return build_dataclass(hint, value, key)
    if hint is tuple or origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise _type_error(key, 'a list', value)
        if origin is tuple and args:
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(_convert(args[0], v, f'{key}[{i}]', None) for i, v in enumerate(value))
            if len(args) != len(value):
                raise ConfigError(f'{key}: expected a list of {len(args)} items, got {value!r}')
            return tuple(_convert(a, v, f'{key}[{i}]', None) for i, (a, v) in enumerate(zip(args, value)))
        leaf = _leaf_hint(default) or float
        return tuple(_convert(tuple if isinstance(v, (list, tuple)) else leaf, v, f'{key}[{i}]', None)
                     for i, v in enumerate(value))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise _type_error(key, 'a number', value)
        return float(value)
    if hint is int:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise _type_error(key, 'an integer', value)
        return int(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise _type_error(key, 'true or false', value)
        return value
    if hint is str:
        if not isinstance(value, str):
            raise _type_error(key, 'a string', value)
        return value
    return value


def build_dataclass(cls: type, data: Any, prefix: str) -> Any:
    """Build the frozen dataclass ``cls`` from the mapping ``data``, recursively.

    Parameters
    ----------
    cls : type
        A dataclass; nested dataclass fields are built from nested mappings.
    data : mapping
        Field values; omitted fields take the dataclass default.
    prefix : str
        Dotted key of ``data`` (``''`` at the top), used in error messages.

    Raises
    ------
    ConfigError
        Unknown key, wrong type, or a ``ValueError`` raised by ``cls`` (its message is
        re-keyed with ``prefix``).
    """
    where = prefix or 'scenario'
    if not isinstance(data, dict):
        raise _type_error(where, 'a mapping', data)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields), key=str)
    if unknown:
        key = f'{prefix}.{unknown[0]}' if prefix else str(unknown[0])
        raise ConfigError(f'{key}: unknown key (value {data[unknown[0]]!r}); allowed: {", ".join(fields)}')
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        f = fields[name]
        default = f.default if f.default is not dataclasses.MISSING else None
        key = f'{prefix}.{name}' if prefix else name
        kwargs[name] = _convert(hints.get(name, type(default)), value, key, default)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        head = msg.split(':', 1)[0]
        if prefix and (head in fields or all(h in fields for h in head.split('/'))):
            raise ConfigError(f'{prefix}.{msg}') from None
        raise ConfigError(f'{where}: {msg}') from None


__all__ = ['ConfigError', 'WorldConfig', 'TargetsConfig', 'SensorConfig', 'RobotsConfig', 'DegradationConfig',
           'MetricsConfig', 'FaultsConfig', 'FailuresConfig', 'TeamConfig', 'DEFAULT_NODE_TIMEOUT_S', 'WorldScenario', 'WORLD_SECTIONS', 'build_dataclass', 'load_world_file', 'corner_birth_model', 'plain']
