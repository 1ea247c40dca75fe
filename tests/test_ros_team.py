"""The ROS 2 team: nodes in-process, both layouts against the headless engine, the recording, the CLI.

Every test takes its own ROS domain and (in-process) its own rclpy Context.
"""

from __future__ import annotations

import array
import json
import os
from pathlib import Path

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import MarkerArray

from mtt_msgs_py import topics
from mtt_bringup import orchestration
from mtt_bringup.engine import HeadlessTeam
from mtt_bringup.orchestration import InProcessTeam, TeamError, TeamRun

TIMEOUT_S = 240


def _headless(scenario, n, steps, seed, fusion, strategy):
    return HeadlessTeam(scenario, n, seed, fusion=fusion, strategy=strategy).run(steps).summary


def _assert_same_run(a: dict, b: dict, tol: float = 1e-9) -> None:
    for summary in (a, b):          # a run that lost a packet or a step cannot be compared
        assert summary['lockstep_kept'], (summary['late_steps'], summary['lost_packet_steps'])
        assert summary['late_steps'] == [] and summary['lost_packets'] == 0
    assert len(a['per_step']) == len(b['per_step'])
    for x, y in zip(a['per_step'], b['per_step']):
        assert x['step'] == y['step'] and x['truth_count'] == y['truth_count']
        np.testing.assert_allclose(x['ospa'], y['ospa'], rtol=0, atol=tol)
        np.testing.assert_allclose(x['cardinality'], y['cardinality'], rtol=0, atol=tol)
    assert [r['step'] for r in a['reconfigurations']] == [r['step'] for r in b['reconfigurations']]
    for r, s in zip(a['reconfigurations'], b['reconfigurations']):
        assert r['added'] == s['added'] and r['removed'] == s['removed']
        np.testing.assert_allclose(r['weights'], s['weights'], rtol=0, atol=tol)


def _ros_processes(marker: str) -> list:
    """PIDs of live processes whose command line mentions ``marker`` (e.g. a run folder)."""
    out = []
    for pid in os.listdir('/proc'):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if marker in cmd:
            out.append(int(pid))
    return out


def _garbage_messages() -> list:
    """Malformed arrays: wrong labels, truncated data, NaN covariance."""
    bad_label = Float64MultiArray()
    bad_label.layout.dim = [MultiArrayDimension(label='nope', size=1, stride=1)]
    bad_label.data = array.array('d', [1.0, 2.0])
    truncated = Float64MultiArray()
    truncated.data = array.array('d', [0.0, 1.0])
    return [bad_label, truncated]


