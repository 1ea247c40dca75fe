"""An unscheduled robot loss: a tracker's process SIGKILLed from outside, detected by the world.

Process per node (in-process a node cannot be killed from outside), n = 5 on the line
0-1-2-3-4, the middle robot 2 killed once the world's progress file says ``KILL_AT`` steps are
done. The liveness rule (``team.node_timeout_s`` = T): the world waits T at a step for a
robot's estimate and done marker; a robot that missed them and whose done writer's DDS
liveliness has lapsed is declared lost from that step. Checked against what the kill implies:

* the run ends normally (every step evaluated, the summary written, no TeamError) and the
  orchestrator says the world declared the robot lost;
* ``losses`` names robot 2 with ``detected: timeout`` at the step in progress when it was
  killed, or the next one if it had already delivered that step;
* the steps from the loss on are evaluated over the remaining robots (robot 2's entries null,
  the means and the segments recomputed from the rows), the steps before over all five;
* the trackers and the base station learned it: the station reconfigured around the middle
  robot at the loss step (one reconnecting edge; the final graph has no edge at robot 2), and
  no step waited for the step deadline;
* no process of the run and no Fast DDS shared-memory segment or port nobody holds is left.

The scenario key is checked too: a bad ``team.node_timeout_s`` is refused naming key and value,
and it must be shorter than the step timeout; the ``/world/losses`` decoder refuses malformed
lists.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

from mtt_bringup.orchestration import TeamRun
from mtt_bringup.scenario import Scenario
from sim_world.config import ConfigError, TeamConfig

TIMEOUT_S = 240
N, STEPS, SEED = 5, 24, 4
VICTIM, KILL_AT = 2, 8
NODE_TIMEOUT_S = 3.0


def test_a_killed_tracker_is_declared_lost_and_the_team_goes_on_without_it(domain_id, make_scenario, tmp_path,
                                                                           capfd, run_with_kill, leaked_shm):
    sc = make_scenario([])
    sc = dataclasses.replace(sc, team=TeamConfig(node_timeout_s=NODE_TIMEOUT_S))
    run = TeamRun(scenario=sc, robots=N, steps=STEPS, seed=SEED, layout='process-per-node',
                  out_dir=tmp_path / 'run', domain_id=domain_id, step_timeout_s=60.0)
    shm_before = set(os.listdir('/dev/shm'))
    summary, log, wall = run_with_kill(run, f'robot_{VICTIM}/tracker', KILL_AT, TIMEOUT_S)
    err = capfd.readouterr().err
    assert 'killed' in log, log
    k_kill = log['killed'][1]
    # the run ended normally
    rows = summary['per_step']
    assert len(rows) == STEPS
    assert json.loads((run.out_dir / 'summary.json').read_text())['per_step'] == rows
    assert f'robot_{VICTIM}/tracker was killed by SIGKILL' in err and 'declared it lost' in err, err
    # detected by the liveness rule at the step in progress (or the next, had it delivered that one)
    [loss] = summary['losses']
    assert loss['robot'] == VICTIM and loss['detected'] == 'timeout'
    k = loss['step']
    assert k_kill <= k <= k_kill + 1, (k_kill, loss)
    world_log = (run.out_dir / 'log' / 'world.log').read_text(errors='replace')
    assert f'step {k}: robot {VICTIM} lost (timeout' in world_log
    # no step waited for the step deadline: the loss was declared well before it
    assert summary['late_steps'] == []
    # metrics: all five robots before the loss, the remaining four from it
    for row in rows:
        after = row['step'] >= k
        assert (row['ospa'][VICTIM] is None) == after, row
        assert row.get('lost', []) == ([VICTIM] if after else [])
        assert all(v is not None for i, v in enumerate(row['ospa']) if i != VICTIM)
    values = [v for row in rows for v in row['ospa'] if v is not None]
    assert summary['mean_ospa'] == pytest.approx(np.mean(values), rel=0, abs=1e-12)
    seg = summary['loss_segments']
    assert [(g['first_step'], g['last_step'], g['robots']) for g in seg] == \
        [(0, k - 1, list(range(N))), (k, STEPS - 1, [i for i in range(N) if i != VICTIM])]
    after = [v for row in rows[k:] for v in row['ospa'] if v is not None]
    assert seg[1]['mean_ospa'] == pytest.approx(np.mean(after), rel=0, abs=1e-12)
    # the base station learned it and reconfigured around the middle robot at the loss step
    at_loss = [r for r in summary['reconfigurations'] if r['lost']]
    assert [(r['step'], r['lost']) for r in at_loss] == [(k, [VICTIM])]
    assert len(at_loss[0]['reconnected']) == 1 and at_loss[0]['epoch'] == at_loss[0]['previous_epoch'] + 1
    assert summary['final_edges'] and all(VICTIM not in e for e in summary['final_edges'])
    # the neighbours learned it from /world/losses
    for j in (VICTIM - 1, VICTIM + 1):
        text = (run.out_dir / 'log' / f'robot_{j}_tracker.log').read_text(errors='replace')
        assert f'robot {VICTIM} declared lost from step {k} (timeout)' in text, text[-2000:]
    # nothing left behind
    for pid in json.loads((run.out_dir / 'pids.json').read_text()).values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert not leaked_shm(shm_before)
    print(f'killed at {k_kill} steps done; declared lost at step {k}; wall {wall:.1f} s')


# -- the scenario key and the topic's decoder ---------------------------------------------------

@pytest.mark.parametrize('value, needle', [(-1.0, 'team.node_timeout_s: must be a positive number of seconds'),
                                           (0, 'team.node_timeout_s: must be a positive number of seconds'),
                                           ('5', "team.node_timeout_s: expected a number, got '5'")])
def test_a_bad_node_timeout_is_refused_naming_key_and_value(value, needle):
    with pytest.raises(ConfigError, match=needle):
        Scenario.from_dict({'team': {'node_timeout_s': value}})


def test_the_node_timeout_must_be_shorter_than_the_step_timeout(make_scenario, tmp_path):
    sc = dataclasses.replace(make_scenario([]), team=TeamConfig(node_timeout_s=8.0))
    with pytest.raises(ValueError, match=r'team.node_timeout_s: must be shorter than step_timeout_s \(8.0\), got 8.0'):
        TeamRun(scenario=sc, robots=3, steps=5, out_dir=tmp_path / 'run', step_timeout_s=8.0)
    assert TeamRun(scenario=sc, robots=3, steps=5, out_dir=tmp_path / 'run', step_timeout_s=8.5).node_timeout_s == 8.0
    # the default: 5 s, and no rule when the step deadline comes first
    default = make_scenario([])
    assert TeamRun(scenario=default, robots=3, steps=5, out_dir=tmp_path / 'r').node_timeout_s == 5.0
    assert TeamRun(scenario=default, robots=3, steps=5, out_dir=tmp_path / 'r', step_timeout_s=5.0).node_timeout_s \
        is None


def test_start_team_refuses_a_node_timeout_not_shorter_than_the_step_timeout(script, tmp_path):
    cfg = tmp_path / 'team.yaml'
    cfg.write_text('team:\n  node_timeout_s: 4.0\n')
    res = script('start_team.py', '--robots', '2', '--steps', '2', '--config', str(cfg), '--step-timeout', '3',
                 '--out', str(tmp_path / 'run'), timeout=120)
    assert res.returncode == 2, res.stderr
    assert 'team.node_timeout_s: must be shorter than step_timeout_s (3.0), got 4.0' in res.stderr
    assert 'Traceback' not in res.stderr


@pytest.mark.parametrize('data', ['', '{}', '[1]', '[{"step": 1, "robot": 5, "detected": "timeout"}]',
                                  '[{"step": -1, "robot": 0, "detected": "timeout"}]',
                                  '[{"step": 1, "robot": 0, "detected": "scheduled"}]',
                                  '[{"step": 1, "robot": 0, "detected": "timeout", "x": 1}]',
                                  '[{"step": 1.5, "robot": 0, "detected": "timeout"}]',
                                  '[{"step": 1, "robot": 0, "detected": "timeout"}, '
                                  '{"step": 2, "robot": 0, "detected": "timeout"}]',
                                  '[{"step": NaN, "robot": 0, "detected": "timeout"}]', '[[[[' * 2000])
def test_the_losses_decoder_refuses_malformed_lists(data):
    from std_msgs.msg import String

    from mtt_msgs_py import convert
    from mtt_msgs_py.errors import DecodeError
    with pytest.raises(DecodeError):
        convert.losses_from_msg(String(data=data), N)


def test_the_losses_topic_round_trips():
    from mtt_msgs_py import convert
    losses = [{'step': 7, 'robot': 2, 'detected': 'timeout'}, {'step': 9, 'robot': 0, 'detected': 'timeout'}]
    assert convert.losses_from_msg(convert.losses_to_msg(losses), N) == losses
    with pytest.raises(ValueError, match=r'losses\[0\]'):
        convert.losses_to_msg([{'step': 1, 'robot': 0, 'detected': 'scheduled'}])
