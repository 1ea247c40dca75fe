"""Soak run: a long lockstep team with a sensor degradation every F steps, and its memory over time.

The team runs as :func:`mtt_bringup.orchestration.run_team` runs it (recorder on). Every
``sample_every`` steps (the orchestrator's progress hook, which follows the world's progress
file) the proportional set size (PSS, ``/proc/PID/smaps_rollup``) of each process of the team is
read: in process per node, every node's process from ``pids.json``; in-process, this process.
A sample is kept only while every process of the team is alive: when one exits, the shared
pages it mapped are split over fewer processes and the others' PSS rises with nothing leaked.

The bound (the issue's soak criterion): after the first ``warmup`` steps, the PSS of each
tracker and of the recorder grows by less than :data:`GROWTH_BOUND`,

.. math:: g = \\frac{\\max_{s \\ge w} \\mathrm{PSS}(s) - \\mathrm{PSS}(s_w)}{\\mathrm{PSS}(s_w)} < 0.1,

with :math:`s_w` the first sample at or after step :math:`w`; the peak is used, not the last
sample, so a growth that a late collection hides still counts. The world (it keeps every
step's evaluation for the summary, by design) and the base station are reported, not judged.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

#: Largest relative PSS growth after the warm-up that passes (the issue's 10 %).
GROWTH_BOUND = 0.10

#: Node kinds whose growth is judged against :data:`GROWTH_BOUND`.
JUDGED_KINDS = ('tracker', 'recorder', 'team')

#: Start-up limit of a soak run [s]: a changed kernel file is compiled again at the first import.
START_TIMEOUT_S = 300.0

#: Label of the one process of an in-process team.
IN_PROCESS_LABEL = 'team'


def parse_smaps_rollup(text: str) -> Dict[str, int]:
    """The sizes of a ``/proc/PID/smaps_rollup`` text, ``{'Rss': kib, 'Pss': kib, ...}``.

    Lines are ``Name:   1234 kB``; the header line (an address range) and lines without a
    ``kB`` size are skipped.

    Raises
    ------
    ValueError
        If the text has no ``Pss`` line (not a smaps_rollup file); the message quotes its start.
    """
    sizes: Dict[str, int] = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].endswith(':') and parts[2] == 'kB' and parts[1].isdigit():
            sizes[parts[0][:-1]] = int(parts[1])
    if 'Pss' not in sizes:
        raise ValueError(f'smaps_rollup: no Pss line in {text[:80]!r}')
    return sizes


def pss_kib(pid: int) -> Optional[int]:
    """The PSS of process ``pid`` [KiB]; None if it is gone or its smaps_rollup cannot be read."""
    try:
        return parse_smaps_rollup(Path(f'/proc/{pid}/smaps_rollup').read_text())['Pss']
    except (OSError, ValueError):
        return None


def growth(samples: Sequence[Tuple[int, int]], warmup: int) -> dict:
    """The growth of one process's PSS after step ``warmup`` (module docstring).

    Parameters
    ----------
    samples : sequence of (step, pss_kib)
        The samples in step order.
    warmup : int
        Steps whose memory is not judged (start-up, the first allocations of every buffer).

    Returns
    -------
    dict
        ``base_step``/``base_kib`` (the first sample at or after ``warmup``), ``last_kib``,
        ``max_kib`` (over the samples from the base on), ``growth`` (``(max - base) / base``)
        and ``last_growth`` (``(last - base) / base``).

    Raises
    ------
    ValueError
        If no sample is at or after ``warmup``, or the base is not positive.
    """
    after = [(int(s), int(k)) for s, k in samples if s >= warmup]
    if not after:
        last = samples[-1][0] if samples else None
        raise ValueError(f'growth: no sample at or after step {warmup} (last sample at step {last})')
    base_step, base = after[0]
    if base <= 0:
        raise ValueError(f'growth: the PSS at step {base_step} is {base} KiB, expected a positive size')
    peak, last = max(k for _, k in after), after[-1][1]
    return {'base_step': base_step, 'base_kib': base, 'last_kib': last, 'max_kib': peak,
            'growth': (peak - base) / base, 'last_growth': (last - base) / base}


def node_kind(label: str) -> str:
    """The kind of a process label of ``pids.json`` (``robot_3/tracker`` -> ``tracker``)."""
    return label.rsplit('/', 1)[-1]


@dataclass
class SoakOptions:
    """What a soak run is; :meth:`check` names a bad value by its flag."""

    robots: int = 10
    steps: int = 2000
    fault_every: int = 50
    layout: str = 'process-per-node'
    out_dir: Path = Path('out/soak')
    warmup: int = 200
    sample_every: int = 10
    seed: int = 0
    strategy: str = 'tc'

    def check(self) -> None:
        """Raise ValueError naming the flag and the value of the first bad option."""
        from mtt_bringup.cli import MAX_ROBOTS
        from mtt_bringup.orchestration import LAYOUTS

        def bad(flag: str, expected: str, value) -> ValueError:
            return ValueError(f'{flag}: expected {expected}, got {value!r}')

        for flag, value, lowest in (('--robots', self.robots, 1), ('--steps', self.steps, 1),
                                    ('--fault-every', self.fault_every, 1), ('--warmup', self.warmup, 0),
                                    ('--sample-every', self.sample_every, 1), ('--seed', self.seed, 0)):
            if isinstance(value, bool) or not isinstance(value, int) or value < lowest:
                raise bad(flag, f'an integer >= {lowest}', value)
        if self.robots > MAX_ROBOTS:
            raise bad('--robots', f'at most {MAX_ROBOTS} robots', self.robots)
        if self.layout not in LAYOUTS:
            raise bad('--layout', f"one of {', '.join(LAYOUTS)}", self.layout)
        if self.warmup + self.sample_every > self.steps:
            raise bad('--steps', f'at least --warmup + --sample-every = {self.warmup + self.sample_every} steps '
                                 '(a sample after the warm-up)', self.steps)
        if self.fault_every > self.steps:
            raise bad('--fault-every', f'at most --steps ({self.steps}) steps (a fault in the run)', self.fault_every)


@dataclass
class Sampler:
    """The orchestrator's progress hook: the PSS of every process at every ``every``-th step.

    ``pids`` gives ``{label: pid}`` at the moment of the sample (``pids.json`` of the run, or
    this process in-process). :attr:`samples` is ``{label: [(step, pss_kib), ...]}``;
    :attr:`times` the wall time of each sampled step [s since the first sample].
    """

    pids: Callable[[], Dict[str, int]]
    every: int
    samples: Dict[str, List[Tuple[int, int]]] = field(default_factory=dict)
    times: List[Tuple[int, float]] = field(default_factory=list)
    _next: int = 0
    _t0: Optional[float] = None

    def __call__(self, done: int, total: int) -> None:
        if done < self._next:
            return
        pids = self.pids()
        sizes = {label: pss_kib(pid) for label, pid in pids.items()}
        if not sizes or any(v is None for v in sizes.values()):
            return      # before the team is up, or a process gone: not comparable
        now = time.monotonic()
        self._t0 = now if self._t0 is None else self._t0
        for label, kib in sizes.items():
            self.samples.setdefault(label, []).append((done, int(kib)))
        self.times.append((done, now - self._t0))
        self._next = (done // self.every + 1) * self.every


def read_pids(run_dir: Path) -> Dict[str, int]:
    """``{label: pid}`` of a process-per-node run (its ``pids.json``; empty before the trackers start)."""
    try:
        return {str(k): int(v) for k, v in json.loads((run_dir / 'pids.json').read_text()).items()}
    except (OSError, ValueError, AttributeError):
        return {}


def report(sampler: Sampler, opts: SoakOptions, summary: Optional[dict] = None, wall_s: float = 0.0) -> dict:
    """The soak's JSON: options, samples and growth per process, pass/fail per judged process."""
    processes = {}
    for label, samples in sorted(sampler.samples.items()):
        kind = node_kind(label)
        judged = kind in JUDGED_KINDS
        try:
            g: Optional[dict] = growth(samples, opts.warmup)
        except ValueError:
            g = None
        processes[label] = {'kind': kind, 'judged': judged, 'samples': [{'step': s, 'pss_kib': k} for s, k in samples],
                            'growth': g, 'pass': (g is not None and g['growth'] < GROWTH_BOUND) if judged else None}
    judged = [p for p in processes.values() if p['judged']]
    kinds = {p['kind'] for p in judged}
    complete = ('team' in kinds) if opts.layout == 'in-process' else \
        {'tracker', 'recorder'} <= kinds
    out = {'options': {'robots': opts.robots, 'steps': opts.steps, 'fault_every': opts.fault_every,
                       'layout': opts.layout, 'warmup': opts.warmup, 'sample_every': opts.sample_every,
                       'seed': opts.seed, 'strategy': opts.strategy, 'out_dir': str(opts.out_dir)},
           'bound': GROWTH_BOUND, 'wall_s': wall_s,
           'sample_times': [{'step': s, 't_s': t} for s, t in sampler.times],
           'processes': processes,
           'pass': bool(complete and judged and all(p['pass'] for p in judged))}
    if summary is not None:
        out['run'] = {k: summary.get(k) for k in ('lockstep_kept', 'mean_ospa', 'dropped_packets', 'lost_packets',
                                                   'final_epoch', 'rejected_total')}
        out['run']['reconfigurations'] = len(summary.get('reconfigurations', []))
        out['run']['late_steps'] = len(summary.get('late_steps', []))
    return out


