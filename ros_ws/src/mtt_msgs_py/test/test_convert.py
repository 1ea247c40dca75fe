"""Round trips (bit-exact, through CDR) and decoder validation of mtt_msgs_py.convert."""

import array
import copy
import dataclasses
import json

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, Header, String

from mtt_msgs_py import convert as cv
from mtt_msgs_py.errors import DecodeError
from mtt_msgs_py.types import (Configuration, Estimate, GaussianMixture, Measurements, RelayedSet, SensorQuality,
                               TGCPacket, TruthSnapshot, Waypoints, check_covariances)

N = 5


def cdr(msg):
    """Serialize and deserialize: what a subscriber receives."""
    return deserialize_message(serialize_message(msg), type(msg))


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def random_gm(rng, m):
    a = rng.normal(size=(m, 4, 4))
    covs = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(4)
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    return GaussianMixture(rng.random(m) * 1.7, rng.normal(scale=30.0, size=(m, 4)), covs)


def metropolis_line(n, epoch=1, start=7):
    adj = np.zeros((n, n), dtype=bool)
    for i in range(n - 1):
        adj[i, i + 1] = adj[i + 1, i] = True
    deg = adj.sum(1)
    w = np.zeros((n, n))
    for i, j in zip(*np.nonzero(adj)):
        w[i, j] = 1.0 / (1 + max(deg[i], deg[j]))
    w[np.diag_indices(n)] = 1.0 - w.sum(1)
    return Configuration(epoch=epoch, start_step=start, adjacency=adj, weights=w)


def random_meas(rng, q=6):
    a = rng.normal(size=(2, 2))
    return Measurements(robot=3, step=11, z=rng.normal(scale=20, size=(q, 2)),
                        H=np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]]) + 1e-3 * rng.normal(size=(2, 4)),
                        R=a @ a.T + 0.3 * np.eye(2), position=rng.normal(size=3) * 10,
                        fov_radius=20.0 + rng.random())


# --------------------------------------------------------------------------- round trips

@pytest.mark.parametrize('m', [0, 1, 7])
def test_tgc_packet_round_trip_bit_exact(m):
    rng = np.random.default_rng(m)
    p = TGCPacket(sender=4, step=123, round=2, epoch=3, cardinality=np.pi, tgcs=random_gm(rng, m))
    q = cv.tgc_packet_from_msg(cdr(cv.tgc_packet_to_msg(p)), N, min_epoch=3, step=123, max_round=3)
    assert (q.sender, q.step, q.round, q.epoch) == (4, 123, 2, 3)
    assert bits([q.cardinality]) == bits([p.cardinality])
    for name in ('weights', 'means', 'covs'):
        assert np.array_equal(bits(getattr(q.tgcs, name)), bits(getattr(p.tgcs, name)))
    assert q.tgcs.covs.shape == (m, 4, 4)


def _relaying_packet(sizes=(3, 2, 0, 1), scans=False):
    """Robot 1's packet: its own 3 T-GCs and the sets of robots 0, 3 and 4 (sizes 2, 0, 1), with
    each robot's scan if ``scans`` (robot 3's empty)."""
    rng = np.random.default_rng(11)

    def scan(robot, q):
        return dataclasses.replace(random_meas(rng, q), robot=robot, step=8) if scans else None

    sets = tuple(RelayedSet(o, 0.25 * (o + 1), random_gm(rng, m), scan(o, 0 if o == 3 else 2 + o))
                 for o, m in zip((0, 3, 4), sizes[1:]))
    return TGCPacket(sender=1, step=8, round=2, epoch=1, cardinality=2.5, tgcs=random_gm(rng, sizes[0]),
                     relayed=sets, scan=scan(1, 3))


def _same_scan(a, b):
    assert (a.robot, a.step, a.fov_radius) == (b.robot, b.step, b.fov_radius)
    for name in ('z', 'H', 'R', 'position'):
        assert np.array_equal(bits(getattr(a, name)), bits(getattr(b, name)))


@pytest.mark.parametrize('scans', [False, True])
def test_a_relaying_packet_round_trips_bit_exact_and_a_plain_one_keeps_its_layout(scans):
    p = _relaying_packet(scans=scans)
    for received in (cdr(cv.tgc_packet_to_msg(p)), cv.tgc_packet_to_cdr(p)):
        q = cv.tgc_packet_from_msg(received, N)
        assert (q.sender, q.step, q.round, q.epoch, q.cardinality) == (1, 8, 2, 1, 2.5)
        assert [(r.origin, r.cardinality, len(r.tgcs)) for r in q.relayed] == [(0, 0.25, 2), (3, 1.0, 0), (4, 1.25, 1)]
        for a, b in zip((p.tgcs, *(r.tgcs for r in p.relayed)), (q.tgcs, *(r.tgcs for r in q.relayed))):
            for name in ('weights', 'means', 'covs'):
                assert np.array_equal(bits(getattr(a, name)), bits(getattr(b, name)))
                assert not getattr(b, name).flags.writeable
        if scans:
            for a, b in zip((p.scan, *(r.scan for r in p.relayed)), (q.scan, *(r.scan for r in q.relayed))):
                _same_scan(a, b)
        else:
            assert q.scan is None and all(r.scan is None for r in q.relayed)
    # the header, 3 values per set (and a scan record of 17 + 2q values per robot), then the rows
    msg = cv.tgc_packet_to_msg(p)
    assert msg.layout.data_offset == 5 + 2 + 3 * 3 + ((17 + 6) + (17 + 4) + 17 + (17 + 12) if scans else 0)
    assert msg.layout.dim[0].size == 3 + 2 + 0 + 1
    plain = TGCPacket(1, 8, 2, 1, 2.5, p.tgcs)
    assert cv.tgc_packet_to_msg(plain).layout.data_offset == 5
    assert cv.tgc_packet_from_msg(cv.tgc_packet_to_cdr(plain), N).relayed == ()