def test_in_process_team_reconfigures_once_and_switches_neighbours(domain_id, make_scenario, tmp_path):
    """3 robots, 20 steps; robot 0 degrades at step 8; greedy links it to robot 2 from step 9.

    Garbage is injected on a scan topic and a T-GC topic during the run: the nodes drop it and
    the run still equals the headless engine.
    """
    sc = make_scenario([(8, 0)])
    run = TeamRun(scenario=sc, robots=3, steps=20, seed=4, strategy='greedy', layout='in-process',
                  out_dir=tmp_path / 'run', domain_id=domain_id)
    counts: dict = {}
    with InProcessTeam(run) as team:
        probe = team.world.__class__.__mro__[1]('probe', context=team.context)  # a plain rclpy Node
        for i in range(3):
            for name in (topics.tgc_topic(i), topics.estimate_topic(i)):
                probe.create_subscription(Float64MultiArray, name,
                                          lambda m, t=name: counts.__setitem__(t, counts.get(t, 0) + 1), 100)
        frames: dict = {}   # step -> {(ns, id): marker} of /visualization

        def on_markers(msg) -> None:
            live = [m for m in msg.markers if m.action != m.DELETEALL]
            step = round((live[0].header.stamp.sec * 10 ** 9 + live[0].header.stamp.nanosec) / team.world.period_ns)
            frames[step] = {(m.ns, m.id): m for m in live}

        probe.create_subscription(MarkerArray, topics.VISUALIZATION, on_markers, 100)
        junk_meas = probe.create_publisher(Float64MultiArray, topics.measurements_topic(1), 10)
        junk_tgc = probe.create_publisher(Float64MultiArray, topics.tgc_topic(2), 10)
        sent = {'n': 0}

        def inject() -> None:
            if team.world.started and sent['n'] < 6:
                for msg in _garbage_messages():
                    junk_meas.publish(msg)
                    junk_tgc.publish(msg)
                sent['n'] += 1

        probe.create_timer(0.01, inject)
        team.add_node(probe)
        summary = team.run(timeout_s=TIMEOUT_S)
        logs = [list(t.protocol.fusion_log) for t in team.trackers]
        # every node but the world runs on the world's sim time: the last /clock is step 19
        sim_now = {n.get_name(): n.get_clock().now().nanoseconds for n in (team.base_station, *team.trackers)}
        decisions = list(team.world.decisions)
    assert sent['n'] > 0
    assert set(sim_now.values()) == {19 * 10 ** 9}, sim_now
    rounds = sc.filter.rounds(3)
    assert counts[topics.estimate_topic(0)] == 20
    assert all(counts[topics.tgc_topic(i)] >= 20 * rounds for i in range(3))
    assert len(decisions) == 1 and decisions[0]['step'] == 8 and decisions[0]['added'] == [[0, 2]]
    for robot, before, after in ((0, (1,), (1, 2)), (1, (0, 2), (0, 2)), (2, (1,), (0, 1))):
        assert len(logs[robot]) == 20 * rounds
        for step, _, epoch, senders in logs[robot]:
            assert (epoch, senders) == ((0, before) if step <= 8 else (1, after)), (robot, step)
    _assert_same_run(summary, _headless(sc, 3, 20, 4, 'gmf', 'greedy'))
    # the view: robot 0 red from its degradation on (it stays degraded), birth areas always,
    # the formation's waypoints once there is one
    assert set(range(12, 20)) <= set(frames)
    for step, frame in frames.items():
        assert (frame[('robots', 0)].color.r > 0.5) == (step >= 8), step
        assert frame[('robots', 1)].color.r < 0.5 and frame[('births', 3)].scale.x > 0
        assert (('waypoints', 0) in frame) == (step >= 9), step


@pytest.mark.parametrize('fusion, strategy', [('gmf', 'tc'), ('amf', 'rc'), ('aa_merge', 'tc'),
                                             ('gmf_flood', 'tc'), ('scan_flood', 'rc'), ('gmf', 'fastmix')])
def test_in_process_equals_headless(domain_id, make_scenario, tmp_path, fusion, strategy):
    sc = make_scenario([(6, 1), (14, 0)])
    run = TeamRun(scenario=sc, robots=4, steps=22, seed=7, fusion=fusion, strategy=strategy,
                  layout='in-process', out_dir=tmp_path / 'run', domain_id=domain_id)
    with InProcessTeam(run) as team:
        summary = team.run(timeout_s=TIMEOUT_S)
    ref = _headless(sc, 4, 22, 7, fusion, strategy)
    assert len(ref['reconfigurations']) == 2
    _assert_same_run(summary, ref)


def test_process_per_node_fastmix_equals_headless(domain_id, make_scenario, tmp_path):
    """The fastest-mixing strategy through the base station node, one process per node: the same
    edges, weights and per-step results as the headless engine."""
    sc = make_scenario([(5, 1), (11, 3)])
    run = TeamRun(scenario=sc, robots=5, steps=16, seed=3, fusion='gmf', strategy='fastmix',
                  layout='process-per-node', out_dir=tmp_path / 'run', domain_id=domain_id)
    summary = orchestration.run_team(run, timeout_s=TIMEOUT_S)
    ref = _headless(sc, 5, 16, 3, 'gmf', 'fastmix')
    assert [len(r['added']) for r in ref['reconfigurations']] == [1, 1]
    _assert_same_run(summary, ref)