def format_table(doc: dict) -> str:
    """A short table of :func:`report`'s result: one row per process, then the verdict."""
    warm = doc['options']['warmup']
    rows = [f"{'process':<20} {'first MiB':>9} {f'@{warm} MiB':>9} {'last MiB':>9} {'max MiB':>9} "
            f"{'growth':>7}  verdict"]
    for label, p in doc['processes'].items():
        first = p['samples'][0]['pss_kib'] / 1024 if p['samples'] else float('nan')
        g = p['growth']
        if g is None:
            cells = f"{first:9.1f} {'-':>9} {'-':>9} {'-':>9} {'-':>7}"
        else:
            cells = (f"{first:9.1f} {g['base_kib'] / 1024:9.1f} {g['last_kib'] / 1024:9.1f} "
                     f"{g['max_kib'] / 1024:9.1f} {100 * g['growth']:6.2f}%")
        verdict = 'reported' if p['pass'] is None else ('pass' if p['pass'] else 'FAIL')
        rows.append(f'{label:<20} {cells}  {verdict}')
    judged = "the team's process" if doc['options']['layout'] == 'in-process' else 'every tracker and the recorder'
    rows.append(f"{'PASS' if doc['pass'] else 'FAIL'}: {judged} below {100 * doc['bound']:.0f} % growth after "
                f"step {warm}" if doc['processes'] else 'FAIL: no sample')
    return '\n'.join(rows)