# without scans: header at 5-6, relayed[i] at 7 + 3 i, rows from 16 (21 values each)
@pytest.mark.parametrize('mutate, field', [
    (lambda m: _set(m, 7, 1.0), 'preamble.relayed[0].origin'),            # the sender's own id
    (lambda m: _set(m, 10, 0.0), 'preamble.relayed[1].origin'),           # not ascending (0, 0)
    (lambda m: _set(m, 7, 7.0), 'preamble.relayed[0].origin'),            # not in a team of 5
    (lambda m: _set(m, 8, -0.5), 'preamble.relayed[0].cardinality'),
    (lambda m: _set(m, 9, 2.5), 'preamble.relayed[0].count'),             # not an integer
    (lambda m: _set(m, 9, 9.0), 'layout.dim[0].size'),                    # more rows than the packet has
    (lambda m: _set(m, 5, 2.0), 'layout.data_offset'),                    # two sets announced, three there
    (lambda m: _set(m, 5, 5.0), 'preamble.relay_count'),                  # a set per robot of 5 or more
    (lambda m: _set(m, 6, 0.5), 'preamble.relay_scans'),
    (lambda m: _set(m, 6, np.nan), 'preamble.relay_scans'),
    (lambda m: _set(m, 16 + 21 * 3, -1.0), 'relayed[0].tgcs.weights[0]'),
    (lambda m: _set(m, 16 + 21 * 5 + 1 + 4 + 1, 5.0), 'relayed[2].tgcs.covs[0]'),   # P01 != P10
    (lambda m: setattr(m.layout, 'data_offset', 9) or m, 'layout.data_offset'),
])
def test_relaying_packet_rejections_name_the_field(mutate, field):
    msg = mutate(cv.tgc_packet_to_msg(_relaying_packet()))
    for received in (msg, serialize_message(msg)):
        with pytest.raises(DecodeError) as info:
            cv.tgc_packet_from_msg(received, N)
        assert info.value.field == field, str(info.value)


# with scans: the sender's scan record at 7 (count 3: 17 + 6 values), relayed[0] at 30, its scan at 33
@pytest.mark.parametrize('mutate, field', [
    (lambda m: _set(m, 7, 200.0), 'preamble.scan.count'),                 # more than the preamble holds
    (lambda m: _set(m, 7, -1.0), 'preamble.scan.count'),
    (lambda m: _set(m, 8, -2.0), 'preamble.scan.fov_radius'),
    (lambda m: _set(m, 7 + 14, 3.0), 'preamble.scan.R[0]'),               # R01 != R10
    (lambda m: _set(m, 7 + 17 + 1, np.inf), 'preamble.scan.z[0][1]'),
    (lambda m: _set(m, 33 + 13, -5.0), 'preamble.relayed[0].scan.R[0]'),  # R00 < 0: not PD
])
def test_relayed_scan_rejections_name_the_field(mutate, field):
    msg = mutate(cv.tgc_packet_to_msg(_relaying_packet(scans=True)))
    for received in (msg, serialize_message(msg)):
        with pytest.raises(DecodeError) as info:
            cv.tgc_packet_from_msg(received, N)
        assert info.value.field == field, str(info.value)


def test_estimate_round_trip_bit_exact():
    rng = np.random.default_rng(1)
    e = Estimate(robot=0, step=9, epoch=2, cardinality=1.0 / 3.0, tgcs=random_gm(rng, 4))
    f = cv.estimate_from_msg(cdr(cv.estimate_to_msg(e)), N, min_epoch=1)
    assert (f.robot, f.step, f.epoch) == (0, 9, 2)
    assert bits([f.cardinality]) == bits([e.cardinality])
    assert np.array_equal(bits(f.tgcs.covs), bits(e.tgcs.covs))
    assert np.array_equal(bits(f.tgcs.means), bits(e.tgcs.means))
    assert np.array_equal(f.positions, e.positions)


@pytest.mark.parametrize('q', [0, 6])
def test_measurements_round_trip_bit_exact(q):
    m = random_meas(np.random.default_rng(q), q)
    r = cv.measurements_from_msg(cdr(cv.measurements_to_msg(m)), N, step=11)
    assert (r.robot, r.step) == (3, 11)
    for name in ('z', 'H', 'R', 'position'):
        assert np.array_equal(bits(getattr(r, name)), bits(getattr(m, name))), name
    assert bits([r.fov_radius]) == bits([m.fov_radius])


def test_sensor_quality_round_trip_several_statuses():
    rng = np.random.default_rng(2)
    qs = [SensorQuality(robot=i, step=40, trace_r=float(rng.random() * 10 + 1e-9)) for i in range(N)]
    msg = cdr(cv.sensor_quality_to_msg(qs, degraded=[2]))
    assert msg.status[2].level == DiagnosticStatus.WARN and msg.status[0].level == DiagnosticStatus.OK
    out = cv.sensor_quality_from_msg(msg, N)
    assert [(q.robot, q.step) for q in out] == [(i, 40) for i in range(N)]
    assert bits([q.trace_r for q in out]).tolist() == bits([q.trace_r for q in qs]).tolist()


