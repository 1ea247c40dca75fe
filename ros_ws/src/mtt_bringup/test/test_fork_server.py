"""The fork server: children are real processes with their own exit codes, logs and signals."""

from __future__ import annotations

import os
import signal
import sys
import time

import pytest

from mtt_bringup.fork_server import ForkServer
from mtt_bringup.orchestration import TRACKER_PRELOAD

pytestmark = pytest.mark.dds   # the nodes start DDS participants

_NODE = '''
import os, signal, sys, time

def main(argv):
    print('argv', argv[1:], flush=True)
    mode = argv[1]
    if mode == 'exit':
        return int(argv[2])
    if mode == 'modules':
        heavy = sorted(m for m in ('scipy', 'cvxpy', 'clarabel', 'matplotlib') if m in sys.modules)
        print('heavy', heavy, 'rcl', 'rclpy' in sys.modules, flush=True)
        return 0
    if mode == 'policy':                     # the scheduling policy of the child and of a thread it starts
        import threading
        seen = []
        t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
        t.start(); t.join()
        print('policy', os.sched_getscheduler(0), seen[0], flush=True)
        return 0
    if mode == 'wait':                       # until SIGINT, like a node with StopSignal
        stop = []
        signal.signal(signal.SIGINT, lambda *_: stop.append(1))
        print('waiting', flush=True)
        while not stop:
            time.sleep(0.01)
        print('stopped', flush=True)
        return 0
    raise RuntimeError('unknown mode ' + mode)
'''


@pytest.fixture
def server(tmp_path):
    (tmp_path / 'fake_node.py').write_text(_NODE)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get('PYTHONPATH', '')]))
    srv = ForkServer(env, str(tmp_path), list(TRACKER_PRELOAD), timeout_s=60.0)
    yield srv
    srv.close()


def _text(path) -> str:
    """The log so far; the child creates it, so it may not exist yet."""
    return path.read_text() if path.exists() else ''


def _wait(proc, timeout_s=20.0):
    end = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < end:
        time.sleep(0.02)
    return proc.poll()


def test_a_child_has_its_own_pid_log_and_exit_code(server, tmp_path):
    logs = [tmp_path / f'c{i}.log' for i in range(3)]
    procs = [server.spawn(f'c{i}', 'fake_node', ['exit', str(code)], str(log))
             for i, (code, log) in enumerate(zip((0, 3, 7), logs))]
    assert len({p.pid for p in procs}) == 3 and os.getpid() not in {p.pid for p in procs}
    assert [_wait(p) for p in procs] == [0, 3, 7]
    assert logs[1].read_text().strip() == "argv ['exit', '3']"


def test_an_exception_in_the_child_is_logged_with_code_1(server, tmp_path):
    log = tmp_path / 'bad.log'
    proc = server.spawn('bad', 'fake_node', ['nonsense'], str(log))
    assert _wait(proc) == 1
    assert 'RuntimeError: unknown mode nonsense' in log.read_text()


def test_trackers_get_what_they_need_and_nothing_heavy(server, tmp_path):
    log = tmp_path / 'mods.log'
    assert _wait(server.spawn('mods', 'fake_node', ['modules'], str(log))) == 0
    assert "heavy [] rcl True" in log.read_text()


def test_a_server_started_under_batch_forks_children_that_run_under_it(tmp_path):
    (tmp_path / 'fake_node.py').write_text(_NODE)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get('PYTHONPATH', '')]))
    before, param = os.sched_getscheduler(0), os.sched_getparam(0)
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))   # batch only through the server's policy
    srv = ForkServer(env, str(tmp_path), ['numpy'], timeout_s=60.0, cpu_policy='batch')
    try:
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
        assert os.sched_getscheduler(srv.proc.pid) == os.SCHED_BATCH
        log = tmp_path / 'policy.log'
        assert _wait(srv.spawn('p', 'fake_node', ['policy'], str(log))) == 0
        assert log.read_text().split() == ['argv', "['policy']", 'policy', str(os.SCHED_BATCH), str(os.SCHED_BATCH)]
    finally:
        srv.close()
        os.sched_setscheduler(0, before, param)


def test_sigint_reaches_the_child_and_closing_stops_the_rest(server, tmp_path):
    a = server.spawn('a', 'fake_node', ['wait'], str(tmp_path / 'a.log'))
    b = server.spawn('b', 'fake_node', ['wait'], str(tmp_path / 'b.log'))
    end = time.monotonic() + 20
    while not all('waiting' in _text(tmp_path / f'{n}.log') for n in 'ab') and time.monotonic() < end:
        time.sleep(0.02)
    a.send_signal(signal.SIGINT)
    assert _wait(a) == 0 and 'stopped' in (tmp_path / 'a.log').read_text()
    assert b.poll() is None
    server.close()                        # end of input: the server stops b in order, then exits
    assert server.proc.returncode == 0
    assert 'stopped' in (tmp_path / 'b.log').read_text()
    with pytest.raises(ProcessLookupError):
        os.kill(b.pid, 0)


def test_a_child_outliving_a_killed_server_is_seen_as_gone(server, tmp_path):
    proc = server.spawn('c', 'fake_node', ['exit', '0'], str(tmp_path / 'c.log'))
    assert _wait(proc) == 0
    server.proc.kill()
    server.proc.wait()
    time.sleep(0.2)
    assert not server.alive and proc.poll() == 0


_PARTICIPANT = '''
import os, sys, time
import rclpy
from std_msgs.msg import Header
rclpy.init()
node = rclpy.create_node('doomed')
pub = node.create_publisher(Header, '/doomed', 10)
pub.publish(Header())
print('up', flush=True)
time.sleep(60)
'''


