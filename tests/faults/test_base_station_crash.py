"""A base-station crash and restart: the station's process SIGKILLed mid-run, started again.

Process per node, n = 4, ``TeamRun.restart_base_station``. A degradation at step 4 gives
configuration epoch 1; the station is killed once ``KILL_AT`` steps are done; degradations
follow at every step from ``KILL_AT`` up to step 16 (so the step an outage is declared at holds
one), then every 6 steps. The rule (``team.node_timeout_s`` = T): the world waits T for the
station's done marker, then, its done writer's liveliness having lapsed, declares it down and
stops waiting for it; it republishes the configuration in force (a latched sample dies with its
writer). The orchestrator starts a new station with ``resume``; it takes that configuration and
the world waits for it again from its first done marker. Checked:

* the run ends normally (every step, no step forced at the step deadline, no robot lost) and
  the orchestrator says it restarted the station;
* one outage, from the step in progress at the kill (or the next) to a later step;
* while the station is down the team keeps the epoch in force: the degradations of those steps give no
  decision;
* the restarted station resumed from the epoch in force at the kill (its log: epoch 1, or a later
  one if the station decided a step from ``KILL_AT`` on before the kill reached it), and a
  decision after the restart has that ``previous_epoch`` and the next epoch, never an epoch twice;
* no process of the run and no Fast DDS segment nobody holds is left.
"""

from __future__ import annotations

import dataclasses
import json
import os

import pytest

from mtt_bringup.orchestration import TeamRun
from sim_world.config import TeamConfig

TIMEOUT_S = 240
# a restarted station needs about 4-9 s (interpreter, solver and formation imports, discovery)
# while the team goes on at about 0.15 s a step: 120 steps leave it time to come back
N, STEPS, SEED = 4, 120, 5
KILL_AT = 8
NODE_TIMEOUT_S = 3.0
# one degradation a step from the kill, so the step an outage is declared at holds one, then every 6 steps
DEGRADATIONS = [(4, 1)] + [(k, k % N) for k in range(KILL_AT, 17)] + [(k, k // 6 % N) for k in range(22, STEPS, 6)]


def test_a_killed_base_station_is_restarted_and_resumes_from_the_configuration_in_force(
        domain_id, make_scenario, tmp_path, capfd, run_with_kill, leaked_shm):
    sc = dataclasses.replace(make_scenario(DEGRADATIONS), team=TeamConfig(node_timeout_s=NODE_TIMEOUT_S))
    run = TeamRun(scenario=sc, robots=N, steps=STEPS, seed=SEED, strategy='greedy', layout='process-per-node',
                  out_dir=tmp_path / 'run', domain_id=domain_id, restart_base_station=True)
    shm_before = set(os.listdir('/dev/shm'))
    summary, log, wall = run_with_kill(run, 'base_station', KILL_AT, TIMEOUT_S)
    err = capfd.readouterr().err
    assert 'killed' in log, log
    k_kill = log['killed'][1]
    # the run ended normally, without a lost robot or a forced step
    rows = summary['per_step']
    assert len(rows) == STEPS and summary['losses'] == [] and summary['late_steps'] == []
    assert all(v is not None for row in rows for v in row['ospa'])
    assert 'base_station was killed by SIGKILL' in err and 'restarted' in err, err
    # one outage, declared at the step in progress at the kill (or the next)
    [outage] = summary['base_station_outages']
    down, up = outage['from_step'], outage['to_step']
    assert k_kill <= down <= k_kill + 1 and up is not None and up > down, (k_kill, outage)
    world_log = (run.out_dir / 'log' / 'world.log').read_text(errors='replace')
    assert f'step {down}: the base station is down' in world_log
    # before the crash: the degradation at step 4 gave epoch 1; the station decided no step it
    # had not finished before the kill (the kill lands a step or two after KILL_AT on a fast team)
    decisions = summary['reconfigurations']
    before = [d for d in decisions if d['step'] < down]
    assert [(d['step'], d['epoch']) for d in before if d['step'] < KILL_AT] == [(4, 1)]
    assert all(d['step'] < k_kill for d in before), (before, k_kill)
    in_force = max(d['epoch'] for d in before)
    assert f'holding configuration epoch {in_force}' in world_log
    # while down, the team kept that epoch: degradations in the outage, and no decision for them
    degraded = [g['step'] for g in summary['degradations']]
    assert any(down <= k < up for k in degraded), (degraded, outage)
    assert not [d for d in decisions if down <= d['step'] < up]
    # the restarted station resumed from the epoch in force and decided with the next epoch
    station_log = (run.out_dir / 'log' / 'base_station.restart1.log').read_text(errors='replace')
    assert f'resumed from configuration epoch {in_force}' in station_log, station_log[-2000:]
    after = [d for d in decisions if d['step'] >= up]
    assert all(d['previous_epoch'] >= in_force for d in after), after
    changed = [d for d in after if d['epoch'] != d['previous_epoch']]   # a decision may keep the graph
    assert changed, (decisions, outage, degraded)
    assert (changed[0]['previous_epoch'], changed[0]['epoch']) == (in_force, in_force + 1)
    epochs = [d['epoch'] for d in decisions if d['epoch'] != d['previous_epoch']]
    assert epochs == list(range(1, len(epochs) + 1))     # no epoch published twice
    # nothing left behind
    for pid in json.loads((run.out_dir / 'pids.json').read_text()).values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert not leaked_shm(shm_before)
    print(f'killed at {k_kill} steps done; down {down}..{up}; decisions '
          f'{[(d["step"], d["epoch"]) for d in decisions]}; wall {wall:.1f} s')