def test_sensor_quality_skips_foreign_statuses():
    msg = cv.sensor_quality_to_msg([SensorQuality(1, 3, 2.0)])
    msg.status.insert(0, DiagnosticStatus(name='some_driver: temperature', values=[KeyValue(key='t', value='x')]))
    out = cv.sensor_quality_from_msg(cdr(msg), N)
    assert [(q.robot, q.trace_r) for q in out] == [(1, 2.0)]


def test_configuration_round_trip_bit_exact():
    c = metropolis_line(N)
    # An edge with zero weight must survive: the adjacency travels explicitly.
    adj = c.adjacency.copy()
    adj[0, 4] = adj[4, 0] = True
    c = Configuration(epoch=4, start_step=10, adjacency=adj, weights=c.weights)
    d = cv.configuration_from_msg(cdr(cv.configuration_to_msg(c)), N, min_epoch=4)
    assert (d.epoch, d.start_step) == (4, 10)
    assert np.array_equal(d.adjacency, c.adjacency) and d.adjacency.dtype == bool
    assert np.array_equal(bits(d.weights), bits(c.weights))


def test_waypoints_and_poses_round_trip_bit_exact():
    rng = np.random.default_rng(3)
    pos = rng.normal(size=(N, 3)) * 40
    w = cv.waypoints_from_msg(cdr(cv.waypoints_to_msg(Waypoints(epoch=12, positions=pos), step=30)),
                              N, min_epoch=12)
    assert w.epoch == 12 and np.array_equal(bits(w.positions), bits(pos))
    rp = cv.robot_poses_from_msg(cdr(cv.robot_poses_to_msg(31, pos)), N)
    assert rp.step == 31 and np.array_equal(bits(rp.positions), bits(pos))
    step, p = cv.pose_from_msg(cdr(cv.pose_to_msg(32, pos[1])))
    assert step == 32 and np.array_equal(bits(p), bits(pos[1]))


@pytest.mark.parametrize('m', [0, 4])
def test_truth_round_trip_bit_exact(m):
    rng = np.random.default_rng(m)
    t = TruthSnapshot(step=5, states=rng.normal(size=(m, 4)) * 30, ids=np.arange(m, dtype=np.int64) * 7 + 2)
    u = cv.truth_from_msg(cdr(cv.truth_to_msg(t)))
    assert u.step == 5 and np.array_equal(u.ids, t.ids) and u.ids.dtype == np.int64
    assert np.array_equal(bits(u.states), bits(t.states))


def _same_message(raw: bytes, msg) -> None:
    """``raw`` is ``msg`` serialized: same length, same fields (padding may differ)."""
    ref = serialize_message(msg)
    assert len(raw) == len(ref)
    assert deserialize_message(raw, type(msg)) == deserialize_message(ref, type(msg))


@pytest.mark.parametrize('m', [0, 1, 7])
def test_raw_encoders_give_the_serialized_messages(m):
    rng = np.random.default_rng(20 + m)
    p = TGCPacket(sender=4, step=123, round=2, epoch=3, cardinality=np.pi, tgcs=random_gm(rng, m))
    _same_message(cv.tgc_packet_to_cdr(p), cv.tgc_packet_to_msg(p))
    e = Estimate(robot=1, step=9, epoch=2, cardinality=1.0 / 3.0, tgcs=random_gm(rng, m))
    _same_message(cv.estimate_to_cdr(e), cv.estimate_to_msg(e))
    s = random_meas(rng, m)
    _same_message(cv.measurements_to_cdr(s, epoch=5), cv.measurements_to_msg(s, epoch=5))


@pytest.mark.parametrize('m', [0, 1, 7])
def test_raw_round_trips_bit_exact(m):
    rng = np.random.default_rng(30 + m)
    p = TGCPacket(sender=4, step=123, round=2, epoch=3, cardinality=np.pi, tgcs=random_gm(rng, m))
    raw = cv.tgc_packet_to_cdr(p)
    q = cv.tgc_packet_from_msg(raw, N, min_epoch=3, step=123, max_round=3)
    assert (q.sender, q.step, q.round, q.epoch) == (4, 123, 2, 3)
    assert bits([q.cardinality]) == bits([p.cardinality])
    for name in ('weights', 'means', 'covs'):
        assert np.array_equal(bits(getattr(q.tgcs, name)), bits(getattr(p.tgcs, name)))
        arr = getattr(q.tgcs, name)
        # copies, not views on the bytes; read-only, as receivers share them
        assert not np.shares_memory(arr, np.frombuffer(raw, np.uint8)) and not arr.flags.writeable
    e = Estimate(robot=1, step=9, epoch=2, cardinality=0.1, tgcs=random_gm(rng, m))
    f = cv.estimate_from_msg(cv.estimate_to_cdr(e), N)
    assert (f.robot, f.step, f.epoch) == (1, 9, 2)
    assert f.tgcs.covs.flags.writeable and f.tgcs.means.flags.writeable
    assert np.array_equal(bits(f.tgcs.covs), bits(e.tgcs.covs))
    s = random_meas(rng, m)
    r, epoch = cv.measurements_with_epoch_from_msg(cv.measurements_to_cdr(s, epoch=6), N, step=11)
    assert epoch == 6 and cv.measurements_epoch(cv.measurements_to_cdr(s, epoch=6)) == 6
    for name in ('z', 'H', 'R', 'position'):
        assert np.array_equal(bits(getattr(r, name)), bits(getattr(s, name))), name


