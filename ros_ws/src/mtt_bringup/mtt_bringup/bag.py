"""Reading an MCAP recording of a run: topics, summary, decisions, configurations, metrics.

:func:`load` decodes a recording made by a ROS run or by the headless engine into a
:class:`Run` (the two differ only in :attr:`Run.runner`); the functions below it answer
questions about it (which robots were degraded at a step, which steps the views of a
reconfiguration show, the OSPA and cardinality series).
:mod:`mtt_bringup.bag_plots` draws them; ``scripts/inspect_bag.py`` prints and plots them.
A missing file or one that is not a readable MCAP raises :class:`BagError`.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(Exception):
    """The file cannot be inspected (reported without a traceback, exit code 2)."""


@dataclass
class TopicStats:
    type_name: str
    count: int = 0
    first_ns: Optional[int] = None
    last_ns: Optional[int] = None

    def add(self, t: int) -> None:
        self.count += 1
        self.first_ns = t if self.first_ns is None else min(self.first_ns, t)
        self.last_ns = t if self.last_ns is None else max(self.last_ns, t)

    @property
    def rate_hz(self) -> Optional[float]:
        """Messages per second of sim time (``(count - 1) / span``), None for a zero span."""
        if self.count < 2 or self.last_ns == self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class Run:
    """What a recording holds, decoded with :mod:`mtt_msgs_py.convert`."""

    stats: Dict[str, TopicStats] = field(default_factory=dict)
    summary: Optional[dict] = None
    #: Who recorded the run: the ``summary`` metadata's ``runner`` (``headless``, ``ros-<layout>``).
    runner: Optional[str] = None
    decisions: List[tuple] = field(default_factory=list)     # (log time ns, record)
    truth: Dict[int, object] = field(default_factory=dict)   # step -> TruthSnapshot
    poses: Dict[int, np.ndarray] = field(default_factory=dict)
    robot_pose: Dict[int, Dict[int, np.ndarray]] = field(default_factory=lambda: defaultdict(dict))
    estimates: Dict[int, Dict[int, object]] = field(default_factory=lambda: defaultdict(dict))
    metrics: Dict[int, object] = field(default_factory=dict)   # step -> convert.StepMetrics of /metrics
    configurations: Dict[int, object] = field(default_factory=dict)   # epoch -> Configuration
    waypoints: Dict[int, np.ndarray] = field(default_factory=dict)    # epoch -> (n, 3)
    degraded: Dict[int, set] = field(default_factory=lambda: defaultdict(set))
    fov_radius: Dict[int, float] = field(default_factory=dict)
    dropped: int = 0
    n: int = 0


def _check_file(path: Path) -> None:
    if not path.exists():
        raise BagError(f'{path}: no such file')
    if not path.is_file():
        raise BagError(f'{path}: not a file')
    with open(path, 'rb') as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise BagError(f'{path}: not an MCAP file (bad magic bytes)')


def _team_size(channels) -> int:
    from mtt_msgs_py import topics
    robots = set()
    for ch in channels:
        parts = ch.topic.split('/')
        if len(parts) == 3:
            try:
                robots.add(topics.robot_index(parts[1]))
            except ValueError:
                pass
    return max(robots) + 1 if robots else 0


def load(path: Path, decode: bool = True) -> Run:
    """Read the recording (stats always; decoded domain objects when ``decode``)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    from mtt_msgs_py import convert as cv
    from mtt_msgs_py import topics
    from mtt_msgs_py.errors import DecodeError
    from mtt_recorder.mcap_recorder import read_runner, read_summary
    from mtt_recorder.recorder_ros import message_class

    _check_file(path)
    run = Run()
    try:
        with open(path, 'rb') as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            channels = list(summary.channels.values()) if summary is not None else []
            n = run.n = _team_size(channels)
            classes: Dict[str, type] = {}
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                name = schema.name if schema is not None else '?'
                st = run.stats.setdefault(channel.topic, TopicStats(name))
                st.add(message.log_time)
                if not decode:
                    continue
                topic = channel.topic
                wanted = (topic in (topics.TRUTH, topics.ROBOT_POSES, topics.CONFIGURATION, topics.DECISION,
                                    topics.DIAGNOSTICS, topics.WAYPOINTS, topics.METRICS)
                          or topic.endswith('/' + topics.ESTIMATE) or topic.endswith('/' + topics.MEASUREMENTS)
                          or topic.endswith('/' + topics.POSE))
                if not wanted or n == 0:
                    continue
                try:
                    cls = classes.get(name) or classes.setdefault(name, message_class(name))
                    msg = deserialize_message(message.data, cls)
                    if topic == topics.TRUTH:
                        t = cv.truth_from_msg(msg)
                        run.truth[t.step] = t
                    elif topic == topics.ROBOT_POSES:
                        rp = cv.robot_poses_from_msg(msg, n)
                        run.poses[rp.step] = rp.positions
                    elif topic == topics.CONFIGURATION:
                        c = cv.configuration_from_msg(msg, n)
                        run.configurations[c.epoch] = c
                    elif topic == topics.WAYPOINTS:
                        w = cv.waypoints_from_msg(msg, n)
                        run.waypoints[w.epoch] = w.positions
                    elif topic == topics.METRICS:
                        m = cv.metrics_from_msg(msg, n)
                        run.metrics[m.step] = m
                    elif topic == topics.DECISION:
                        run.decisions.append((message.log_time, cv.decision_from_msg(msg)))
                    elif topic == topics.DIAGNOSTICS:
                        for status in msg.status:
                            if status.level != b'\x00' and status.name.endswith(cv.SENSOR_QUALITY_SUFFIX):
                                run.degraded[cv.time_to_step(msg.header.stamp)].add(
                                    topics.robot_index(status.name.split('/')[0]))
                    elif topic.endswith('/' + topics.ESTIMATE):
                        e = cv.estimate_from_msg(msg, n)
                        run.estimates[e.step][e.robot] = e
                    elif topic.endswith('/' + topics.MEASUREMENTS):
                        m = cv.measurements_from_msg(msg, n)
                        run.fov_radius[m.robot] = m.fov_radius
                    elif topic.endswith('/' + topics.POSE):
                        step, pos = cv.pose_from_msg(msg)
                        run.robot_pose[step][topics.robot_index(topic.split('/')[1])] = pos
                except (DecodeError, ValueError, TypeError):
                    run.dropped += 1
        run.summary = read_summary(path)
        run.runner = read_runner(path)
    except BagError:
        raise
    except (McapError, OSError, EOFError, json.JSONDecodeError, KeyError, ValueError, AssertionError) as exc:
        raise BagError(f'{path}: cannot read the MCAP file ({type(exc).__name__}: {exc}); if its recorder '
                       f'was killed, inspect_bag.py --recover {path} OUT writes a readable copy') from None
    # Robot positions from per-robot poses where the team array is missing.
    for step, by_robot in run.robot_pose.items():
        if step not in run.poses and n and len(by_robot) == n:
            run.poses[step] = np.array([by_robot[i] for i in range(n)])
    return run


