#!/usr/bin/env python3
"""Benchmark the full system: steps per second in lockstep, per layout and team size.

For each n (default 5, 10, 30) and filter kernel (``--kernels``, default the scenario's) it runs
the same scenario (``--preset``, default ``default``; one degradation unless --no-faults,
strategy tc + gmf, recorder on) headless (scripts/simulate.py's engine), in-process (every node
on one executor) and process-per-node (``--layouts``, default all three), each in a fresh Python
process, and reports:

* ``steps_per_s``: steps / wall time from the first step to the last (start-up excluded);
* ``startup_s`` (ROS layouts): from the orchestrator's start to the world's first step [s]
  (imports, DDS discovery, the ready barrier); ``None`` headless;
* ``pss_mib_per_robot``: proportional set size per robot [MiB] -- for process-per-node the
  largest PSS of a tracker process seen while all n trackers run (sampled every ``PSS_PERIOD_S``),
  otherwise the PSS of the whole process divided by n;
* ``ratio_vs_headless``: steps_per_s / the headless engine's in the same run (same n and kernel;
  ``None`` when the headless layout is not run);
* ``preset``, ``kernel`` (``FilterParams.kernel``: ``numpy`` or ``compiled``) and
  ``warmup_steps``: steps run before the timed ones (headless only; ``--warmup``, e.g. 40 on the
  paper preset, whose box fills with targets over its first 40 steps);
* ``ratio_vs_numpy``: steps_per_s / the numpy kernel's for the same layout and n, when both
  kernels are run (``None`` otherwise);
* ``cpu_steps_per_s`` (headless only): steps / the process's CPU time over the timed steps, which
  other load on the machine changes less than the wall time; ``cpu_ratio_vs_numpy`` is its ratio
  to the numpy kernel's, as ``ratio_vs_numpy``;
* ``cpu_s_per_step``: CPU seconds (user + system, every core) the run's processes spent per timed
  step: headless the process itself; in-process the process; process per node every node's
  process and the orchestrator's, from ``/proc/<pid>/stat`` sampled every ``CPU_PERIOD_S`` and
  interpolated to the first and last step. ``cpu_share`` is that CPU over the timed wall time and
  the machine's cores (1.0: every core busy the whole time);
* ``reconfiguration_s``: base-station time spent in configuration generation and formation
  synthesis (the summary's ``solve_s + formation_s``, summed over reconfigurations);
* ``steps_per_s_without_reconfiguration``: steps / (wall time - ``reconfiguration_s``), the
  streaming rate of the filter, the L rounds and the recorder alone. In lockstep the team waits
  for the base station, so one reconfiguration (seconds at n = 30) weighs on a short run;
* ``threads`` (headless only, ``--threads T [T ...]``, one row each): the threads the trackers
  run on (:class:`mtt_bringup.engine.HeadlessTeam`); ``None`` for the ROS layouts, whose
  ``ratio_vs_headless`` is against the first count;
* ``cpu_policy`` (process per node only, ``--cpu-policies P [P ...]``, one row each): the nodes'
  CPU scheduling policy (``TeamRun.cpu_policy``: ``batch``, the default, or ``normal``);
  ``None`` for the other layouts, which run in one process under the benchmark's own policy.

A ROS run that breaks lockstep (a step advanced at its deadline, a packet fused without) or
does not finish within ``--run-timeout`` gives no row: the benchmark stops with exit code 1
and says which run failed and why, since its rate would not be the system's.

Example::

    python scripts/bench_team.py --json out/bench_team.json [--sizes 5 10 30] [--steps 20]
    python scripts/bench_team.py --json out/paper.json --preset paper --no-faults --layouts headless \
        --kernels numpy compiled --warmup 40 --steps 60
"""

from __future__ import annotations

from mtt_bringup import blas_threads

blas_threads.pin()  # before numpy loads: the same BLAS threading in every layout

import os

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Optional

import numpy as np

from mtt_bringup.cpu_policy import POLICIES
from tracker_node import fusion_rules

LAYOUTS = ('headless', 'in-process', 'process-per-node')
PRESETS = ('default', 'paper')
KERNELS = ('numpy', 'compiled')