def test_tgc_decoding_remembers_nothing():
    """The codec is pure: the same bytes decode to equal packets, a new object each time."""
    rng = np.random.default_rng(40)
    raw = cv.tgc_packet_to_cdr(TGCPacket(sender=2, step=8, round=1, epoch=1, cardinality=1.0,
                                         tgcs=random_gm(rng, 3)))
    first, again = cv.tgc_packet_from_msg(raw, N, max_round=3), cv.tgc_packet_from_msg(raw, N, max_round=3)
    assert first is not again and first.tgcs is not again.tgcs
    assert (first.sender, first.step, first.round, first.epoch) == (again.sender, again.step, again.round, again.epoch)
    for name in ('weights', 'means', 'covs'):
        assert np.array_equal(bits(getattr(first.tgcs, name)), bits(getattr(again.tgcs, name)))


def test_template_fast_path_agrees_with_the_full_path():
    """Bytes of the expected layout are accepted by a byte template; for corrupted bytes the
    template and the full decode give the same result or the same rejected field."""
    rng = np.random.default_rng(41)
    kinds = [
        (cv.tgc_packet_to_cdr(TGCPacket(2, 3, 1, 1, 2.0, random_gm(rng, 4))), cv.TGC_LABELS, cv.TGC_PREAMBLE,
         (cv.GM_COLUMNS,)),
        (cv.estimate_to_cdr(Estimate(1, 3, 1, 2.0, random_gm(rng, 0))), cv.ESTIMATE_LABELS, cv.ESTIMATE_PREAMBLE,
         (cv.GM_COLUMNS,)),
        (cv.measurements_to_cdr(random_meas(rng, 3)), cv.MEASUREMENT_LABELS, cv.MEASUREMENT_PREAMBLE, (2,)),
        (serialize_message(cv.configuration_to_msg(metropolis_line(N))), cv.CONFIGURATION_LABELS,
         cv.CONFIGURATION_PREAMBLE, (N, N)),
    ]
    hits = 0
    for raw, labels, pre, trailing in kinds:
        assert cv._template(labels, len(pre), trailing).match(raw) is not None
        for _ in range(300):
            b = bytearray(raw)
            for _ in range(int(rng.integers(1, 3))):
                b[rng.integers(0, len(b))] = int(rng.integers(256))
            if rng.random() < 0.2:
                b = b[:rng.integers(0, len(b) + 1)] if rng.random() < 0.5 else b + bytes(int(rng.integers(1, 12)))
            b = bytes(b)
            hits += cv._template(labels, len(pre), trailing).match(b) is not None
            out = []
            for fast in (True, False):
                try:
                    p, body = cv._unpack(b, labels, pre, trailing, fast=fast)
                    out.append(('ok', p.tobytes(), body.shape, body.tobytes()))
                except DecodeError as exc:
                    out.append(('error', exc.field))
            assert out[0] == out[1]
    assert hits > 300


def test_every_float64_decoder_reads_serialized_bytes():
    """Truth and configuration travel as messages, but their decoders take bytes as well."""
    rng = np.random.default_rng(4)
    c = metropolis_line(N, epoch=2)
    d = cv.configuration_from_msg(serialize_message(cv.configuration_to_msg(c)), N, min_epoch=2)
    assert np.array_equal(bits(d.weights), bits(c.weights)) and np.array_equal(d.adjacency, c.adjacency)
    t = TruthSnapshot(step=5, states=rng.normal(size=(3, 4)), ids=np.array([4, 1, 9]))
    u = cv.truth_from_msg(serialize_message(cv.truth_to_msg(t)))
    assert np.array_equal(u.ids, t.ids) and np.array_equal(bits(u.states), bits(t.states))
    s = random_meas(rng)
    for buf in (serialize_message(cv.measurements_to_msg(s, epoch=3)), bytearray(cv.measurements_to_cdr(s, 3)),
                memoryview(cv.measurements_to_cdr(s, 3))):
        assert cv.measurements_with_epoch_from_msg(buf, N)[1] == 3


def test_done_clock_decision_round_trip():
    for sender, robot in (('robot_4', 4), ('base_station', None), ('world', None)):
        d = cv.done_from_msg(cdr(cv.done_to_msg(sender, 17)), N)
        assert (d.sender, d.step, d.robot) == (sender, 17, robot)
    assert cv.clock_to_step(cdr(cv.clock_msg(2 ** 20, period_ns=250_000_000)), period_ns=250_000_000) == 2 ** 20
    rec = {'step': 3, 'edges_added': [[0, 2]], 'weights': np.eye(2), 'objective': 0.1 + 0.2,
           'degraded': np.int64(2)}
    back = cv.decision_from_msg(cdr(cv.decision_to_msg(rec)))
    assert back['objective'] == 0.1 + 0.2 and back['weights'] == [[1.0, 0.0], [0.0, 1.0]]
    assert back['degraded'] == 2 and back['edges_added'] == [[0, 2]]