def soak_run(opts: SoakOptions):
    """The :class:`~mtt_bringup.orchestration.TeamRun` of a soak: the default preset, a
    degradation every ``fault_every`` steps, the recorder on."""
    import dataclasses

    from mtt_bringup.orchestration import TeamRun
    from mtt_bringup.scenario import load_scenario
    sc = load_scenario(None, preset='default')
    sc = dataclasses.replace(sc, degradation=dataclasses.replace(sc.degradation, mode='every', every=opts.fault_every))
    sc.failures.schedule(opts.robots, opts.seed, opts.steps)
    return TeamRun(scenario=sc, robots=opts.robots, steps=opts.steps, seed=opts.seed, strategy=opts.strategy,
                   layout=opts.layout, out_dir=Path(opts.out_dir), record=Path(opts.out_dir) / 'soak.mcap',
                   log_level='warn', start_timeout_s=START_TIMEOUT_S)


def run_soak(opts: SoakOptions, timeout_s: Optional[float] = None) -> dict:
    """Run the soak and return :func:`report`'s result (TeamError if the run fails)."""
    from mtt_bringup.orchestration import run_team
    opts.check()
    run = soak_run(opts)
    if opts.layout == 'in-process':
        own = os.getpid()
        pids: Callable[[], Dict[str, int]] = lambda: {IN_PROCESS_LABEL: own}
    else:
        pids = lambda: read_pids(run.out_dir)
    sampler = Sampler(pids, opts.sample_every)
    start = time.monotonic()
    summary = run_team(run, progress=sampler, timeout_s=timeout_s)
    return report(sampler, opts, summary, time.monotonic() - start)