def test_the_shared_memory_of_a_killed_participant_is_cleaned(tmp_path):
    import random
    import subprocess

    from mtt_bringup.orchestration import clean_stale_shared_memory
    script = tmp_path / 'doomed.py'
    script.write_text(_PARTICIPANT)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 101)))
    before = set(os.listdir('/dev/shm'))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, env=env)
    try:
        assert proc.stdout.readline().strip() == b'up'
        created = {f for f in set(os.listdir('/dev/shm')) - before if 'fastrtps' in f}
        assert created                                     # its ports and segment
    finally:
        proc.kill()                                        # SIGKILL: nothing is released
        proc.wait()
    assert created <= set(os.listdir('/dev/shm'))
    assert clean_stale_shared_memory() is not None
    assert not created & set(os.listdir('/dev/shm'))


def test_every_node_gets_its_own_participant_id(tmp_path):
    import xml.etree.ElementTree as ET

    from mtt_bringup.orchestration import participant_profiles, profile_path
    names = ['recorder', 'base_station', 'world'] + [f'robot_{i}/tracker' for i in range(30)]
    env = {'FASTRTPS_DEFAULT_PROFILES_FILE': profile_path()}
    profiles = participant_profiles(env, names, tmp_path)
    ids = []
    for name in names:
        root = ET.parse(profiles[name]['FASTRTPS_DEFAULT_PROFILES_FILE']).getroot()
        found = [e.text for e in root.iter() if e.tag.endswith('participantID')]
        assert len(found) == 1
        ids.append(int(found[0]))
    assert sorted(ids) == list(range(len(names)))          # distinct, and all probed by peers (< 64)
    assert participant_profiles({'FASTRTPS_DEFAULT_PROFILES_FILE': str(tmp_path / 'mine.xml')}, names,
                                tmp_path / 'x') == {}       # a profile of the user's is left alone


def test_a_port_file_nobody_maps_is_removed_and_a_mapped_one_is_kept():
    import mmap
    import random

    from mtt_bringup.orchestration import remove_unmapped_ports
    rng = random.SystemRandom()
    stale, live = (f'fastrtps_port{rng.randint(60000, 65000)}{k}' for k in ('1', '2'))
    other = f'fastrtps_{rng.getrandbits(64):016x}'                    # a segment: not a port, left alone
    for name in (stale, live, other):
        with open(f'/dev/shm/{name}', 'wb') as fh:
            fh.write(b'\0' * 4096)
    with open(f'/dev/shm/{live}', 'r+b') as fh:
        m = mmap.mmap(fh.fileno(), 4096)
    try:
        removed = remove_unmapped_ports()
        assert stale in removed and live not in removed
        assert not os.path.exists(f'/dev/shm/{stale}') and os.path.exists(f'/dev/shm/{live}')
        assert os.path.exists(f'/dev/shm/{other}')
    finally:
        m.close()
        for name in (stale, live, other):
            if os.path.exists(f'/dev/shm/{name}'):
                os.unlink(f'/dev/shm/{name}')


def test_the_mutex_of_a_port_that_is_gone_is_removed_once_it_is_old():
    import mmap
    import random
    import time

    from mtt_bringup.orchestration import ORPHAN_MUTEX_AGE_S, remove_unmapped_ports
    rng = random.SystemRandom()
    base = rng.randint(60000, 65000)
    gone, fresh, live, locked = (f'fastrtps_port{base}{k}' for k in '3456')
    files = [f'sem.{p}_mutex' for p in (gone, fresh, live, locked)] + [live, f'{locked}_el']
    for name in files:
        with open(f'/dev/shm/{name}', 'wb') as fh:
            fh.write(b'\0' * 4096)
    old = time.time() - 2 * ORPHAN_MUTEX_AGE_S
    for name in (f'sem.{gone}_mutex', f'sem.{live}_mutex', f'sem.{locked}_mutex', f'{locked}_el'):
        os.utime(f'/dev/shm/{name}', (old, old))
    with open(f'/dev/shm/{live}', 'r+b') as fh:
        m = mmap.mmap(fh.fileno(), 4096)          # a listening port: its owner maps it
    try:
        removed = remove_unmapped_ports()
        assert f'sem.{gone}_mutex' in removed                            # no port, no lock, old
        assert not {f'sem.{fresh}_mutex', f'sem.{live}_mutex', f'sem.{locked}_mutex', live} & set(removed)
        assert not os.path.exists(f'/dev/shm/sem.{gone}_mutex')
        assert all(os.path.exists(f'/dev/shm/{n}') for n in files if n != f'sem.{gone}_mutex')
    finally:
        m.close()
        for name in files:
            if os.path.exists(f'/dev/shm/{name}'):
                os.unlink(f'/dev/shm/{name}')


def test_a_server_that_does_not_start_in_time_is_killed(tmp_path):
    # a preload that outlasts the test's own timeout (so returning at all is the start timeout's
    # doing); the server ignores SIGINT and SIGTERM
    (tmp_path / 'slow_import.py').write_text('import time\ntime.sleep(3600)\n')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get('PYTHONPATH', '')]))
    with pytest.raises(RuntimeError, match='did not start within 1.0 s'):
        ForkServer(env, str(tmp_path), ['slow_import'], timeout_s=1.0)
    servers = [p for p in os.listdir('/proc') if p.isdigit() and _cmdline(p).count(str(tmp_path))
               and 'mtt_bringup.fork_server' in _cmdline(p)]
    assert servers == []


def _cmdline(pid: str) -> str:
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as fh:
            return fh.read().replace(b'\0', b' ').decode(errors='replace')
    except OSError:
        return ''