def test_step_time_exact_for_large_steps():
    for step, period in ((0, 1), (2 ** 31 - 1, 1_000_000_000), (123457, 33_333_333)):
        t = cv.step_to_time(step, period)
        assert cv.time_to_ns(t) == step * period and t.nanosec < 10 ** 9
        assert cv.time_to_step(t, period) == step
    with pytest.raises(ValueError, match='int32'):
        cv.step_to_time(2 ** 31)
    with pytest.raises(ValueError):
        cv.step_to_time(-1)


# --------------------------------------------------------------------------- targeted rejections

def _packet_msg(**kw):
    rng = np.random.default_rng(7)
    args = dict(sender=1, step=3, round=0, epoch=2, cardinality=1.5, tgcs=random_gm(rng, 3))
    args.update(kw)
    return cv.tgc_packet_to_msg(TGCPacket(**args))


def _set(msg, k, value):
    data = np.frombuffer(msg.data, dtype=np.float64).copy()
    data[k] = value
    msg.data = array.array('d', data.tobytes())
    return msg


@pytest.mark.parametrize('mutate, field', [
    (lambda m: _set(m, 0, 9.0), 'preamble.sender'),           # unknown sender (team of 5)
    (lambda m: _set(m, 0, 1.5), 'preamble.sender'),           # non-integer
    (lambda m: _set(m, 4, -1.0), 'preamble.cardinality'),
    (lambda m: _set(m, 5 + 21 + 3, np.nan), 'data[24]'),
    (lambda m: _set(m, 2, np.inf), 'preamble.round'),
    (lambda m: _set(m, 5, -0.5), 'tgcs.weights[0]'),
    (lambda m: _set(m, 5 + 5 + 1, 3.0), 'tgcs.covs[0]'),      # P01 != P10
    (lambda m: _set(m, 5 + 21 + 5, -100.0), 'tgcs.covs[1]'),  # P00 < 0: not PD
])
def test_tgc_packet_rejections_name_the_field(mutate, field):
    msg = mutate(_packet_msg())
    for received in (msg, serialize_message(msg)):  # the message, or its bytes (raw=True)
        with pytest.raises(DecodeError) as info:
            cv.tgc_packet_from_msg(received, N)
        assert info.value.field == field
        assert field in str(info.value)


def test_tgc_packet_stale_epoch_step_round():
    msg = _packet_msg(epoch=2, round=2)
    with pytest.raises(DecodeError, match='stale') as info:
        cv.tgc_packet_from_msg(msg, N, min_epoch=3)
    assert info.value.field == 'preamble.epoch'
    with pytest.raises(DecodeError) as info:
        cv.tgc_packet_from_msg(msg, N, step=4)
    assert info.value.field == 'preamble.step'
    with pytest.raises(DecodeError) as info:
        cv.tgc_packet_from_msg(msg, N, max_round=2)
    assert info.value.field == 'preamble.round'
    assert cv.tgc_packet_from_msg(msg, N, min_epoch=2, max_round=3).round == 2


def test_layout_rejections():
    msg = _packet_msg()
    msg.layout.dim[1].label = 'garbage'
    with pytest.raises(DecodeError) as info:
        cv.tgc_packet_from_msg(msg, N)
    assert info.value.field == 'layout.dim[1].label'
    # An estimate is not a packet, and vice versa.
    with pytest.raises(DecodeError) as info:
        cv.estimate_from_msg(_packet_msg(), N)
    assert info.value.field == 'layout.dim[0].label'
    msg = _packet_msg()
    msg.data = msg.data[:-1]
    with pytest.raises(DecodeError) as info:
        cv.tgc_packet_from_msg(msg, N)
    assert info.value.field == 'data'
    msg = _packet_msg()
    msg.layout.data_offset = 4
    with pytest.raises(DecodeError) as info:
        cv.tgc_packet_from_msg(msg, N)
    assert info.value.field == 'layout.data_offset'


def test_raw_layout_rejections():
    raw = cv.tgc_packet_to_cdr(TGCPacket(1, 3, 0, 2, 1.5, random_gm(np.random.default_rng(7), 3)))
    cases = [
        (raw[:3], 'cdr.encapsulation'),
        (raw[:6], 'layout.dim'),
        (raw[:20], 'layout.dim'),  # too short for two dimensions
        (raw[:8] + (999).to_bytes(4, 'little') + raw[12:], 'layout.dim[0].label'),
        (raw[:38], 'layout.dim[1].label'),
        (raw[:66], 'layout.dim[1].size'),
        (raw[:len(raw) - 1], 'data'),
        (raw + bytes(8), 'data'),
        (raw.replace(b'tgc_component', b'tgc_c0mponent'), 'layout.dim[0].label'),
        (raw.replace(b'P33', b'P44'), 'layout.dim[1].label'),
        (cv.estimate_to_cdr(Estimate(1, 3, 1, 1.0, GaussianMixture.empty())), 'layout.dim[0].label'),
        (b'\x00\x07\x00\x00' + raw[4:], 'cdr.encapsulation'),
    ]
    for buf, field in cases:
        with pytest.raises(DecodeError) as info:
            cv.tgc_packet_from_msg(buf, N)
        assert info.value.field == field, (field, info.value)


