"""Recorder crash: a killed recorder loses at most its last second, and the rest is recoverable.

The recorder core (:class:`mtt_recorder.mcap_recorder.McapRecorder`) runs in a child process fed
with a run's kinds of messages (clock, truth, scans, T-GC packets, estimates of a team of 3) at a
steady rate. Before each message it appends ``w <index> <monotonic time>`` to a side log, and
after each flush ``f <messages flushed>`` (unbuffered ``os.write``: what a process has written
survives its SIGKILL, so no fsync is needed). It is killed with SIGKILL at 20 seeded moments;
``inspect_bag.py --recover`` (:func:`recover`) makes each file valid, and the test checks:

* the recovered file decodes fully with the mcap reader (every message through its embedded
  schema) and with rosbags, with its summary and indexes;
* it holds exactly the first ``M`` messages written, in order, with every message the log
  says was flushed (``M >= f``) and none that was not written (``M <= w``);
* every message written more than 1 s before the kill is in it (the issue's bound; the
  recorder's is ``flush_period_s`` = 0.25 s here).

A real recorder node (``run_node``, the team's main) is also stopped by SIGINT or SIGTERM at
several moments, its startup included: the file is then complete (summary, footer) or, when the
signal came before the file existed, absent; never truncated. And a node killed after a burst of
messages followed by silence has flushed the burst on its timer.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from mtt_recorder.mcap_recorder import recover

ROOT = Path(__file__).resolve().parents[2]
KILLS = 20
PARALLEL = 4
FLUSH_PERIOD_S = 0.25
LOSS_BOUND_S = 1.0

CORE_CHILD = textwrap.dedent('''
    import os, sys, time
    import numpy as np
    from mtt_msgs_py import convert as cv, qos, topics
    from mtt_recorder.mcap_recorder import McapRecorder
    from mtt_msgs_py.types import Estimate, GaussianMixture, Measurements, TGCPacket, TruthSnapshot
    from rclpy.serialization import serialize_message

    out, log, seed, chunk, compression, rate, period = sys.argv[1:8]
    rng = np.random.default_rng(int(seed))
    n, rounds = 3, 2

    def gm(m):
        a = rng.normal(size=(m, 4, 4))
        covs = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(4)
        return GaussianMixture(rng.random(m), rng.normal(scale=30, size=(m, 4)), 0.5 * (covs + np.swapaxes(covs, 1, 2)))

    def step_messages(k):
        yield topics.CLOCK, serialize_message(cv.clock_msg(k))
        yield topics.TRUTH, serialize_message(cv.truth_to_msg(TruthSnapshot(k, rng.normal(size=(4, 4)), np.arange(4))))
        for i in range(n):
            meas = Measurements(robot=i, step=k, z=rng.normal(size=(int(rng.integers(0, 8)), 2)), H=np.eye(2, 4),
                                R=np.eye(2), position=rng.normal(size=3), fov_radius=20.0)
            yield topics.measurements_topic(i), cv.measurements_to_cdr(meas)
        for r in range(rounds):
            for i in range(n):
                yield topics.tgc_topic(i), cv.tgc_packet_to_cdr(TGCPacket(i, k, r, 0, 1.0, gm(int(rng.integers(0, 5)))))
        for i in range(n):
            yield topics.estimate_topic(i), cv.estimate_to_cdr(Estimate(i, k, 0, 1.0, gm(int(rng.integers(0, 5)))))

    rec = McapRecorder(out, chunk_size=int(chunk), compression=compression, flush_period_s=float(period))
    for name, type_name in topics.all_topics(n):
        rec.add_channel(name, type_name, [qos.to_rosbag2_dict(qos.qos_for_topic(name))])
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.write(fd, b'start\\n')
    index, flushed, start, k = 0, 0, time.monotonic(), 0
    while True:
        for topic, data in step_messages(k):
            os.write(fd, f'w {index} {time.monotonic():.6f}\\n'.encode())
            rec.write(topic, data, log_time_ns=index)   # log time = write order: the test reads it back
            index += 1
            if rec.flushed_count != flushed:
                flushed = rec.flushed_count
                os.write(fd, f'f {flushed}\\n'.encode())
            wait = start + index / float(rate) - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        k += 1
''')

NODE_CHILD = textwrap.dedent('''
    import sys, time
    from pathlib import Path
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray
    from mtt_runtime.node_main import run_node
    from mtt_recorder.recorder_ros import RecorderNode
    from mtt_runtime.spinning import steady_clock

    out, ready, burst = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
    TOPIC = '/fault/data'

    def factory():
        node = RecorderNode(parameter_overrides=[
            Parameter('output', value=out), Parameter('flush_period_s', value=0.25),
            Parameter('topics', value=[TOPIC + ':std_msgs/msg/Float64MultiArray'])])
        pub = node.create_publisher(Float64MultiArray, TOPIC, 100)
        sent = [0]

        def tick():
            if (burst and sent[0] >= burst) or pub.get_subscription_count() == 0:
                return  # the burst starts once the recorder's subscription has matched
            pub.publish(Float64MultiArray(data=[float(sent[0])]))
            sent[0] += 1
            if sent[0] == burst:
                ready.with_suffix('.burst').write_text(str(sent[0]))

        node.create_timer(0.005, tick, clock=steady_clock())
        ready.write_text('ready')
        return node

    sys.exit(run_node(factory, 'recorder'))
''')


def _env() -> dict:
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['OPENBLAS_NUM_THREADS'] = '1'
    env['PYTHONPATH'] = os.pathsep.join(p for p in [str(ROOT), env.get('PYTHONPATH', '')] if p)
    return env


def _read_log(path: Path) -> tuple:
    """``(write times by index, last flushed count)`` from a child's side log."""
    times, flushed = [], 0
    for line in path.read_text().splitlines():
        parts = line.split()
        if parts[:1] == ['w'] and len(parts) == 3:
            assert int(parts[1]) == len(times)
            times.append(float(parts[2]))
        elif parts[:1] == ['f'] and len(parts) == 2:
            flushed = int(parts[1])
    return times, flushed


