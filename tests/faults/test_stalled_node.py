"""A stalled node: a tracker stopped (SIGSTOP) for 3 s mid-run, then continued (SIGCONT).

Process per node, n = 3 on the line 0-1-2, the middle robot stalled. The rule: a tracker waits
``round_timeout_s`` for a neighbour's packet and then fuses the round without it; the world
waits up to ``step_timeout_s`` for every live robot's estimate and done marker, and declares a
robot lost only when, ``team.node_timeout_s`` (5 s) after the step started, the robot has not
delivered and its done writer's DDS liveliness (lease 5 s) has lapsed. The 3 s stall ends
before that deadline and the writer is alive again by then, so the world holds the step until
the stalled robot finishes it and the robot rejoins at the step it was stopped in. Checked:

* no deadlock: the run finishes every step and writes its summary, and the stalled step took
  at least the stall;
* the round timeouts fired: the neighbours fused rounds of the stalled steps without the
  stalled robot's packets (``lost_packet_steps``), at no step outside the stall; or, when the
  stop fell after the robot's last packet of its step (a step of a few milliseconds makes that
  common on a fast machine), no packet was lost, lockstep held and the world only waited;
* the robot rejoined: no loss is declared, no step advanced at its deadline, and every robot
  has an estimate of every step (no null OSPA entry);
* through ``start_team.py`` the same fault gives the summary and exit code 3 when a round lost
  the stalled robot's packets (lockstep broken: the run does not equal the headless engine), 0
  when the stall fell after its last packet of a step (the world only waited), never a hang or a
  traceback.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

from mtt_bringup.orchestration import TeamRun, run_team

TIMEOUT_S = 240
N, STEPS, SEED = 3, 10, 1
STALLED, STALL_AT, STALL_S = 1, 3, 3.0
ROUND_TIMEOUT_S = 1.0


def _progress(folder: Path) -> int:
    try:
        return int((folder / 'progress').read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def _stall(folder: Path, label: str, at: int, seconds: float, log: dict, stop: threading.Event) -> None:
    """Once ``at`` steps are done, SIGSTOP the node ``label`` (``pids.json``) for ``seconds``."""
    while not stop.is_set() and _progress(folder) < at:
        time.sleep(0.01)
    if stop.is_set():
        return
    pid = json.loads((folder / 'pids.json').read_text())[label]
    os.kill(pid, signal.SIGSTOP)
    log['stopped'] = (time.monotonic(), _progress(folder))
    time.sleep(seconds)
    os.kill(pid, signal.SIGCONT)
    log['continued'] = (time.monotonic(), _progress(folder))


def _stalled_run(run: TeamRun) -> tuple:
    folder = run.out_dir
    log: dict = {}
    stop = threading.Event()
    watcher = threading.Thread(target=_stall, args=(folder, f'robot_{STALLED}/tracker', STALL_AT, STALL_S, log, stop),
                               daemon=True)
    watcher.start()
    start = time.monotonic()
    try:
        summary = run_team(run, timeout_s=TIMEOUT_S)
    finally:
        stop.set()
        watcher.join(timeout=STALL_S + 5)
    return summary, log, time.monotonic() - start


def test_a_tracker_stopped_for_3_s_rejoins_and_the_run_ends_normally(domain_id, make_scenario, tmp_path):
    run = TeamRun(scenario=make_scenario([]), robots=N, steps=STEPS, seed=SEED, layout='process-per-node',
                  out_dir=tmp_path / 'run', domain_id=domain_id, round_timeout_s=ROUND_TIMEOUT_S,
                  step_timeout_s=30.0)
    summary, log, wall = _stalled_run(run)
    assert 'stopped' in log and 'continued' in log, log
    k_stop = log['stopped'][1]              # steps finished when the tracker was stopped
    # the world held the stalled step: nothing advanced while the tracker was stopped
    assert log['continued'][1] <= k_stop + 1
    assert wall > STALL_S
    # the run ended normally: every step evaluated, the summary written
    assert len(summary['per_step']) == STEPS
    assert json.loads((run.out_dir / 'summary.json').read_text())['per_step'] == summary['per_step']
    # the robot rejoined: not declared lost, no step forced at its deadline, every estimate in
    assert summary['losses'] == []
    assert summary['late_steps'] == []
    for row in summary['per_step']:
        assert all(v is not None for v in row['ospa']), row
    # the round timeouts fired: the neighbours fused without the stalled robot, during the stall only
    lost = summary['lost_packet_steps']
    if not lost:    # stopped after its last packet of the step: the world only waited for it
        assert summary['lost_packets'] == 0 and summary['lockstep_kept'] is True
        print(f'stalled at {k_stop} steps done after its packets; wall {wall:.1f} s')
        return
    assert summary['lost_packets'] == sum(p['missed'] for p in lost)
    neighbours = {p['robot'] for p in lost if p['robot'] != STALLED}
    assert neighbours, lost
    assert neighbours <= {STALLED - 1, STALLED + 1}
    assert {p['step'] for p in lost} <= {k_stop, k_stop + 1}, (k_stop, lost)
    assert summary['lockstep_kept'] is False
    rounds = run.scenario.filter.rounds(N)
    assert all(1 <= p['missed'] <= rounds * 2 for p in lost)    # at most one packet per round and neighbour
    for name in ('robot_0_tracker', 'robot_2_tracker'):
        text = (run.out_dir / 'log' / f'{name}.log').read_text(errors='replace')
        assert f'no packet from [{STALLED}] within {ROUND_TIMEOUT_S} s; fusing without them' in text, text[-2000:]
    print(f'stalled at {k_stop} steps done; wall {wall:.1f} s; packets fused without: {lost}')


def test_start_team_with_a_stalled_tracker_writes_the_summary_and_exits_3(domain_id, make_scenario, script, tmp_path):
    import yaml
    cfg = tmp_path / 'scenario.yaml'
    cfg.write_text(yaml.safe_dump(make_scenario([]).to_dict()))
    out, summary_path = tmp_path / 'team', tmp_path / 'summary.json'
    log: dict = {}
    stop = threading.Event()
    watcher = threading.Thread(target=_stall, args=(out, f'robot_{STALLED}/tracker', STALL_AT, STALL_S, log, stop),
                               daemon=True)
    watcher.start()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    try:
        res = script('start_team.py', '--robots', str(N), '--steps', str(STEPS), '--seed', str(SEED),
                     '--config', str(cfg), '--round-timeout', str(ROUND_TIMEOUT_S), '--step-timeout', '30',
                     '--summary', str(summary_path), '--out', str(out), '--quiet', timeout=TIMEOUT_S, env=env)
    finally:
        stop.set()
        watcher.join(timeout=STALL_S + 5)
    assert 'stopped' in log and 'continued' in log, log
    assert 'Traceback' not in res.stderr
    summary = json.loads(summary_path.read_text())
    assert len(summary['per_step']) == STEPS and summary['losses'] == [] and summary['late_steps'] == []
    # a stall inside a round loses the neighbours' packets of it (exit 3); one that lands after the
    # stalled robot's last packet of a step only holds its done marker, and the world waits
    if summary['lost_packets'] > 0:
        assert res.returncode == 3, res.stdout + res.stderr
        assert 'start_team: lockstep broken: 0 steps advanced at their deadline' in res.stderr
    else:
        assert res.returncode == 0 and summary['lockstep_kept'], res.stdout + res.stderr
        assert summary['wall_s'] >= STALL_S