def test_configuration_rejections():
    good = cv.configuration_to_msg(metropolis_line(N, epoch=3))
    with pytest.raises(DecodeError) as info:
        cv.configuration_from_msg(good, N, min_epoch=4)
    assert info.value.field == 'preamble.epoch'
    with pytest.raises(DecodeError) as info:
        cv.configuration_from_msg(good, N + 1)
    assert info.value.field.startswith('layout.dim')
    bad = _set(copy.deepcopy(good), 3 + 1, 0.3)  # W[0,1] != W[1,0]
    with pytest.raises(DecodeError) as info:
        cv.configuration_from_msg(bad, N)
    assert info.value.field == 'configuration.weights'
    bad = _set(copy.deepcopy(good), 3 + N * N + 2, 1.0)  # adjacency[0,2] != adjacency[2,0]
    with pytest.raises(DecodeError) as info:
        cv.configuration_from_msg(bad, N)
    assert info.value.field == 'configuration.adjacency'


def test_sensor_quality_rejections():
    good = cv.sensor_quality_to_msg([SensorQuality(robot=1, step=3, trace_r=2.0)])
    cases = []
    m = copy.deepcopy(good); m.status[0].values[0].value = '7'; cases.append((m, 'status[0].values.robot'))
    m = copy.deepcopy(good); m.status[0].values[2].value = 'nan'; cases.append((m, 'status[0].values.trace_R'))
    m = copy.deepcopy(good); m.status[0].values[2].value = '-1'; cases.append((m, 'status[0].values.trace_R'))
    m = copy.deepcopy(good); m.status[0].values[1].value = '4'; cases.append((m, 'status[0].values.step'))
    m = copy.deepcopy(good); m.status[0].hardware_id = 'robot_2/sensor'; cases.append((m, 'status[0].hardware_id'))
    m = copy.deepcopy(good); m.status[0].name = 'robot_2/sensor_quality'; cases.append((m, 'status[0].name'))
    m = copy.deepcopy(good); m.header.stamp.nanosec = 5; cases.append((m, 'header.stamp'))
    for msg, field in cases:
        with pytest.raises(DecodeError) as info:
            cv.sensor_quality_from_msg(msg, N)
        assert info.value.field == field


def test_other_rejections():
    wp = cv.waypoints_to_msg(Waypoints(epoch=2, positions=np.zeros((N, 3))), step=1)
    with pytest.raises(DecodeError) as info:
        cv.waypoints_from_msg(wp, N, min_epoch=3)
    assert info.value.field == 'header.frame_id'
    with pytest.raises(DecodeError) as info:
        cv.waypoints_from_msg(wp, N - 1)
    assert info.value.field == 'poses'
    wp.poses[3].position.y = float('inf')
    with pytest.raises(DecodeError) as info:
        cv.waypoints_from_msg(wp, N)
    assert info.value.field == 'poses[3].position.y'
    with pytest.raises(DecodeError) as info:
        cv.done_from_msg(cv.done_to_msg('robot_5', 1), N)
    assert info.value.field == 'frame_id'
    with pytest.raises(DecodeError) as info:
        cv.done_from_msg(Header(frame_id='robot_05'), N)
    assert info.value.field == 'frame_id'
    with pytest.raises(DecodeError) as info:
        cv.decision_from_msg(String(data='[1, 2]'))
    assert info.value.field == 'data'
    with pytest.raises(DecodeError):
        cv.decision_from_msg(String(data='{"a": NaN}'))
    t = cv.truth_to_msg(TruthSnapshot(step=1, states=np.zeros((2, 4)), ids=np.array([3, 3])))
    with pytest.raises(DecodeError) as info:
        cv.truth_from_msg(t)
    assert info.value.field == 'data.id'
    m = cv.measurements_to_msg(random_meas(np.random.default_rng(0)))
    _set(m, 14 + 1, 5.0)  # R01 != R10
    with pytest.raises(DecodeError) as info:
        cv.measurements_from_msg(m, N)
    assert info.value.field == 'preamble.R'


# --------------------------------------------------------------------------- fuzz


def _samples():
    rng = np.random.default_rng(11)
    qs = [SensorQuality(robot=i, step=2, trace_r=1.0 + i) for i in range(N)]
    return [
        (cv.tgc_packet_to_msg(TGCPacket(2, 3, 1, 1, 2.0, random_gm(rng, 3))),
         lambda m: cv.tgc_packet_from_msg(m, N, min_epoch=1)),
        (cv.estimate_to_msg(Estimate(1, 3, 1, 2.0, random_gm(rng, 2))),
         lambda m: cv.estimate_from_msg(m, N, min_epoch=1)),
        (cv.measurements_to_msg(random_meas(rng, 3)), lambda m: cv.measurements_from_msg(m, N)),
        (cv.measurements_to_msg(random_meas(rng, 2), epoch=4), cv.measurements_epoch),
        (cv.configuration_to_msg(metropolis_line(N)), lambda m: cv.configuration_from_msg(m, N, 1)),
        (cv.truth_to_msg(TruthSnapshot(4, rng.normal(size=(3, 4)), np.arange(3))), cv.truth_from_msg),
        (cv.sensor_quality_to_msg(qs), lambda m: cv.sensor_quality_from_msg(m, N)),
        (cv.waypoints_to_msg(Waypoints(1, rng.normal(size=(N, 3))), 2), lambda m: cv.waypoints_from_msg(m, N, 1)),
        (cv.robot_poses_to_msg(2, rng.normal(size=(N, 3))), lambda m: cv.robot_poses_from_msg(m, N)),
        (cv.pose_to_msg(2, rng.normal(size=3)), cv.pose_from_msg),
        (cv.done_to_msg('robot_2', 2), lambda m: cv.done_from_msg(m, N)),
        (cv.decision_to_msg({'step': 2, 'edges': [[0, 1]]}), cv.decision_from_msg),
        (cv.clock_msg(5), cv.clock_to_step),
    ]