def _decode_fully(path: Path) -> list:
    """Log times of every message, in file order, after decoding each one with the mcap reader
    (the embedded ros2msg schema, as Foxglove does) and with rosbags; the summary is present."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        times = [m.log_time for _, _, m, decoded in reader.iter_decoded_messages(log_time_order=False)
                 if decoded is not None]
    assert summary.statistics.message_count == len(times)
    assert sum(len(ix.message_index_offsets) > 0 for ix in summary.chunk_indexes) == len(summary.chunk_indexes)
    count = 0
    with AnyReader([path]) as bag:
        for conn, _, raw in bag.messages():
            bag.deserialize(raw, conn.msgtype)
            count += 1
    assert count == len(times)
    return times


def _kill_plan() -> list:
    rng = np.random.default_rng(1416)
    plan = []
    for i in range(KILLS):
        plan.append({'seed': i, 'after_s': float(rng.uniform(0.05, 2.0)),
                     # size-bound chunks (16 KiB) and time-bound ones (1 MiB never fills)
                     'chunk': 16_384 if i % 2 else 1 << 20, 'compression': ('zstd', 'lz4', 'none')[i % 3],
                     'rate': float(rng.choice([200.0, 500.0]))})
    return plan


def _start_core(tmp: Path, job: dict) -> dict:
    out, log = tmp / f'kill{job["seed"]}.mcap', tmp / f'kill{job["seed"]}.log'
    proc = subprocess.Popen([sys.executable, '-c', CORE_CHILD, str(out), str(log), str(job['seed']),
                             str(job['chunk']), job['compression'], str(job['rate']), str(FLUSH_PERIOD_S)],
                            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return dict(job, proc=proc, out=out, log=log, started=None, killed=None)


def test_sigkill_at_twenty_moments_recovers_every_message_up_to_the_last_flush(tmp_path):
    jobs = [_start_core(tmp_path, job) for job in _kill_plan()[:PARALLEL]]
    pending = _kill_plan()[PARALLEL:]
    done, results = [], []
    deadline = time.monotonic() + 240
    while jobs:
        assert time.monotonic() < deadline, 'children did not start'
        for job in list(jobs):
            now = time.monotonic()
            if job['started'] is None:
                if job['proc'].poll() is not None:
                    pytest.fail(f'child {job["seed"]} exited: {job["proc"].stderr.read().decode()[-2000:]}')
                if job['log'].exists() and job['log'].read_bytes().startswith(b'start'):
                    job['started'] = now
            elif now >= job['started'] + job['after_s']:
                job['killed'] = time.monotonic()
                job['proc'].send_signal(signal.SIGKILL)
                job['proc'].wait(timeout=30)
                jobs.remove(job)
                done.append(job)
                if pending:
                    jobs.append(_start_core(tmp_path, pending.pop(0)))
        time.sleep(0.005)
    for job in done:
        assert job['proc'].returncode == -signal.SIGKILL
        written, flushed = _read_log(job['log'])
        fixed = job['out'].with_name(job['out'].stem + '.recovered.mcap')
        report = recover(job['out'], fixed)
        assert not report.complete and report.valid_bytes <= report.total_bytes
        times = _decode_fully(fixed)
        kept = len(times)
        assert times == list(range(kept)), job['seed']              # the first M, in order
        assert flushed <= kept <= len(written), (job['seed'], flushed, kept, len(written))
        assert report.messages == kept
        # the oldest message lost was written this long before the kill
        lost_age = job['killed'] - written[kept] if kept < len(written) else 0.0
        assert lost_age < LOSS_BOUND_S, (job['seed'], lost_age)
        results.append({'seed': job['seed'], 'written': len(written), 'kept': kept, 'flushed': flushed,
                        'chunks': report.chunks, 'lost_age_s': round(lost_age, 3)})
    assert len(results) == KILLS
    assert any(r['kept'] < r['written'] for r in results)           # some kills did lose a tail
    print(json.dumps(results))
    print(f'max age of a lost message: {max(r["lost_age_s"] for r in results):.3f} s; '
          f'messages lost per kill: {[r["written"] - r["kept"] for r in results]}')


def _start_node(tmp: Path, name: str, domain: int, burst: int = 0) -> tuple:
    out, ready = tmp / f'{name}.mcap', tmp / f'{name}.ready'
    env = _env()
    env['ROS_DOMAIN_ID'] = str(domain)
    # a signal this process ignores stays ignored across exec (a handled one is reset): an
    # earlier test of the worker may have left SIGINT ignored, and a SIGINT sent before the
    # node installs its handlers would then be lost; the child starts as a shell would start it
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        proc = subprocess.Popen([sys.executable, '-c', NODE_CHILD, str(out), str(ready), str(burst)],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
    return proc, out, ready


def _wait_for(path: Path, proc, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        assert time.monotonic() < end, f'{path} never appeared'
        time.sleep(0.01)


@pytest.mark.parametrize('signals, after_ready_s', [
    ((signal.SIGINT,), None),          # at once: before the node (or even rclpy) is up
    ((signal.SIGTERM,), 0.0),
    ((signal.SIGINT,), 0.7),
    ((signal.SIGTERM,), 1.3),
    # Ctrl-C, the orchestrator's SIGINT, then SIGTERM, 20 ms apart: the later ones repeat the request
    ((signal.SIGINT, signal.SIGINT, signal.SIGTERM), 0.0),
    ((signal.SIGINT, signal.SIGINT, signal.SIGTERM), 0.5),
    ((signal.SIGTERM, signal.SIGINT, signal.SIGTERM), 1.3),
], ids=['sigint-at-start', 'sigterm-ready', 'sigint-0.7s', 'sigterm-1.3s', 'sigint-sigint-sigterm-ready',
        'sigint-sigint-sigterm-0.5s', 'sigterm-sigint-sigterm-1.3s'])
def test_sigint_or_sigterm_at_any_moment_leaves_a_complete_file(tmp_path, domain_id, signals, after_ready_s):
    from mcap.reader import make_reader
    proc, out, ready = _start_node(tmp_path, 'stop', domain_id)
    try:
        if after_ready_s is not None:
            _wait_for(ready, proc)
            time.sleep(after_ready_s)
        for sig in signals:
            proc.send_signal(sig)
            time.sleep(0.02)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    if not out.exists():
        assert after_ready_s is None, 'a running recorder left no file'
        return
    assert proc.returncode == 0, proc.stderr.read().decode()[-2000:]
    report = recover(out, tmp_path / 'copy.mcap')
    assert report.complete, report.stopped              # ends in a data-end record: finished
    with open(out, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        count = sum(1 for _ in reader.iter_messages())
    assert count == summary.statistics.message_count == report.messages
    if after_ready_s:
        assert summary.statistics.channel_message_counts, 'no message was recorded'


def test_sigkill_after_a_burst_then_silence_keeps_the_burst(tmp_path, domain_id):
    """No new message triggers the flush: the node's timer must write the last chunk."""
    burst = 60
    proc, out, ready = _start_node(tmp_path, 'burst', domain_id, burst=burst)
    try:
        _wait_for(ready.with_suffix('.burst'), proc)
        time.sleep(1.0)        # > flush_period_s plus the timer's period (0.25 s + 0.125 s)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    report = recover(out, tmp_path / 'burst.recovered.mcap')
    assert not report.complete
    from mcap.reader import make_reader
    with open(tmp_path / 'burst.recovered.mcap', 'rb') as f:
        topics_seen = [c.topic for _, c, _ in make_reader(f).iter_messages()]
    assert topics_seen.count('/fault/data') == burst