def test_in_process_team_of_30_keeps_lockstep_through_a_reconfiguration(domain_id, make_scenario, tmp_path):
    """The paper's largest team, every node in one process, recorded, with a degradation at step 10:
    no packet lost, no step late, and the run equals the headless engine (a flooded executor
    queue starves the T-GC subscriptions at this size; see docs/DECISIONS.md)."""
    sc = make_scenario([(10, 19)])
    run = TeamRun(scenario=sc, robots=30, steps=20, seed=0, fusion='gmf', strategy='tc', layout='in-process',
                  out_dir=tmp_path / 'run', record=tmp_path / 'run.mcap', domain_id=domain_id,
                  round_timeout_s=5.0, step_timeout_s=30.0, start_timeout_s=120.0)
    with InProcessTeam(run) as team:
        summary = team.run(timeout_s=TIMEOUT_S)
        missed = [t.protocol.missed_total for t in team.trackers]
    assert missed == [0] * 30
    ref = _headless(sc, 30, 20, 0, 'gmf', 'tc')
    assert [r['step'] for r in ref['reconfigurations']] == [10]
    _assert_same_run(summary, ref)


def test_packets_fused_without_are_counted_and_break_lockstep(domain_id, make_scenario, tmp_path):
    """Robot 0 (an end of the line 0-1-2) does not send its round-0 packet of step 2: robot 1 fuses
    that round without it after its round timeout, and the summary says the run broke lockstep.
    Robots 0 and 2 wait long enough for robot 1's late next packet, so only that one is missed."""
    from mtt_msgs_py import convert
    from sim_world.run_summary import format_summary

    class Dropping:
        def __init__(self, pub, drop):
            self.pub, self.drop = pub, drop

        def publish(self, data):
            if not self.drop(data):
                self.pub.publish(data)

        def __getattr__(self, name):    # the ready barrier inspects the real publisher
            return getattr(self.pub, name)

    run = TeamRun(scenario=make_scenario([]), robots=3, steps=5, seed=1, layout='in-process',
                  out_dir=tmp_path / 'run', domain_id=domain_id, round_timeout_s=0.5)
    with InProcessTeam(run) as team:
        lossy = team.trackers[0]
        for patient in (team.trackers[0], team.trackers[2]):
            patient.protocol.round_timeout_s = 30.0

        def step2_round0(data) -> bool:   # by the packet itself: the node publishes once the protocol has returned
            packet = convert.tgc_packet_from_msg(data, 3)
            return (packet.step, packet.round) == (2, 0)

        lossy.pub_tgc = Dropping(lossy.pub_tgc, step2_round0)
        summary = team.run(timeout_s=TIMEOUT_S)
        missed = [t.protocol.missed_total for t in team.trackers]
    assert summary['lost_packet_steps'] == [{'step': 2, 'robot': 1, 'missed': 1}]
    assert missed == [0, 1, 0]
    assert summary['lost_packets'] == 1 and summary['late_steps'] == []
    assert summary['lockstep_kept'] is False
    assert '1 neighbour packets lost in 1 steps' in format_summary(summary)


def test_a_parameter_out_of_range_is_a_team_error_naming_it(domain_id, make_scenario, tmp_path):
    run = TeamRun(scenario=make_scenario([]), robots=2, steps=2, layout='in-process', out_dir=tmp_path / 'run',
                  domain_id=domain_id, step_timeout_s=0.001)
    with pytest.raises(TeamError, match=r'step_timeout_s: .*0\.001'):
        orchestration.run_in_process(run, timeout_s=TIMEOUT_S)


def test_start_team_exits_3_when_a_lockstep_run_breaks_lockstep(domain_id, script, tmp_path):
    # a step deadline this team cannot meet (20 robots in one process, 10 rounds: over 100 ms a
    # step, 10x the deadline): steps advance without the trackers
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    summary = tmp_path / 's.json'
    res = script('start_team.py', '--in-process', '--robots', '20', '--steps', '3', '--step-timeout', '0.01',
                 '--quiet', '--out', str(tmp_path / 'run'), '--summary', str(summary), timeout=TIMEOUT_S, env=env)
    assert res.returncode == 3, res.stderr
    assert 'start_team: lockstep broken:' in res.stderr and 'Traceback' not in res.stderr
    written = json.loads(summary.read_text())
    assert written['lockstep_kept'] is False and written['late_steps']