def _corrupt_bytes(raw, rng):
    b = bytearray(raw)
    kind = rng.integers(4)
    if kind == 0 and len(b) > 4:
        return bytes(b[:rng.integers(4, len(b))])  # truncated
    if kind == 1:
        for _ in range(rng.integers(1, 6)):
            b[rng.integers(4, len(b))] = rng.integers(256)
        return bytes(b)
    if kind == 2:
        pos = rng.integers(4, len(b) - 7) if len(b) > 12 else 4
        b[pos:pos + 8] = np.array([rng.choice([np.nan, np.inf, -np.inf, -1.0, 1e308, 0.5])]).tobytes()
        return bytes(b[:len(raw)])
    return bytes(b) + bytes(rng.integers(0, 256, size=rng.integers(1, 16), dtype=np.uint8))


def _corrupt_fields(msg, rng):
    """Field-level corruption of a message that still deserialises."""
    msg = copy.deepcopy(msg)
    if isinstance(msg, Float64MultiArray):
        choice = rng.integers(5)
        data = np.frombuffer(msg.data, dtype=np.float64).copy()
        if choice == 0 and data.size:
            data[rng.integers(data.size)] = rng.choice([np.nan, np.inf, -7.0, 1e300, 0.25, 99.0])
        elif choice == 1:
            data = data[:rng.integers(data.size + 1)]
        elif choice == 2 and msg.layout.dim:
            d = msg.layout.dim[rng.integers(len(msg.layout.dim))]
            d.label = rng.choice(['', 'x', d.label + ' ', 'component'])
        elif choice == 3 and msg.layout.dim:
            d = msg.layout.dim[rng.integers(len(msg.layout.dim))]
            d.size = int(rng.integers(0, 50))
        else:
            msg.layout.data_offset = int(rng.integers(0, 30))
        msg.data = array.array('d', data.tobytes())
    elif isinstance(msg, DiagnosticArray):
        st = msg.status[rng.integers(len(msg.status))]
        kv = st.values[rng.integers(len(st.values))]
        kv.value = str(rng.choice(['', 'nan', 'inf', '-3', '1e999', 'x', '99', '1.5', '0']))
        if rng.random() < 0.3:
            st.name = str(rng.choice(['', 'robot_x/sensor_quality', 'robot_9/sensor_quality']))
    elif isinstance(msg, (PoseArray, PoseStamped)):
        if isinstance(msg, PoseArray) and rng.random() < 0.3:
            msg.poses = msg.poses[:rng.integers(len(msg.poses))]
        elif rng.random() < 0.3:
            msg.header.frame_id = str(rng.choice(['', 'map;epoch=', 'map;epoch=-1', 'map;epoch=01', 'odom']))
        else:
            poses = msg.poses if isinstance(msg, PoseArray) else [msg.pose]
            if poses:
                poses[rng.integers(len(poses))].position.x = float(rng.choice([np.nan, np.inf]))
    elif isinstance(msg, Header):
        msg.frame_id = str(rng.choice(['', 'robot_', 'robot_99', 'robot_-1', 'base', 'robot_1_']))
        msg.stamp.nanosec = int(rng.integers(0, 10 ** 9))
    elif isinstance(msg, String):
        msg.data = str(rng.choice(['', '{', 'null', '[]', '{"a": Infinity}', '"x"', '{"a":1}' * 2, '[' * 5000]))
    elif isinstance(msg, Clock):
        msg.clock.nanosec = int(rng.integers(1, 10 ** 9))
    return msg


def test_fuzz_decoders_raise_only_decode_error():
    rng = np.random.default_rng(12345)
    samples = _samples()
    counts = {'ok': 0, 'decode_error': 0}
    for msg, decode in samples:
        decode(msg)  # the uncorrupted sample decodes
        raw = serialize_message(msg)
        for _ in range(120):
            if rng.random() < 0.5:
                try:
                    bad = deserialize_message(_corrupt_bytes(raw, rng), type(msg))
                except Exception:  # noqa: BLE001 - garbage that does not even deserialise
                    continue
            else:
                bad = _corrupt_fields(msg, rng)
            try:
                decode(bad)
                counts['ok'] += 1
            except DecodeError as exc:
                assert isinstance(exc.field, str) and exc.field
                counts['decode_error'] += 1
    # The fuzzer must actually hit the rejection paths.
    assert counts['decode_error'] > 500


def test_fuzz_raw_bytes_one_validating_path():
    """Corrupted CDR handed to the decoders as bytes (what ``raw=True`` delivers): only
    DecodeError comes out, and wherever rclpy can still deserialise the bytes, the message and
    the bytes give the same result or the same rejected field."""
    rng = np.random.default_rng(777)
    counts = {'ok': 0, 'decode_error': 0, 'compared': 0}
    for msg, decode in _samples():
        if not isinstance(msg, Float64MultiArray):
            continue
        raw = serialize_message(msg)
        for cut in range(len(raw)):  # truncated anywhere
            with pytest.raises(DecodeError):
                decode(raw[:cut])
        for _ in range(150):
            bad = _corrupt_bytes(raw, rng) if rng.random() < 0.7 else serialize_message(_corrupt_fields(msg, rng))
            try:
                got = ('ok', decode(bad))
                counts['ok'] += 1
            except DecodeError as exc:
                assert isinstance(exc.field, str) and exc.field
                got = ('error', exc.field)
                counts['decode_error'] += 1
            try:
                as_msg = deserialize_message(bad, Float64MultiArray)
            except Exception:  # noqa: BLE001 - garbage that does not even deserialise
                continue
            try:
                want = ('ok', decode(as_msg))
            except DecodeError as exc:
                want = ('error', exc.field)
            if got[0] == 'error' and got[1] == 'data' and len(bad) > len(serialize_message(as_msg)):
                continue  # trailing bytes: rclpy ignores them, the codec refuses them
            counts['compared'] += 1
            assert got[0] == want[0], (got, want)
            if got[0] == 'error':
                assert got[1] == want[1]
            else:
                assert repr(got[1]) == repr(want[1])
    assert counts['decode_error'] > 400 and counts['ok'] > 20 and counts['compared'] > 300


