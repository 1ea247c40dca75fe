"""The CPU scheduling policy of a process-per-node team: what its processes and their threads run under."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mtt_bringup.cpu_policy import POLICIES, check_policy, policy_name, spawning_under
from mtt_bringup.orchestration import TeamRun, spawn_child
from mtt_bringup.scenario import load_scenario

#: A child that reports the policy of its main thread and of a thread it starts (as DDS does).
_REPORT = '''
import json, os, sys, threading
out = {}
t = threading.Thread(target=lambda: out.update(thread=os.sched_getscheduler(0)))
t.start(); t.join()
print(json.dumps({'main': os.sched_getscheduler(0), 'thread': out['thread']}), flush=True)
'''


def _child_policies(policy) -> dict:
    with spawning_under(policy) as in_force:
        proc = subprocess.Popen([sys.executable, '-c', _REPORT], stdout=subprocess.PIPE, text=True)
    out, _ = proc.communicate(timeout=30)
    return {'in_force': in_force, **json.loads(out)}


@pytest.fixture
def normal_thread():
    """The test's thread under SCHED_OTHER, whatever the runner gave it, restored afterwards."""
    before, param = os.sched_getscheduler(0), os.sched_getparam(0)
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    yield
    os.sched_setscheduler(0, before, param)


def test_a_child_and_the_threads_it_starts_run_under_batch_and_the_caller_keeps_its_policy(normal_thread):
    got = _child_policies('batch')
    assert got == {'in_force': True, 'main': os.SCHED_BATCH, 'thread': os.SCHED_BATCH}
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_normal_undoes_a_batch_caller_for_the_child_only(normal_thread):
    os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    got = _child_policies('normal')
    assert (got['main'], got['thread']) == (os.SCHED_OTHER, os.SCHED_OTHER)
    assert os.sched_getscheduler(0) == os.SCHED_BATCH


def test_none_leaves_the_callers_policy_to_the_child(normal_thread):
    os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    got = _child_policies(None)
    assert got == {'in_force': False, 'main': os.SCHED_BATCH, 'thread': os.SCHED_BATCH}


def test_the_policy_is_restored_when_the_block_raises(normal_thread):
    with pytest.raises(RuntimeError, match='inside'):
        with spawning_under('batch'):
            assert policy_name() == 'batch'
            raise RuntimeError('inside')
    assert policy_name() == 'normal'


def test_a_refused_policy_is_a_warning_and_the_block_still_runs(normal_thread, monkeypatch, capsys):
    def refuse(*args):
        raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    ran = []
    with spawning_under('batch') as in_force:
        ran.append(in_force)
    assert ran == [False]
    assert "cpu_policy 'batch': the system refused it (Operation not permitted)" in capsys.readouterr().err


def test_a_bad_policy_name_is_named():
    with pytest.raises(ValueError, match=r"cpu_policy: expected one of \('batch', 'normal'\), got 'fifo'"):
        check_policy('fifo')
    with pytest.raises(ValueError, match="cpu_policy: .* got 'fifo'"):
        with spawning_under('fifo'):
            pass
    with pytest.raises(ValueError, match="cpu_policy: .* got 'idle'"):
        TeamRun(scenario=load_scenario(None), robots=2, steps=2, cpu_policy='idle')
    assert TeamRun(scenario=load_scenario(None), robots=2, steps=2).cpu_policy == 'batch'
    assert POLICIES == ('batch', 'normal')


def test_policy_name_of_a_process_that_is_gone_is_none():
    proc = subprocess.Popen([sys.executable, '-c', 'pass'])
    proc.wait()
    assert policy_name(proc.pid) is None


def test_a_spawned_node_runs_under_the_runs_policy(tmp_path: Path, normal_thread):
    """What the orchestrator starts a process-per-node node with (``spawn_child``)."""
    (tmp_path / 'report_node.py').write_text(_REPORT)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get('PYTHONPATH', '')]))
    params = tmp_path / 'params.yaml'
    params.write_text('{}\n')
    for policy, expected in (('batch', os.SCHED_BATCH), ('normal', os.SCHED_OTHER)):
        child = spawn_child(f'n_{policy}', 'report_node', params, env, tmp_path, cpu_policy=policy)
        assert child.proc.wait(timeout=30) == 0
        got = json.loads(child.log.read_text().strip().splitlines()[-1])
        assert got == {'main': expected, 'thread': expected}
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