def test_start_team_process_per_node_end_to_end(domain_id, make_scenario, script, tmp_path, leaked_shm):
    """As a user would: start_team.py records an MCAP, exits 0, leaves nothing running, and
    reproduces simulate.py's numbers; the MCAP decodes with three independent readers."""
    import yaml
    sc = make_scenario([(7, 2)])
    cfg = tmp_path / 'scenario.yaml'
    cfg.write_text(yaml.safe_dump(sc.to_dict()))
    out, mcap_path, summary_path = tmp_path / 'team', tmp_path / 'run.mcap', tmp_path / 'summary.json'
    shm_before = set(os.listdir('/dev/shm'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    res = script('start_team.py', '--robots', '3', '--steps', '15', '--seed', '2', '--strategy', 'tc',
                 '--config', str(cfg), '--record', str(mcap_path), '--summary', str(summary_path),
                 '--out', str(out), timeout=TIMEOUT_S, env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    assert 'mean OSPA' in res.stdout
    assert _ros_processes(str(out)) == []
    leaked = leaked_shm(shm_before)
    assert not leaked, leaked
    for log in (out / 'log').iterdir():  # the SIGINT at the end stops every node in order
        text = log.read_text(errors='replace')
        assert 'FATAL' not in text and 'Traceback' not in text, f'{log.name}:\n{text[-2000:]}'
    summary = json.loads(summary_path.read_text())
    assert summary['runner'] == 'ros-process-per-node'
    headless = tmp_path / 'headless.json'
    res = script('simulate.py', '--robots', '3', '--steps', '15', '--seed', '2', '--strategy', 'tc',
                 '--config', str(cfg), '--summary', str(headless), '--quiet')
    assert res.returncode == 0, res.stderr
    _assert_same_run(summary, json.loads(headless.read_text()))
    _check_recording(mcap_path, n=3, steps=15, rounds=sc.filter.rounds(3), summary=summary)


def _check_recording(path: Path, n: int, steps: int, rounds: int, summary: dict) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader
    from mtt_recorder.recorder_ros import message_class as get_message

    expected = dict(topics.all_topics(n))
    counts: dict = {}
    with open(path, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            assert 'offered_qos_profiles' in channel.metadata
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            cls = get_message(schema.name)
            assert isinstance(deserialize_message(message.data, cls), cls)
    changed = sum(1 for r in summary['reconfigurations'] if r['epoch'] != r['previous_epoch'])
    for topic in expected:
        if topic in (topics.RECORDER_READY,) or (topic == topics.WAYPOINTS and not changed):
            continue
        assert topic in counts, topic
    assert counts[topics.CONFIGURATION] == 1 + changed
    assert counts.get(topics.WAYPOINTS, 0) == changed
    assert counts[topics.CLOCK] == steps and counts[topics.TRUTH] == steps
    for i in range(n):
        assert counts[topics.estimate_topic(i)] == steps
        assert counts[topics.measurements_topic(i)] == steps
        assert counts[topics.tgc_topic(i)] == steps * rounds
    assert counts[topics.DECISION] == len(summary['reconfigurations'])
    with AnyReader([path]) as bag:
        seen = {}
        for conn, _, raw in bag.messages():
            bag.deserialize(raw, conn.msgtype)
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
    assert seen == counts


def test_failing_node_stops_the_run_with_its_log(domain_id, make_scenario, tmp_path, monkeypatch):
    monkeypatch.setitem(orchestration.NODE_MODULES, 'base_station', 'base_station.no_such_module')
    run = TeamRun(scenario=make_scenario([]), robots=2, steps=5, out_dir=tmp_path / 'run', domain_id=domain_id)
    with pytest.raises(TeamError, match='base_station') as info:
        orchestration.run_process_per_node(run, timeout_s=TIMEOUT_S)
    assert 'no_such_module' in str(info.value)
    assert _ros_processes(str(tmp_path / 'run')) == []


@pytest.mark.parametrize('args, needle', [
    (['--record', 'out.txt'], '--record'),
    (['--rate', '0'], '--rate'),
    (['--robots', '-1'], '--robots'),
    (['--step-timeout', '0.001'], '--step-timeout'),
    (['--round-timeout', 'nan'], '--round-timeout'),
    (['--cpu-policy', 'fifo'], '--cpu-policy'),
])
def test_start_team_rejects_bad_flags(script, args, needle):
    res = script('start_team.py', *args, timeout=60)
    assert res.returncode == 2 and 'usage:' in res.stderr and needle in res.stderr
    assert 'Traceback' not in res.stderr


@pytest.mark.parametrize('flag, value', [('--record', '/proc/no/run.mcap'), ('--summary', '/proc/no/s.json'),
                                         ('--out', '/proc/no/run'), ('--summary', '.'), ('--summary', 'RUN')])
def test_start_team_rejects_an_unwritable_output_before_starting(script, tmp_path, flag, value):
    value = str(tmp_path / 'run') if value == 'RUN' else value       # the --out folder itself
    res = script('start_team.py', '--out', str(tmp_path / 'run'), flag, value, timeout=60)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0] and repr(value) in lines[0], res.stderr
    assert _ros_processes(str(tmp_path / 'run')) == []
    assert not (tmp_path / 'run').exists()                          # checked before anything is created


@pytest.mark.parametrize('layout', [['--in-process'], []])
def test_an_rmw_that_is_not_installed_is_named_before_anything_starts(script, tmp_path, layout):
    # in-process, rcl itself would end the run with exit code 102 and only its own message
    env = dict(os.environ, RMW_IMPLEMENTATION='rmw_bogus_cpp')
    res = script('start_team.py', *layout, '--robots', '1', '--steps', '2', '--out', str(tmp_path / 'run'),
                 timeout=60, env=env)
    assert res.returncode == 1, res.stderr
    assert res.stderr.startswith("start_team: RMW_IMPLEMENTATION: 'rmw_bogus_cpp' is not installed")
    assert 'rmw_fastrtps_cpp' in res.stderr and _ros_processes(str(tmp_path / 'run')) == []
    orchestration.check_rmw({'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'})
    orchestration.check_rmw({})


def test_start_team_creates_the_folders_of_its_outputs(domain_id, script, tmp_path):
    summary, record = tmp_path / 'new' / 'deeper' / 's.json', tmp_path / 'rec' / 'run.mcap'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    res = script('start_team.py', '--in-process', '--robots', '1', '--steps', '2', '--quiet', '--out',
                 str(tmp_path / 'run'), '--summary', str(summary), '--record', str(record), timeout=TIMEOUT_S, env=env)
    assert res.returncode == 0, res.stderr
    assert json.loads(summary.read_text())['steps'] == 2 and record.stat().st_size > 0
    assert res.stdout == '' and '[INFO]' not in res.stderr        # --quiet: the nodes' INFO lines too


def test_fixed_rate_mode_keeps_the_team_together(domain_id, make_scenario, tmp_path):
    """--rate: steps start on a real-time timer; the trackers stay on the world's step."""
    import time
    run = TeamRun(scenario=make_scenario([]), robots=3, steps=12, seed=1, layout='in-process',
                  out_dir=tmp_path / 'run', domain_id=domain_id, rate_hz=5.0)
    with InProcessTeam(run) as team:
        t0 = time.monotonic()
        summary = team.run(timeout_s=TIMEOUT_S)
        elapsed = time.monotonic() - t0
        last = [t.protocol.last_step for t in team.trackers]
    assert len(summary['per_step']) == 12
    assert summary['late_steps'] == []     # 3 robots keep up with 5 steps/s
    assert summary['lockstep_kept'] is False   # rate mode promises no lockstep
    assert elapsed >= 11 / 5.0  # the rate is honoured, not exceeded
    assert min(last) >= 10  # every tracker processed the final scans
    assert summary['per_step'][-1]['cardinality'][0] > 0


def test_steps_advanced_at_their_deadline_are_in_the_summary(domain_id, make_scenario, tmp_path):
    # a fixed rate far above what the team can do: the world moves on without the late nodes
    from sim_world.run_summary import format_summary
    run = TeamRun(scenario=make_scenario([]), robots=3, steps=20, seed=1, layout='in-process',
                  out_dir=tmp_path / 'run', domain_id=domain_id, rate_hz=1000.0)
    with InProcessTeam(run) as team:
        summary = team.run(timeout_s=TIMEOUT_S)
    late = summary['late_steps']
    assert late and all(0 <= e['step'] < 20 and set(e['late']) <= {'robot_0', 'robot_1', 'robot_2', 'base_station'}
                        for e in late)
    assert [e['step'] for e in late] == sorted({e['step'] for e in late})
    assert 'advanced at their deadline' in format_summary(summary)


@pytest.mark.parametrize('layout, sig', [('in-process', 'SIGINT'), ('in-process', 'SIGTERM'),
                                         ('process-per-node', 'SIGTERM')])
def test_a_signal_stops_a_running_team_cleanly(domain_id, tmp_path, layout, sig, leaked_shm):
    """Ctrl-C (SIGINT) or `kill` (SIGTERM) mid-run: exit 130 / 143 with a one-line message, no
    FATAL log or traceback from inside a node's callback, no node left running, no shared
    memory left behind, and a finished MCAP."""
    import signal
    import subprocess
    import sys
    import time

    from mcap.reader import make_reader
    root = Path(__file__).resolve().parents[1]
    out, mcap_path = tmp_path / 'team', tmp_path / 'run.mcap'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    shm_before = set(os.listdir('/dev/shm'))
    cmd = [sys.executable, str(root / 'scripts' / 'start_team.py'), '--robots', '4', '--steps', '100000',
           '--no-faults', '--record', str(mcap_path), '--out', str(out)]
    if layout == 'in-process':
        cmd.append('--in-process')
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=str(root))
    try:
        if layout == 'in-process':
            seen = b''
            while b'ready barrier passed' not in seen:   # the team is stepping
                line = proc.stdout.readline()
                assert line, seen.decode(errors='replace')
                seen += line
        else:
            seen = b''
            progress = out / 'progress'
            deadline = time.monotonic() + 120
            while not (progress.exists() and progress.read_text().strip() not in ('', '0')):
                if time.monotonic() > deadline or proc.poll() is not None:
                    if proc.poll() is None:
                        proc.kill()
                    output = proc.communicate(timeout=30)[0].decode(errors='replace')
                    logs = {p.name: p.read_text(errors='replace')[-2000:] for p in out.glob('**/*.log')}
                    pytest.fail(f'no step within 120 s (exit {proc.returncode}):\n{output}\n{logs}')
                time.sleep(0.2)
        time.sleep(1.0)
        if layout == 'process-per-node':
            _assert_every_thread_under(out, 'batch')   # start_team.py's default --cpu-policy
        proc.send_signal(getattr(signal, sig))
        rest, _ = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = (seen + rest).decode(errors='replace')
    assert proc.returncode == (130 if sig == 'SIGINT' else 143), text
    assert ('interrupted' if sig == 'SIGINT' else 'terminated') + '; every node was stopped' in text
    assert 'FATAL' not in text and 'Traceback' not in text, text
    assert _ros_processes(str(out)) == []
    leaked = leaked_shm(shm_before)
    assert not leaked, leaked
    if layout == 'process-per-node':
        for log in (out / 'log').iterdir():
            body = log.read_text(errors='replace')
            assert 'FATAL' not in body and 'Traceback' not in body, f'{log.name}:\n{body[-2000:]}'
    with open(mcap_path, 'rb') as fh:
        assert make_reader(fh).get_summary() is not None


def _assert_every_thread_under(out: Path, policy: str) -> None:
    """Every thread of every node process of a running team (its DDS threads too) is under ``policy``."""
    from mtt_bringup.cpu_policy import policy_name
    pids = json.loads((out / 'pids.json').read_text())
    assert any(name.endswith('/tracker') for name in pids), pids
    seen = {}
    for name, pid in pids.items():
        tids = [int(t) for t in os.listdir(f'/proc/{pid}/task')]
        assert len(tids) > 3, (name, tids)    # the interpreter and Fast DDS's threads
        policies = {t: policy_name(t) for t in tids}
        # a thread that ended since the listing has no policy to read
        seen[name] = {p for t, p in policies.items() if p is not None or os.path.exists(f'/proc/{pid}/task/{t}')}
    assert all(s == {policy} for s in seen.values()), seen


def test_the_barrier_lines_of_the_logs_name_each_waiting_node(tmp_path):
    (tmp_path / 'python_1_2.log').write_text(
        '[INFO] [1797451915.93] [robot_11.tracker]: ready barrier: waiting for /robot_11/tgc: /robot_10/tracker\n'
        '[INFO] [1797451917.80] [robot_11.tracker]: ready barrier: waiting for /robot_11/tgc: /recorder '
        '(7 similar messages suppressed)\n')
    (tmp_path / 'world.log').write_text(
        '[INFO] [1797451936.09] [world]: ready barrier: waiting for /team/ready: /robot_11/tracker\n'
        '[INFO] [1797451937.00] [world]: step 0\n')
    (tmp_path / 'robot_0_tracker.log').write_text('[WARN] [1.0] [robot_0.tracker]: something else\n')
    assert orchestration.barrier_waits(tmp_path) == ['robot_11.tracker: /robot_11/tgc: /recorder',
                                                     'world: /team/ready: /robot_11/tracker']


def test_a_process_per_node_team_that_never_steps_is_stopped_with_what_it_waits_for(domain_id, tmp_path, make_scenario,
                                                                                  monkeypatch):
    # a base station that never publishes the configuration: no tracker passes its barrier; 12 s
    # leaves the trackers time to start and log what they wait for (after 2 s)
    # (it initialises rcl, as a station would, so the trackers start without the start-up wait)
    (tmp_path / 'silent_station.py').write_text(
        'import signal, sys, time\n'
        'import rclpy\n'
        'rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)\n'
        'stop = []\n'
        'signal.signal(signal.SIGINT, lambda *a: stop.append(1))\n'
        'while not stop:\n'
        '    time.sleep(0.05)\n'
        'rclpy.shutdown()\n')
    monkeypatch.setitem(orchestration.NODE_MODULES, 'base_station', 'silent_station')
    env = {'PYTHONPATH': os.pathsep.join([str(tmp_path), os.environ.get('PYTHONPATH', '')])}
    run = orchestration.TeamRun(scenario=make_scenario([]), robots=2, steps=5, seed=0, fusion='gmf', strategy='none',
                                layout='process-per-node', out_dir=tmp_path / 'run', domain_id=domain_id,
                                start_timeout_s=12.0, step_timeout_s=0.01, barrier_log_after_s=2.0,
                                extra_env=env)
    shm_before = {f for f in os.listdir('/dev/shm') if 'fastrtps' in f}
    with pytest.raises(orchestration.TeamError, match='no step finished within 12 s of the start; the ready barrier '
                                                      'waits: .*robot_0.tracker: /base_station/configuration'):
        orchestration.run_process_per_node(run, timeout_s=TIMEOUT_S)
    pids = json.loads((tmp_path / 'run' / 'pids.json').read_text())
    assert len(pids) == 4
    for pid in pids.values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert {f for f in os.listdir('/dev/shm') if 'fastrtps' in f} <= shm_before