def test_fuzz_random_arrays_of_the_wrong_kind():
    rng = np.random.default_rng(99)
    decoders = [lambda m: cv.tgc_packet_from_msg(m, N), lambda m: cv.estimate_from_msg(m, N),
                lambda m: cv.measurements_from_msg(m, N), lambda m: cv.configuration_from_msg(m, N),
                cv.truth_from_msg]
    wrong = [String(data='{}'), Header(), DiagnosticArray(), PoseArray(), Clock(), None, 3.0, b'', b'\x00\x01',
             serialize_message(Header()), serialize_message(Float64MultiArray())]
    for decode in decoders:
        for w in wrong:
            with pytest.raises(DecodeError):
                decode(w)
        for _ in range(50):
            msg = Float64MultiArray()
            msg.data = array.array('d', rng.normal(size=rng.integers(0, 60)).tobytes())
            with pytest.raises(DecodeError):
                decode(msg)
    for decode in (lambda m: cv.sensor_quality_from_msg(m, N), lambda m: cv.waypoints_from_msg(m, N),
                   lambda m: cv.robot_poses_from_msg(m, N), cv.pose_from_msg,
                   lambda m: cv.done_from_msg(m, N), cv.decision_from_msg, cv.clock_to_step):
        for w in (Float64MultiArray(), None, 'x'):
            with pytest.raises(DecodeError):
                decode(w)


def test_decision_json_is_canonical():
    msg = cv.decision_to_msg({'b': 1, 'a': [1.5, 2]})
    assert msg.data == '{"a":[1.5,2],"b":1}'
    assert json.loads(msg.data) == {'a': [1.5, 2], 'b': 1}
    with pytest.raises(ValueError):
        cv.decision_to_msg({'x': float('nan')})


def test_scan_and_done_marker_epochs():
    m = random_meas(np.random.default_rng(5))
    msg = cdr(cv.measurements_to_msg(m, epoch=7))
    assert cv.measurements_epoch(msg) == 7
    assert cv.measurements_from_msg(msg, N).robot == 3
    bad = _set(copy.deepcopy(msg), len(cv.MEASUREMENT_PREAMBLE) - 1, 2.5)
    for decode in (cv.measurements_epoch, lambda m: cv.measurements_from_msg(m, N)):
        with pytest.raises(DecodeError) as info:
            decode(bad)
        assert info.value.field == 'preamble.epoch'
    d = cv.done_from_msg(cdr(cv.done_to_msg('base_station', 4, epoch=3)), N)
    assert (d.sender, d.step, d.robot, d.epoch) == ('base_station', 4, None, 3)
    assert cv.done_from_msg(cv.done_to_msg('robot_2', 4), N).epoch is None
    d = cv.done_from_msg(cdr(cv.done_to_msg('robot_2', 4, missed=3)), N)
    assert (d.sender, d.robot, d.epoch, d.missed) == ('robot_2', 2, None, 3)
    assert cv.done_from_msg(cv.done_to_msg('robot_2', 4, epoch=1, missed=0), N).missed == 0
    with pytest.raises(ValueError, match='missed'):
        cv.done_to_msg('robot_2', 4, missed=-1)
    for bad in ('base_station;epoch=', 'base_station;epoch=x', 'base_station;epoch=01', 'base_station;epoch=\u0663',
                'robot_1;missed=-1', 'robot_1;missed=1;missed=2', 'robot_1;lost=1', 'robot_1;missed'):
        with pytest.raises(DecodeError) as info:
            cv.done_from_msg(Header(frame_id=bad), N)
        assert info.value.field == 'frame_id'


def test_check_covariances_tolerance_and_errors():
    P = np.stack([np.diag([1.0, 2.0, 3.0, 4.0]), 5.0 * np.eye(4)])
    check_covariances('covs', P)                       # exactly symmetric
    Q = P.copy()
    Q[1, 0, 1] += 1e-9                                 # within MATRIX_TOL relative to |P| = 5
    check_covariances('covs', Q)
    Q[1, 0, 1] += 1e-3
    with pytest.raises(ValueError, match=r'covs\[1\]: not symmetric'):
        check_covariances('covs', Q)
    Q = P.copy()
    Q[0, 2, 2] = -1.0
    with pytest.raises(ValueError, match=r'covs\[0\]: not positive definite'):
        check_covariances('covs', Q)
    for bad in (np.nan, np.inf):
        Q = P.copy()
        Q[1, 3, 3] = bad
        with pytest.raises(ValueError, match='covs: contains NaN or inf'):
            check_covariances('covs', Q)