def pss_kib(pid: int) -> int:
    """Proportional set size of process ``pid`` [KiB] (0 if it is gone)."""
    try:
        for line in Path(f'/proc/{pid}/smaps_rollup').read_text().splitlines():
            if line.startswith('Pss:'):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def process_cpu_s(pid: int) -> Optional[float]:
    """User + system CPU time of process ``pid``, every thread [s]; None if it is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    # the command name (field 2) may hold spaces: the fields after it follow the last ')'
    fields = text[text.rindex(')') + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class CpuMeter:
    """The CPU time a set of processes has spent, sampled in time (:meth:`sample`).

    Each process counts with its last value seen, so one that exits keeps what it spent.
    """

    def __init__(self) -> None:
        self._last: dict = {}
        #: (unix time, total CPU [s]) per sample, in time order
        self.samples: list = []

    def sample(self, pids) -> None:
        now = time.time()
        for pid in pids:
            cpu = process_cpu_s(pid)
            if cpu is not None:
                self._last[pid] = cpu
        self.samples.append((now, sum(self._last.values())))

    def between(self, t0: float, t1: float) -> Optional[float]:
        """CPU spent from unix time ``t0`` to ``t1``, interpolated between samples; None if the
        samples do not cover both."""
        if len(self.samples) < 2 or not self.samples[0][0] <= t0 <= t1 <= self.samples[-1][0]:
            return None
        times, values = zip(*self.samples)
        return float(np.interp(t1, times, values) - np.interp(t0, times, values))


def run_pids(run_dir: Path) -> dict:
    """``{node name: pid}`` of the run in ``run_dir`` (its ``pids.json``; empty before)."""
    try:
        return {name: int(pid) for name, pid in json.loads((run_dir / 'pids.json').read_text()).items()}
    except (OSError, ValueError):
        return {}


def tracker_pids(run_dir: Path) -> list:
    """PIDs of the tracker processes of the run in ``run_dir`` (empty before ``pids.json``)."""
    return [pid for name, pid in run_pids(run_dir).items() if name.endswith('/tracker')]


#: Seconds between PSS samples: reading smaps_rollup walks every page table of the process, CPU
#: taken from the team being measured.
PSS_PERIOD_S = 2.0

#: Seconds between CPU samples of the run's processes (``/proc/<pid>/stat`` is cheap to read).
CPU_PERIOD_S = 0.25

#: Default limit of one ROS run, start-up and shutdown included [s].
RUN_TIMEOUT_S = 300.0


def run_one(layout: str, n: int, steps: int, seed: int, faults: bool = True,
            timeout_s: float = RUN_TIMEOUT_S, preset: str = 'default', kernel: Optional[str] = None,
            warmup: int = 0, threads: int = 1, fusion: str = 'gmf', cpu_policy: str = 'batch') -> dict:
    """One measurement in this process (called in a fresh child by :func:`main`).

    ``kernel`` None keeps the preset's ``filter.kernel``; ``warmup`` steps and ``threads``
    (headless only) run before the timed ``steps`` and drive the trackers; ``fusion`` is the
    team's rule (:data:`tracker_node.fusion_rules.RULES`); ``cpu_policy`` the process-per-node
    nodes' scheduling policy (:data:`mtt_bringup.cpu_policy.POLICIES`).
    """
    import dataclasses

    from mtt_bringup.scenario import load_scenario
    from mtt_bringup.engine import HeadlessTeam
    from mtt_bringup.orchestration import TeamRun, run_team

    sc = load_scenario(None, preset=preset)
    if layout != 'headless':
        warmup = 0
    events = ((warmup + steps // 2, n // 2),) if faults else ()
    sc = dataclasses.replace(sc, degradation=dataclasses.replace(sc.degradation, mode='list' if faults else 'none',
                                                                    events=events))
    if kernel is not None:
        sc = dataclasses.replace(sc, filter=dataclasses.replace(sc.filter, kernel=kernel))
    info = {'preset': preset, 'kernel': sc.filter.kernel, 'warmup_steps': warmup, 'fusion': fusion,
            'threads': threads if layout == 'headless' else None,
            'cpu_policy': cpu_policy if layout == 'process-per-node' else None}
    if layout == 'headless':
        team = HeadlessTeam(sc, n, seed, fusion=fusion, strategy='tc', threads=threads)
        for _ in range(warmup):
            team.step()
        cpu = time.process_time()
        summary = team.run(steps).summary
        cpu = time.process_time() - cpu
        return (_rates(summary, steps) | {'pss_mib_per_robot': pss_kib(os.getpid()) / 1024 / n, 'startup_s': None,
                                          'cpu_steps_per_s': steps / cpu if cpu > 0 else None,
                                          'cpu_s_per_step': cpu / steps,
                                          'cpu_share': cpu / float(summary['wall_s']) / (os.cpu_count() or 1)}
                | info)
    out = Path(tempfile.mkdtemp(prefix=f'bench-{layout}-{n}-'))
    run = TeamRun(scenario=sc, robots=n, steps=steps, seed=seed, fusion=fusion, strategy='tc', layout=layout,
                  out_dir=out, record=out / 'run.mcap', start_timeout_s=min(120.0, timeout_s), step_timeout_s=120.0,
                  cpu_policy=cpu_policy)
    peak = {'kib': 0}
    stop = threading.Event()
    meter = CpuMeter()

    def sample_cpu() -> None:
        while not stop.is_set():
            meter.sample([os.getpid()] + (list(run_pids(out).values()) if layout == 'process-per-node' else []))
            stop.wait(CPU_PERIOD_S)

    def sample() -> None:
        while not stop.is_set():
            if layout == 'process-per-node':
                # only while the whole team runs: a tracker that outlives the others at shutdown
                # carries more of the shared libraries in its PSS (seen: 72 MiB against 43)
                pids = tracker_pids(out)
                sizes = [pss_kib(pid) for pid in pids]
                if len(pids) == n and all(sizes):
                    peak['kib'] = max(peak['kib'], *sizes)
            else:
                peak['kib'] = max(peak['kib'], pss_kib(os.getpid()))
            stop.wait(PSS_PERIOD_S)

    samplers = [threading.Thread(target=sample, daemon=True), threading.Thread(target=sample_cpu, daemon=True)]
    for t in samplers:
        t.start()
    launched = time.time()
    try:
        summary = run_team(run, timeout_s=timeout_s)
    finally:
        stop.set()
        for t in samplers:
            t.join()
    if not summary['lockstep_kept']:
        raise SystemExit(f"{layout} n={n} broke lockstep: {len(summary['late_steps'])} steps advanced at their "
                         f"deadline (first {summary['late_steps'][:1]}), {summary['lost_packets']} packets lost "
                         f"(first {summary['lost_packet_steps'][:1]}); run folder {out}")
    per_robot = peak['kib'] / 1024 if layout == 'process-per-node' else peak['kib'] / 1024 / n
    first = summary.get('first_step_unix')
    wall = float(summary['wall_s'])
    cpu = meter.between(first, first + wall) if first is not None else None
    return (_rates(summary, steps) | {'pss_mib_per_robot': per_robot,
                                      'startup_s': first - launched if first is not None else None,
                                      'cpu_s_per_step': cpu / steps if cpu is not None else None,
                                      'cpu_share': cpu / wall / (os.cpu_count() or 1) if cpu is not None and wall > 0
                                      else None} | info)


def _rates(summary: dict, steps: int) -> dict:
    """Steps per second with and without the base station's reconfiguration time."""
    reconf = sum(float(r.get('solve_s') or 0.0) + float(r.get('formation_s') or 0.0)
                 for r in summary.get('reconfigurations', []))
    wall = float(summary['wall_s'])
    # None if the base station's time is not inside the wall time (it overlapped the stepping)
    return {'steps_per_s': steps / wall, 'reconfiguration_s': reconf,
            'steps_per_s_without_reconfiguration': steps / (wall - reconf) if wall > reconf else None}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--json', metavar='PATH', required=True, help='write the results here')
    parser.add_argument('--sizes', type=int, nargs='+', default=[5, 10, 30], help='team sizes (default 5 10 30)')
    parser.add_argument('--steps', type=int, default=20, help='steps per run (default 20)')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--no-faults', action='store_true',
                        help='no degradation (streaming throughput only; the reconfiguration solve is '
                             'measured by bench_reconfig.py)')
    parser.add_argument('--run-timeout', type=float, default=RUN_TIMEOUT_S,
                        help=f'limit of one ROS run, start-up included [s] (default {RUN_TIMEOUT_S:g})')
    parser.add_argument('--preset', choices=PRESETS, default='default', help='scenario preset (default default)')
    parser.add_argument('--kernels', nargs='+', choices=KERNELS, default=None,
                        help="filter kernels to compare (default: the preset's filter.kernel only)")
    parser.add_argument('--layouts', nargs='+', choices=LAYOUTS, default=list(LAYOUTS),
                        help='layouts to run (default all three)')
    parser.add_argument('--warmup', type=int, default=0,
                        help='headless only: untimed steps before the timed ones (default 0)')
    parser.add_argument('--threads', type=int, nargs='+', default=[1], metavar='T',
                        help='headless only: one row per thread count of the trackers (default 1; the ROS '
                             "layouts' ratio is against the first)")
    parser.add_argument('--fusion', choices=list(fusion_rules.RULES), default='gmf',
                        help='fusion rule of the teams (default gmf)')
    parser.add_argument('--cpu-policies', nargs='+', choices=POLICIES, default=['batch'], metavar='P',
                        help='process per node: one row per CPU scheduling policy of the nodes, '
                             f"{' or '.join(POLICIES)} (default batch)")
    parser.add_argument('--one', nargs=2, metavar=('LAYOUT', 'N'), help=argparse.SUPPRESS)
    parser.add_argument('--kernel', choices=KERNELS, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.steps < 2 or any(n < 1 or n > 30 for n in args.sizes):
        parser.error('--steps must be >= 2 and --sizes within 1..30')
    if args.warmup < 0:
        parser.error(f'--warmup: expected >= 0, got {args.warmup!r}')
    if any(not 1 <= t <= 64 for t in args.threads):
        parser.error(f'--threads: expected counts in 1..64, got {args.threads!r}')
    if not 10.0 <= args.run_timeout <= 3600.0:
        parser.error(f'--run-timeout: expected 10..3600 s, got {args.run_timeout!r}')
    if args.one:
        print(json.dumps(run_one(args.one[0], int(args.one[1]), args.steps, args.seed, not args.no_faults,
                                 args.run_timeout, args.preset, args.kernel, args.warmup, args.threads[0],
                                 args.fusion, args.cpu_policies[0])))
        return 0
    results = []
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    layouts = [layout for layout in LAYOUTS if layout in args.layouts]
    kernels = [k for k in KERNELS if k in args.kernels] if args.kernels else [None]
    for n in args.sizes:
        numpy_rate, numpy_cpu_rate = {}, {}
        for kernel in kernels:
            base = None
            runs = [(layout, t, p) for layout in layouts for t in (args.threads if layout == 'headless' else [1])
                    for p in (args.cpu_policies if layout == 'process-per-node' else [args.cpu_policies[0]])]
            for layout, threads, policy in runs:
                t0 = time.perf_counter()
                cmd = [sys.executable, __file__, '--json', '-', '--steps', str(args.steps), '--seed', str(args.seed),
                       '--run-timeout', str(args.run_timeout), '--preset', args.preset,
                       '--warmup', str(args.warmup), '--threads', str(threads), '--fusion', args.fusion,
                       '--cpu-policies', policy, '--one', layout, str(n)]
                cmd += (['--kernel', kernel] if kernel else []) + (['--no-faults'] if args.no_faults else [])
                # the child's own limit plus its start-up, the headless run's import time and warm-up
                limit = args.run_timeout + 60.0 + (30.0 * args.warmup if layout == 'headless' else 0.0)
                try:
                    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=limit)
                except subprocess.TimeoutExpired as exc:
                    print(f'{layout} n={n} failed: no result within {exc.timeout:.0f} s', file=sys.stderr)
                    return 1
                if proc.returncode != 0:
                    print(f'{layout} n={n} failed:\n{proc.stderr[-2000:]}', file=sys.stderr)
                    return 1
                res = json.loads(proc.stdout.strip().splitlines()[-1])
                res.update(layout=layout, n=n, steps=args.steps, faults=not args.no_faults,
                           total_s=time.perf_counter() - t0)
                if layout == 'headless' and base is None:
                    base = res['steps_per_s']
                res['ratio_vs_headless'] = res['steps_per_s'] / base if base else None
                if res['kernel'] == 'numpy':
                    numpy_rate[layout, threads] = res['steps_per_s']
                    numpy_cpu_rate[layout, threads] = res.get('cpu_steps_per_s')
                res['ratio_vs_numpy'] = (res['steps_per_s'] / numpy_rate[layout, threads]
                                         if len(kernels) > 1 and (layout, threads) in numpy_rate else None)
                cpu_base = numpy_cpu_rate.get((layout, threads)) if len(kernels) > 1 else None
                res['cpu_ratio_vs_numpy'] = (res['cpu_steps_per_s'] / cpu_base
                                             if cpu_base and res.get('cpu_steps_per_s') else None)
                results.append(res)
                vs_numpy = f", {res['ratio_vs_numpy']:.2f}x numpy" if res['ratio_vs_numpy'] else ''
                vs_headless = f"{res['ratio_vs_headless']:.2f}x headless; " if res['ratio_vs_headless'] else ''
                name = f'{layout} x{threads}' if layout == 'headless' and len(args.threads) > 1 else layout
                name += f' {policy}' if layout == 'process-per-node' and len(args.cpu_policies) > 1 else ''
                print(f"{name:>17} n={n:>2} {res['kernel']:>8}: {res['steps_per_s']:7.2f} steps/s ({vs_headless}"
                      f"{res['steps_per_s_without_reconfiguration'] or float('nan'):.2f} without the "
                      f"{res['reconfiguration_s']:.1f} s of reconfiguration{vs_numpy}), "
                      f"{res['pss_mib_per_robot']:6.1f} MiB PSS/robot, {res['total_s']:.0f} s in all"
                      + (f", {res['cpu_s_per_step'] * 1e3:.0f} ms CPU/step ({res['cpu_share']:.0%} of the cores)"
                         if res.get('cpu_s_per_step') is not None and res.get('cpu_share') is not None else '')
                      + (f", first step after {res['startup_s']:.1f} s" if res.get('startup_s') is not None else ''),
                      flush=True)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    with open(args.json, 'w', encoding='utf-8') as fh:
        json.dump({'results': results}, fh, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