# ------------------------------------------------------------------------------------------ text


def format_topics(run: Run) -> str:
    rows = [('topic', 'type', 'count', 'rate [Hz sim]')]
    for topic in sorted(run.stats):
        st = run.stats[topic]
        rate = st.rate_hz
        rows.append((topic, st.type_name, str(st.count), f'{rate:.3f}' if rate is not None else '-'))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ['  '.join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
             for r in rows]
    total = sum(s.count for s in run.stats.values())
    lines.append(f'{len(run.stats)} topics, {total} messages')
    lines.append(f'recorded by: {run.runner or "unknown (no runner in the metadata)"}')
    return '\n'.join(lines)


def format_summary(summary: Optional[dict]) -> str:
    if summary is None:
        return 'summary: none recorded'
    try:
        from sim_world.run_summary import format_summary as fmt
        return 'summary:\n' + fmt(summary)
    except Exception:  # noqa: BLE001 - a summary of another shape: print its scalars
        pass
    lines = ['summary:']
    for k, v in summary.items():
        if isinstance(v, (list, dict)):
            lines.append(f'  {k}: {type(v).__name__} of {len(v)}')
        else:
            lines.append(f'  {k}: {v}')
    return '\n'.join(lines)


def _shape(value) -> Optional[tuple]:
    """Shape of a rectangular nested list of numbers, else None."""
    if not isinstance(value, list):
        return () if isinstance(value, (int, float)) and not isinstance(value, bool) else None
    if not value:
        return (0,)
    inner = [_shape(v) for v in value]
    if inner[0] is None or any(x != inner[0] for x in inner):
        return None
    return (len(value),) + inner[0]


def abbreviate(record: dict, max_numbers: int = 16) -> dict:
    """``record`` with numeric arrays of more than ``max_numbers`` entries shown as their shape."""
    out = {}
    for k, v in record.items():
        shape = _shape(v)
        if shape and int(np.prod(shape)) > max_numbers:
            out[k] = f'<array {"x".join(map(str, shape))}>'
        elif isinstance(v, dict):
            out[k] = abbreviate(v, max_numbers)
        else:
            out[k] = v
    return out


def format_decisions(run: Run, full: bool = False) -> str:
    if not run.decisions:
        return 'decision log: empty'
    lines = [f'decision log ({len(run.decisions)} entries):']
    for t, rec in run.decisions:
        lines.append(f'  t={t * 1e-9:.3f} s  ' + json.dumps(rec if full else abbreviate(rec), sort_keys=True))
    return '\n'.join(lines)


def degraded_at(run: Run, step: int) -> set:
    """Robots whose sensor is degraded at ``step``: WARN diagnostics of that step, and every robot
    named degraded (summary ``degradations``, decision records) at or before it."""
    bad = set(run.degraded.get(step, set()))
    events = []
    if isinstance(run.summary, dict):
        events += [e for e in run.summary.get('degradations', []) if isinstance(e, dict)]
    events += [rec for _, rec in run.decisions]
    for e in events:
        try:
            if int(e['step']) <= step:
                bad.add(int(e['robot']))
                bad.update(int(r) for r in e.get('also_degraded', []) or [])
        except (KeyError, TypeError, ValueError):
            continue
    return bad


