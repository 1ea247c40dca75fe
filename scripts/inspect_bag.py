#!/usr/bin/env python3
"""Inspect an MCAP recording of a run: topics, run summary, decision log, and plots.

Usage::

    inspect_bag.py PATH.mcap [--plots DIR] [--full]

Prints every topic with its type, message count and rate in Hz of sim time (log time), the
run's summary (the file's ``summary`` metadata, see :mod:`mtt_msgs_py.mcap_recorder`) and the
base station's decision log (arrays of more than 16 numbers shown by their shape unless
``--full``). With ``--plots DIR`` it writes PNGs:

* ``reconfig_<e>_overhead.png``: the overhead view (robots, FOV discs, targets, estimates,
  edges) at the last step before configuration epoch ``e`` took effect, and at the last step it
  was in force (after the robots moved), side by side as in the paper's Fig. 2;
* ``reconfig_<e>_graph.png``: the communication graph and weights before and after;
* ``metrics.png``: OSPA and cardinality per robot over time (from the summary's ``per_step``,
  else recomputed from the recorded truth and estimates).

A missing file or one that is not a readable MCAP ends with a message and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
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
    decisions: List[tuple] = field(default_factory=list)     # (log time ns, record)
    truth: Dict[int, object] = field(default_factory=dict)   # step -> TruthSnapshot
    poses: Dict[int, np.ndarray] = field(default_factory=dict)
    robot_pose: Dict[int, Dict[int, np.ndarray]] = field(default_factory=lambda: defaultdict(dict))
    estimates: Dict[int, Dict[int, object]] = field(default_factory=lambda: defaultdict(dict))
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
    from mtt_msgs_py.mcap_recorder import read_summary
    from mtt_msgs_py.recorder_ros import message_class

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
                                    topics.DIAGNOSTICS, topics.WAYPOINTS)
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
    except BagError:
        raise
    except (McapError, OSError, EOFError, json.JSONDecodeError, KeyError, ValueError, AssertionError) as exc:
        raise BagError(f'{path}: cannot read the MCAP file ({type(exc).__name__}: {exc})') from None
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
    return '\n'.join(lines)


def format_summary(summary: Optional[dict]) -> str:
    if summary is None:
        return 'summary: none recorded'
    try:
        from sim_world.evaluation import format_summary as fmt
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


# ------------------------------------------------------------------------------------------ plots


def _degraded_at(run: Run, step: int) -> set:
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


def _degradation_steps(run: Run) -> List[int]:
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


def _view_steps(run: Run, epoch: int, last: int) -> tuple:
    """(before, after) steps of the views of the reconfiguration to ``epoch``.

    Before: the decision step (the last of the old configuration). After: the last step before
    anything changes again (the next degradation or configuration, or the end of the run), so
    the robots have flown as far toward the new formation as they will and no later
    degradation shows yet.
    """
    start = run.configurations[epoch].start_step
    later = [run.configurations[x].start_step - 1 for x in run.configurations if x > epoch]
    later += [d - 1 for d in _degradation_steps(run) if d >= start]
    return max(start - 1, 0), max(min([last] + later), start)


def _config_at(run: Run, step: int):
    best = None
    for c in run.configurations.values():
        if c.start_step <= step and (best is None or c.epoch > best.epoch):
            best = c
    return best


def _overhead(ax, run: Run, step: int, title: str) -> None:
    from matplotlib.patches import Circle
    pos = run.poses.get(step)
    config = _config_at(run, step)
    bad = _degraded_at(run, step)
    wp = run.waypoints.get(config.epoch) if config is not None else None
    if wp is not None and config.epoch > 0:
        ax.scatter(wp[:, 0], wp[:, 1], marker='x', s=40, c='#1a9a1a', zorder=3, label='waypoints')
    if pos is not None:
        for i, p in enumerate(pos):
            r = run.fov_radius.get(i, 20.0)
            ax.add_patch(Circle((p[0], p[1]), r, color='#8cc8ff', alpha=0.35, lw=0))
        if config is not None:
            for i, j in config.edges():
                red = i in bad or j in bad
                ax.plot([pos[i, 0], pos[j, 0]], [pos[i, 1], pos[j, 1]], '-', color='#d02020' if red else '#444444',
                        lw=1.2, zorder=2)
        colors = ['#d02020' if i in bad else '#0d2680' for i in range(len(pos))]
        ax.scatter(pos[:, 0], pos[:, 1], marker='^', s=90, c=colors, zorder=4, label='robots')
        for i, p in enumerate(pos):
            ax.annotate(str(i), (p[0], p[1]), xytext=(4, 4), textcoords='offset points', fontsize=8)
    truth = run.truth.get(step)
    if truth is not None and truth.states.shape[0]:
        ax.scatter(truth.states[:, 0], truth.states[:, 1], marker='+', s=70, c='black', zorder=5, label='targets')
    ests = run.estimates.get(step, {})
    pts = [e.positions for e in ests.values() if len(e.tgcs)]
    if pts:
        xy = np.concatenate(pts)
        ax.scatter(xy[:, 0], xy[:, 1], marker='o', s=30, facecolors='none', edgecolors='#ff8c00', zorder=3,
                   label='estimates')
    ax.set_aspect('equal', adjustable='box')
    ax.set_title(title, fontsize=10)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.legend(loc='upper right', fontsize=7)


def _graph(ax, config, bad: set, title: str) -> None:
    n = config.n
    ang = 2 * np.pi * np.arange(n) / n
    xy = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    w = config.weights
    for i, j in config.edges():
        # an edge of the graph that carries (almost) no weight is drawn dashed
        ax.plot(*zip(xy[i], xy[j]), '-' if w[i, j] > 1e-3 else '--',
                color='#d02020' if (i in bad or j in bad) else '#444444', lw=0.5 + 6 * w[i, j], zorder=1)
        mid = 0.5 * (xy[i] + xy[j])
        ax.text(mid[0], mid[1], f'{w[i, j]:.2f}', fontsize=7, ha='center', va='center',
                bbox=dict(boxstyle='round,pad=0.1', fc='white', ec='none', alpha=0.8))
    colors = ['#d02020' if i in bad else '#0d2680' for i in range(n)]
    ax.scatter(xy[:, 0], xy[:, 1], s=350, c=colors, zorder=2)
    for i in range(n):
        ax.text(xy[i, 0], xy[i, 1], f'{i}\n{w[i, i]:.2f}', color='white', fontsize=7, ha='center',
                va='center', zorder=3)
    ax.set_title(title, fontsize=10)
    ax.set_aspect('equal')
    ax.axis('off')


def _metrics(run: Run):
    """(steps, ospa (s, n), cardinality (s, n), true count (s,)) from the summary or recomputed."""
    per_step = (run.summary or {}).get('per_step') if isinstance(run.summary, dict) else None
    if per_step:
        try:
            steps = np.array([int(e['step']) for e in per_step])
            ospa = np.array([e['ospa'] for e in per_step], dtype=float).reshape(len(per_step), -1)
            card = np.array([e['cardinality'] for e in per_step], dtype=float).reshape(len(per_step), -1)
            true = np.array([e.get('truth_count', e.get('truth_total', np.nan)) for e in per_step], dtype=float)
            return steps, ospa, card, true, 'summary'
        except (KeyError, TypeError, ValueError):
            pass
    steps = sorted(s for s in run.truth if len(run.estimates.get(s, {})) == run.n and run.n)
    if not steps:
        return None
    from sim_world.metrics import ospa as ospa_fn
    o = np.array([[ospa_fn(run.truth[s].positions, run.estimates[s][i].positions) for i in range(run.n)]
                  for s in steps])
    c = np.array([[run.estimates[s][i].cardinality for i in range(run.n)] for s in steps])
    t = np.array([run.truth[s].states.shape[0] for s in steps], dtype=float)
    return np.array(steps), o, c, t, 'recomputed (whole box, c = 5, p = 1)'


def write_plots(run: Run, out: Path) -> List[Path]:
    """Write the PNGs; returns their paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    steps = sorted(run.poses)
    last = steps[-1] if steps else 0
    epochs = sorted(e for e in run.configurations if e > 0)
    for e in epochs:
        new = run.configurations[e]
        before_step, after_step = _view_steps(run, e, last)
        old = _config_at(run, before_step)
        fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), sharex=True, sharey=True)
        _overhead(axes[0], run, before_step, f'step {before_step}: before (epoch {old.epoch if old else "?"})')
        _overhead(axes[1], run, after_step, f'step {after_step}: after (epoch {e})')
        fig.suptitle(f'reconfiguration to epoch {e} (from step {new.start_step})')
        fig.tight_layout()
        p = out / f'reconfig_{e}_overhead.png'
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
        if old is not None:
            fig, axes = plt.subplots(1, 2, figsize=(10, 5))
            _graph(axes[0], old, _degraded_at(run, before_step), f'before: epoch {old.epoch}, {len(old.edges())} edges')
            _graph(axes[1], new, _degraded_at(run, after_step), f'after: epoch {e}, {len(new.edges())} edges')
            fig.suptitle('communication graph (edge labels: fusion weights; node: own weight)')
            fig.tight_layout()
            p = out / f'reconfig_{e}_graph.png'
            fig.savefig(p, dpi=110)
            plt.close(fig)
            written.append(p)
    m = _metrics(run)
    if m is not None:
        s, o, c, t, source = m
        fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
        for i in range(o.shape[1]):
            axes[0].plot(s, o[:, i], lw=1, label=f'robot {i}')
            axes[1].plot(s, c[:, i], lw=1, label=f'robot {i}')
        axes[1].plot(s, t, 'k--', lw=1.5, label='true')
        for e in epochs:
            for ax in axes:
                ax.axvline(run.configurations[e].start_step, color='grey', ls=':', lw=1)
        axes[0].set_ylabel('OSPA [m]')
        axes[1].set_ylabel('cardinality')
        axes[1].set_xlabel('step')
        axes[0].set_title(f'OSPA and cardinality per robot ({source})', fontsize=10)
        axes[0].legend(fontsize=7, ncol=4)
        axes[1].legend(fontsize=7, ncol=4)
        fig.tight_layout()
        p = out / 'metrics.png'
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('path', type=Path, help='MCAP file')
    parser.add_argument('--plots', type=Path, metavar='DIR', help='write PNG plots into DIR')
    parser.add_argument('--full', action='store_true', help='print decision records in full (no array abbreviation)')
    args = parser.parse_args(argv)
    try:
        run = load(args.path)
        print(format_topics(run))
        print()
        print(format_summary(run.summary))
        print()
        print(format_decisions(run, full=args.full))
        if run.dropped:
            print(f'\n{run.dropped} messages failed validation and were skipped')
        if args.plots is not None:
            paths = write_plots(run, args.plots)
            print('\nplots:')
            for p in paths:
                print(f'  {p}')
    except BagError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        sys.stdout = open(os.devnull, 'w')
    return 0


if __name__ == '__main__':
    sys.exit(main())