def degradation_steps(run: Run) -> List[int]:
    """Steps at which some robot's sensor degraded: summary, decisions and WARN diagnostics."""
    steps = set()
    summary = run.summary if isinstance(run.summary, dict) else {}
    events = [e for e in summary.get('degradations', []) if isinstance(e, dict)]
    for e in events + [rec for _, rec in run.decisions]:
        try:
            steps.add(int(e['step']))
        except (KeyError, TypeError, ValueError):
            continue
    seen: set = set()
    for step in sorted(run.degraded):
        if run.degraded[step] - seen:
            steps.add(step)
        seen |= run.degraded[step]
    return sorted(steps)


def view_steps(run: Run, epoch: int, last: int) -> tuple:
    """(before, after) steps of the views of the reconfiguration to ``epoch``.

    Before: the decision step (the last of the old configuration). After: the last step before
    anything changes again (the next degradation or configuration, or the end of the run), so
    the robots have flown as far toward the new formation as they will and no later
    degradation shows yet.
    """
    start = run.configurations[epoch].start_step
    later = [run.configurations[x].start_step - 1 for x in run.configurations if x > epoch]
    later += [d - 1 for d in degradation_steps(run) if d >= start]
    return max(start - 1, 0), max(min([last] + later), start)


def config_at(run: Run, step: int):
    """The configuration in force at ``step`` (None before the first one)."""
    best = None
    for c in run.configurations.values():
        if c.start_step <= step and (best is None or c.epoch > best.epoch):
            best = c
    return best


@dataclass(frozen=True)
class MetricSeries:
    """The per-step metrics of a run, as :func:`metric_series` finds them.

    Attributes
    ----------
    steps : ndarray of int, shape (s,)
        The steps.
    ospa : ndarray, shape (s, n)
        Each robot's OSPA [m], computed in :attr:`region`.
    cardinality : ndarray, shape (s, n)
        Each robot's cardinality estimate: its PHD's mass, which estimates the targets in the
        whole box, seen or not.
    truth_total : ndarray, shape (s,)
        True targets in the whole box, what the cardinality estimates (NaN at a step whose
        truth was not recorded).
    truth_in_region : ndarray, shape (s,), or None
        True targets in the evaluation region, what the OSPA is computed against; None when the
        region is the whole box.
    region : str or None
        The evaluation region: ``'team_fov'`` (the union of the robots' FOV discs), ``'all'``
        (the whole box), or None when the recording does not say.
    source : str
        Where the series come from: ``'summary'``, the ``/metrics`` topic or ``'recomputed ...'``.
    """

    steps: np.ndarray
    ospa: np.ndarray
    cardinality: np.ndarray
    truth_total: np.ndarray
    truth_in_region: Optional[np.ndarray]
    region: Optional[str]
    source: str


def _recorded_totals(run: Run, steps) -> np.ndarray:
    """True targets in the whole box at each of ``steps``, from the recorded truth (NaN where absent)."""
    return np.array([run.truth[s].states.shape[0] if s in run.truth else np.nan for s in steps], dtype=float)


def metric_series(run: Run) -> Optional[MetricSeries]:
    """The OSPA and cardinality series from the summary, else from ``/metrics``, else recomputed
    from the truth and the estimates (over the whole box); None if the recording has none."""
    summary = run.summary if isinstance(run.summary, dict) else {}
    per_step = summary.get('per_step')
    if per_step:
        try:
            steps = np.array([int(e['step']) for e in per_step])
            ospa = np.array([e['ospa'] for e in per_step], dtype=float).reshape(len(per_step), -1)
            card = np.array([e['cardinality'] for e in per_step], dtype=float).reshape(len(per_step), -1)
            counted = np.array([e.get('truth_count', np.nan) for e in per_step], dtype=float)
            total = np.array([e['truth_total'] if 'truth_total' in e else np.nan for e in per_step], dtype=float)
            total = np.where(np.isnan(total), _recorded_totals(run, steps), total)
            region = summary.get('metric_region')
            return MetricSeries(steps, ospa, card, total, None if region == 'all' else counted, region, 'summary')
        except (KeyError, TypeError, ValueError):
            pass
    if run.metrics:
        steps = sorted(run.metrics)
        return MetricSeries(np.array(steps), np.array([run.metrics[s].ospa for s in steps], dtype=float),
                            np.array([run.metrics[s].cardinality for s in steps], dtype=float),
                            _recorded_totals(run, steps),
                            np.array([run.metrics[s].truth_count for s in steps], dtype=float), None, '/metrics')
    steps = sorted(s for s in run.truth if len(run.estimates.get(s, {})) == run.n and run.n)
    if not steps:
        return None
    from sim_world.metrics import ospa as ospa_fn
    o = np.array([[ospa_fn(run.truth[s].positions, run.estimates[s][i].positions) for i in range(run.n)]
                  for s in steps])
    c = np.array([[run.estimates[s][i].cardinality for i in range(run.n)] for s in steps])
    return MetricSeries(np.array(steps), o, c, _recorded_totals(run, steps), None, 'all',
                        'recomputed (whole box, c = 5, p = 1)')
