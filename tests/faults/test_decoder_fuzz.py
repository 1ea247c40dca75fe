"""Garbage on every subscribed topic: 10,000 mutated messages per decoder of ``convert``.

Every decoder a node calls on a subscription gets 10,000 valid messages mutated by a seeded
mutator (every other ``*_from_msg`` of :mod:`mtt_msgs_py.convert`, used on recordings, 2,000):
truncations, bit flips, huge and zero sizes, wrong layouts and labels, NaN, inf, huge and
non-integer values, senders outside the team, stale epochs, other payload kinds, big-endian
CDR, wrong Python types.
The contract checked:

* nothing but :class:`mtt_msgs_py.errors.DecodeError` comes out, and its ``field`` names a field;
* what a decoder accepts satisfies the domain's invariants, checked here independently of the
  decoders (eigenvalues of every covariance, connectivity by search, ranges), and (the first
  300 per decoder) encodes and decodes back to itself bit for bit;
* mutations that cannot leave a valid message (a truncation, another payload kind) are always
  rejected, and a valid message in big-endian CDR decodes to the little-endian result.

A second test feeds such garbage to the subscription callbacks of real tracker, base station
and world nodes (created in an rclpy context, not spun) and checks that each rejection is
counted and the node still takes the next valid message.
"""

from __future__ import annotations

import math
import struct
import time
from collections import Counter
from typing import Callable, List

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray

from mtt_msgs_py import cdr
from mtt_msgs_py import convert as cv
from mtt_msgs_py.errors import DecodeError
from mtt_bringup.fuzz_mutations import Mutator, encode_cdr
from mtt_msgs_py.types import (MATRIX_TOL, Configuration, Estimate, GaussianMixture, Measurements,
                               SensorQuality, TGCPacket, TruthSnapshot, Waypoints)

N = 5                 # team size every decoder is given
ROUNDS = 3            # max_round of the T-GC decoder
MIN_EPOCH = 1         # min_epoch of the decoders that take one
PER_DECODER = 10_000  # mutated messages per decoder a node calls on a subscription
PER_OTHER = 2_000     # per decoder only recordings are read with (truth, metrics, pose, clock, ...)
ROUND_TRIPS = 300     # accepted results re-encoded and decoded again, per decoder



# ------------------------------------------------------------------------------- valid messages


def _gm(rng: np.random.Generator, m: int) -> GaussianMixture:
    a = rng.normal(size=(m, 4, 4))
    covs = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(4)
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    return GaussianMixture(rng.random(m) * 1.7, rng.normal(scale=30.0, size=(m, 4)), covs)


def _config(n: int, epoch: int, rng: np.random.Generator) -> Configuration:
    adj = np.zeros((n, n), dtype=bool)
    for i in range(1, n):                      # a random tree, plus an extra edge
        j = int(rng.integers(i))
        adj[i, j] = adj[j, i] = True
    i, j = rng.choice(n, 2, replace=False)
    adj[i, j] = adj[j, i] = True
    deg = adj.sum(1)
    w = np.zeros((n, n))
    for i, j in zip(*np.nonzero(adj)):        # Metropolis-Hastings
        w[i, j] = 1.0 / (1 + max(deg[i], deg[j]))
    w[np.diag_indices(n)] = 1.0 - w.sum(1)
    return Configuration(epoch=epoch, start_step=int(rng.integers(0, 50)), adjacency=adj, weights=w)


def _meas(rng: np.random.Generator, q: int) -> Measurements:
    a = rng.normal(size=(2, 2))
    return Measurements(robot=int(rng.integers(N)), step=int(rng.integers(0, 100)),
                        z=rng.normal(scale=20, size=(q, 2)), H=np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]]),
                        R=a @ a.T + 0.3 * np.eye(2), position=rng.normal(size=3) * 10,
                        fov_radius=20.0 + rng.random())


class _Metrics:
    def __init__(self, rng: np.random.Generator) -> None:
        self.step = int(rng.integers(0, 100))
        self.truth_count = int(rng.integers(0, 9))
        self.ospa = list(rng.random(N) * 5)
        self.cardinality = list(rng.random(N) * 4)


# ------------------------------------------------------------------------ independent invariants


def _spd(covs: np.ndarray) -> None:
    """Symmetric to MATRIX_TOL (relative) and positive definite: a positive diagonal and a
    positive definite correlation matrix ``D^-1/2 P D^-1/2`` (scaled, so that entries of very
    different sizes do not hide the sign of the smallest eigenvalue in rounding)."""
    assert np.isfinite(covs).all()
    for c in covs.reshape(-1, covs.shape[-1], covs.shape[-1]):
        assert np.abs(c - c.T).max() <= MATRIX_TOL * max(1.0, np.abs(c).max())
        assert (c.diagonal() > 0).all()
        d = np.sqrt(c.diagonal())
        corr = c / d[:, None] / d[None, :]
        corr = 0.5 * (corr + corr.T)
        assert np.linalg.eigvalsh(corr).min() > -1e-12, np.linalg.eigvalsh(corr)


def _mixture(gm: GaussianMixture) -> None:
    m = gm.weights.shape[0]
    assert gm.weights.shape == (m,) and gm.means.shape == (m, 4) and gm.covs.shape == (m, 4, 4)
    assert np.isfinite(gm.weights).all() and (gm.weights >= 0).all() and np.isfinite(gm.means).all()
    _spd(gm.covs)


def _count(x, lo: int = 0, hi: float = math.inf) -> None:
    assert isinstance(x, (int, np.integer)) and not isinstance(x, bool) and lo <= x < hi, x


def _check_tgc(p: TGCPacket) -> None:
    _count(p.sender, 0, N)
    _count(p.step)
    _count(p.round, 0, ROUNDS)
    _count(p.epoch, MIN_EPOCH)
    assert math.isfinite(p.cardinality) and p.cardinality >= 0
    _mixture(p.tgcs)


def _check_estimate(e: Estimate) -> None:
    _count(e.robot, 0, N)
    _count(e.step)
    _count(e.epoch, MIN_EPOCH)
    assert math.isfinite(e.cardinality) and e.cardinality >= 0
    _mixture(e.tgcs)


def _check_meas(m: Measurements) -> None:
    _count(m.robot, 0, N)
    _count(m.step)
    assert m.z.ndim == 2 and m.z.shape[1] == 2 and np.isfinite(m.z).all()
    assert m.H.shape == (2, 4) and np.isfinite(m.H).all()
    assert m.position.shape == (3,) and np.isfinite(m.position).all()
    assert math.isfinite(m.fov_radius) and m.fov_radius > 0
    _spd(m.R[None])


def _connected(adj: np.ndarray) -> bool:
    """The robots with an edge form one connected graph (one without edges is out of the team)."""
    linked = np.flatnonzero(adj.any(axis=1))
    if linked.size == 0:
        return True
    adj = adj[np.ix_(linked, linked)]
    seen, todo = {0}, [0]
    while todo:
        i = todo.pop()
        for j in np.flatnonzero(adj[i]):
            if int(j) not in seen:
                seen.add(int(j))
                todo.append(int(j))
    return len(seen) == adj.shape[0]


def _check_config(c: Configuration) -> None:
    _count(c.epoch, MIN_EPOCH)
    _count(c.start_step)
    adj, w = np.asarray(c.adjacency), np.asarray(c.weights)
    assert adj.shape == w.shape == (N, N) and adj.dtype == bool
    assert not adj.diagonal().any() and (adj == adj.T).all() and _connected(adj)
    assert np.isfinite(w).all() and np.abs(w - w.T).max() <= MATRIX_TOL
    assert np.abs(w.sum(1) - 1).max() <= 1e-6 and w.diagonal().min() > 0 and w.min() >= -MATRIX_TOL
    off = ~adj & ~np.eye(N, dtype=bool)
    assert np.abs(w[off]).max(initial=0.0) <= MATRIX_TOL


def _check_truth(t: TruthSnapshot) -> None:
    _count(t.step)
    assert t.states.ndim == 2 and t.states.shape[1] == 4 and np.isfinite(t.states).all()
    ids = np.asarray(t.ids)
    assert ids.shape == (t.states.shape[0],) and (ids >= 0).all() and len(set(ids.tolist())) == ids.size


def _check_qualities(reports: list) -> None:
    for q in reports:
        _count(q.robot, 0, N)
        _count(q.step)
        assert math.isfinite(q.trace_r) and q.trace_r > 0


def _positions(p: np.ndarray, rows: int) -> None:
    assert p.shape == (rows, 3) and np.isfinite(p).all()


def _check_done(d: cv.DoneMarker) -> None:
    _count(d.step)
    if d.sender in ('base_station', 'world'):
        assert d.robot is None
    else:
        assert d.sender == f'robot_{d.robot}'
        _count(d.robot, 0, N)
    for v in (d.epoch, d.missed):
        assert v is None or v >= 0


def _check_losses(losses: list) -> None:
    assert isinstance(losses, list) and len(losses) <= N
    robots = [e['robot'] for e in losses]
    assert len(set(robots)) == len(robots)
    for e in losses:
        assert set(e) == {'step', 'robot', 'detected'} and e['detected'] in cv.LOSS_DETECTIONS
        _count(e['step'])
        _count(e['robot'], 0, N)


def _check_metrics(m: cv.StepMetrics) -> None:
    _count(m.step)
    _count(m.truth_count)
    for series in (m.ospa, m.cardinality):
        assert len(series) == N and all(math.isfinite(v) and v >= 0 for v in series)


def _same(a, b) -> bool:
    """Equal field by field, floats bit for bit."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.kind == 'f' or b.dtype.kind == 'f':
            a, b = np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64)
            return a.shape == b.shape and a.view(np.uint64).tobytes() == b.view(np.uint64).tobytes()
        return a.shape == b.shape and bool((a == b).all())
    if isinstance(a, float) or isinstance(b, float):
        return struct.pack('<d', float(a)) == struct.pack('<d', float(b))
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if hasattr(a, '__dataclass_fields__'):
        return type(a) is type(b) and all(_same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return a == b


class Case:
    """One decoder: how it is called, its valid samples, the invariants and the re-encoding of
    what it accepts."""

    def __init__(self, name: str, decode: Callable, samples: list, check: Callable,
                 encode: Callable, subscribed: bool = True) -> None:
        self.name, self.decode, self.samples, self.check, self.encode = name, decode, samples, check, encode
        self.f64 = isinstance(samples[0], Float64MultiArray)
        #: A node calls it on a subscription (else only recordings are read with it).
        self.subscribed = subscribed
        self.count = PER_DECODER if subscribed else PER_OTHER


def _cases() -> List[Case]:
    rng = np.random.default_rng(20261216)
    packets = [TGCPacket(int(rng.integers(N)), int(rng.integers(0, 90)), int(rng.integers(ROUNDS)),
                         int(rng.integers(MIN_EPOCH, 4)), float(rng.random() * 5), _gm(rng, m)) for m in (0, 1, 3, 6)]
    estimates = [Estimate(int(rng.integers(N)), int(rng.integers(0, 90)), int(rng.integers(MIN_EPOCH, 4)),
                          float(rng.random() * 5), _gm(rng, m)) for m in (0, 2, 5)]
    scans = [(_meas(rng, q), int(rng.integers(0, 4))) for q in (0, 1, 4, 9)]
    configs = [_config(N, int(rng.integers(MIN_EPOCH, 4)), rng) for _ in range(3)]
    truths = [TruthSnapshot(int(rng.integers(0, 90)), rng.normal(size=(m, 4)) * 20,
                            rng.permutation(40)[:m].astype(np.int64)) for m in (0, 1, 4)]
    qualities = [[SensorQuality(i, s, 0.5 + float(rng.random()) * i) for i in rng.permutation(N)[:k]]
                 for s, k in ((3, N), (7, 2))]
    waypoints = [(Waypoints(int(rng.integers(MIN_EPOCH, 4)), rng.normal(size=(N, 3)) * 20), int(rng.integers(0, 50)))
                 for _ in range(2)]

    return [
        Case('tgc_packet_from_msg', lambda m: cv.tgc_packet_from_msg(m, N, min_epoch=MIN_EPOCH, max_round=ROUNDS),
             [cv.tgc_packet_to_msg(p) for p in packets], _check_tgc, cv.tgc_packet_to_cdr),
        Case('estimate_from_msg', lambda m: cv.estimate_from_msg(m, N, min_epoch=MIN_EPOCH),
             [cv.estimate_to_msg(e) for e in estimates], _check_estimate, cv.estimate_to_cdr),
        Case('measurements_with_epoch_from_msg', lambda m: cv.measurements_with_epoch_from_msg(m, N),
             [cv.measurements_to_msg(s, epoch=e) for s, e in scans],
             lambda r: (_check_meas(r[0]), _count(r[1])), lambda r: cv.measurements_to_cdr(r[0], epoch=r[1])),
        Case('measurements_from_msg', lambda m: cv.measurements_from_msg(m, N),
             [cv.measurements_to_msg(s, epoch=e) for s, e in scans], _check_meas, cv.measurements_to_cdr,
             subscribed=False),
        Case('measurements_epoch', cv.measurements_epoch,
             [cv.measurements_to_msg(s, epoch=e) for s, e in scans], _count, None, subscribed=False),
        Case('configuration_from_msg', lambda m: cv.configuration_from_msg(m, N, min_epoch=MIN_EPOCH),
             [cv.configuration_to_msg(c) for c in configs], _check_config, cv.configuration_to_msg),
        Case('truth_from_msg', cv.truth_from_msg, [cv.truth_to_msg(t) for t in truths], _check_truth, cv.truth_to_msg,
             subscribed=False),
        Case('sensor_quality_from_msg', lambda m: cv.sensor_quality_from_msg(m, N),
             [cv.sensor_quality_to_msg(q, degraded=[q[0].robot]) for q in qualities], _check_qualities,
             lambda r: cv.sensor_quality_to_msg(r) if r else None),
        Case('robot_poses_from_msg', lambda m: cv.robot_poses_from_msg(m, N),
             [cv.robot_poses_to_msg(s, rng.normal(size=(N, 3)) * 30) for s in (0, 17)],
             lambda r: (_count(r.step), _positions(r.positions, N)),
             lambda r: cv.robot_poses_to_msg(r.step, r.positions)),
        Case('pose_from_msg', cv.pose_from_msg, [cv.pose_to_msg(s, rng.normal(size=3) * 30) for s in (0, 9)],
             lambda r: (_count(r[0]), _positions(r[1][None], 1)), lambda r: cv.pose_to_msg(*r), subscribed=False),
        Case('waypoints_from_msg', lambda m: cv.waypoints_from_msg(m, N, min_epoch=MIN_EPOCH),
             [cv.waypoints_to_msg(w, s) for w, s in waypoints],
             lambda r: (_count(r.epoch, MIN_EPOCH), _positions(r.positions, N)), lambda r: cv.waypoints_to_msg(r, 0)),
        Case('done_from_msg', lambda m: cv.done_from_msg(m, N),
             [cv.done_to_msg('robot_2', 4, missed=1), cv.done_to_msg('base_station', 3, epoch=2),
              cv.done_to_msg('world', 0)], _check_done,
             lambda r: cv.done_to_msg(r.sender, r.step, epoch=r.epoch, missed=r.missed)),
        Case('losses_from_msg', lambda m: cv.losses_from_msg(m, N),
             [cv.losses_to_msg([]), cv.losses_to_msg([{'step': 8, 'robot': 2, 'detected': 'timeout'},
                                                    {'step': 30, 'robot': 0, 'detected': 'timeout'}])],
             _check_losses, cv.losses_to_msg),
        Case('decision_from_msg', cv.decision_from_msg,
             [cv.decision_to_msg({'step': 4, 'robot': 1, 'edges': [[0, 1], [2, 3]], 'objective': 1.25,
                                  'status': 'optimal', 'nested': {'a': [1.5, None, True]}})],
             lambda r: isinstance(r, dict) or pytest.fail('not a dict'), cv.decision_to_msg),
        Case('metrics_from_msg', lambda m: cv.metrics_from_msg(m, N),
             [cv.metrics_to_msg(_Metrics(rng)) for _ in range(2)], _check_metrics, cv.metrics_to_msg,
             subscribed=False),
        Case('clock_to_step', cv.clock_to_step, [cv.clock_msg(s) for s in (0, 1, 12345)], _count,
             cv.clock_msg, subscribed=False),     # /clock reaches the nodes through rclpy's time source
    ]


# ------------------------------------------------------------------------------------ the tests


#: Mutations after which no message can be valid.
ALWAYS_REJECTED = ('truncate', 'other_kind')


@pytest.fixture(scope='module')
def cases() -> List[Case]:
    return _cases()


def test_valid_samples_decode_and_round_trip(cases):
    """The mutator starts from messages the decoders accept; they also survive the test's own
    CDR writer (little- and big-endian)."""
    for case in cases:
        for msg in case.samples:
            got = case.decode(msg)
            case.check(got)
            if case.f64:
                raw = serialize_message(msg)
                layout, data = cdr.decode(raw)
                parts = (layout.labels, layout.sizes, layout.strides, layout.data_offset, data)
                assert encode_cdr('<', *parts) == cdr.encode(*parts)  # padding zeroed, unlike rclpy's
                assert _same(case.decode(raw), got) and _same(case.decode(encode_cdr('>', *parts)), got)


def _run_case(case: Case, seed: int) -> Counter:
    rng = np.random.default_rng(seed)
    mutate = Mutator(rng, _OTHERS, N, MIN_EPOCH, ROUNDS)
    raws = [serialize_message(s) for s in case.samples]
    tally: Counter = Counter()
    for k in range(case.count):
        i = int(rng.integers(len(case.samples)))
        bad = mutate.f64(raws[i]) if case.f64 else mutate.ros(case.samples[i], raws[i])
        op = mutate.last
        try:
            got = case.decode(bad)  # what it returns never aliases the (restored) input
        except DecodeError as exc:
            assert isinstance(exc.field, str) and exc.field and str(exc), (case.name, op)
            assert not isinstance(exc.__cause__, BaseException) or isinstance(exc.__cause__, DecodeError), op
            tally['rejected'] += 1
            tally['rejected:' + op.split('+')[0]] += 1
            continue
        except Exception as exc:  # noqa: BLE001 - the failure this test exists to find
            pytest.fail(f'{case.name}: mutation {op!r} (#{k}) raised {type(exc).__name__}: {exc}\n'
                        f'input: {bad!r}'[:4000])
        finally:
            mutate.restore()
        tally['accepted'] += 1
        tally['accepted:' + op.split('+')[0]] += 1
        assert op.split('+')[0] not in ALWAYS_REJECTED, (case.name, op, got)
        try:
            case.check(got)
        except AssertionError as exc:
            pytest.fail(f'{case.name}: mutation {op!r} accepted an invalid result {got!r}: {exc}'[:4000])
        if op == 'big_endian':
            assert _same(got, case.decode(raws[i])), (case.name, got)
        if case.encode is not None and tally['accepted'] <= ROUND_TRIPS:
            again = case.encode(got)
            if again is not None:
                assert _same(case.decode(again), got), (case.name, op, got)
    return tally


_CASES = _cases()
#: Every valid payload of the cases: what a mutation to another payload kind swaps in.
_OTHERS = [s for c in _CASES if c.f64 for s in c.samples]


@pytest.mark.parametrize('case', _CASES, ids=[c.name for c in _CASES])
def test_ten_thousand_mutated_messages_raise_only_decode_error(case):
    """10,000 mutations for each decoder a node subscribes with, 2,000 for the others."""
    start = time.process_time()
    tally = _run_case(case, seed=sum(map(ord, case.name)))
    elapsed = time.process_time() - start
    total = tally['accepted'] + tally['rejected']
    assert total == case.count
    # the mutator reaches the rejection paths, and leaves some messages valid (a mutation that
    # keeps the value, a big-endian message, a status that is not ours, a pose's orientation,
    # which no decoder reads): the checks on accepted results are exercised too
    assert tally['rejected'] >= case.count // 5, tally
    assert tally['accepted'] >= 20, tally
    print(f'{case.name}: {tally["rejected"]} rejected, {tally["accepted"]} accepted, {elapsed:.2f} s CPU')


# ------------------------------------------------------------------- garbage through the nodes

GARBAGE_PER_CALLBACK = 150


def _garbage(case: Case, decode: Callable, count: int, seed: int) -> list:
    """``count`` mutations of ``case``'s samples that ``decode`` (the node's own call) rejects."""
    rng = np.random.default_rng(seed)
    mutate = Mutator(rng, _OTHERS, N, MIN_EPOCH, ROUNDS)
    raws = [serialize_message(s) for s in case.samples]
    out = []
    while len(out) < count:
        i = int(rng.integers(len(case.samples)))
        if case.f64:
            bad = mutate.f64(raws[i])
        else:
            # a detached copy: the node keeps nothing of it, but the list must hold each garbage
            bad = mutate.ros(case.samples[i], raws[i])
            if bad is case.samples[i]:
                try:
                    bad = deserialize_message(serialize_message(bad), type(bad))
                except Exception:  # noqa: BLE001 - a mutation rclpy cannot even serialise
                    mutate.restore()
                    continue
            mutate.restore()
        try:
            decode(bad)
        except DecodeError:
            out.append(bad)
    return out


def test_garbage_through_the_node_callbacks_is_counted_and_the_node_goes_on(context):
    """Each subscription callback of a tracker, the base station and the world gets 150
    rejected messages, then a valid one: every rejection is counted under the callback's key
    (``Throttle.counts``), nothing raises, and the valid message still takes effect."""
    from rclpy.parameter import Parameter

    from base_station.station_ros import BaseStationNode
    from sim_world.world_ros import WorldNode
    from tracker_node.tracker_ros import TrackerNode

    by_name = {c.name: c for c in _CASES}
    team = [Parameter('n_robots', value=N)]
    tracker = TrackerNode(context=context, namespace='/robot_0', parameter_overrides=team)
    station = BaseStationNode(context=context, parameter_overrides=team)
    world = WorldNode(context=context, parameter_overrides=team)
    rng = np.random.default_rng(7)
    config0 = _config(N, 0, rng)
    config0 = Configuration(epoch=0, start_step=0, adjacency=config0.adjacency, weights=config0.weights)
    neighbour = config0.neighbours(0)[0]
    scan = Measurements(robot=0, step=0, z=rng.normal(scale=10, size=(3, 2)), H=np.eye(2, 4), R=np.eye(2),
                        position=np.array([0.0, 0.0, 30.0]), fov_radius=20.0)
    packet = TGCPacket(neighbour, 0, 0, 0, 1.0, _gm(rng, 2))
    estimate = Estimate(1, 0, 0, 1.0, _gm(rng, 2))
    qualities = [SensorQuality(i, 0, 1.0 + i) for i in range(N)]
    # (node, callback, throttle key, fuzz case, the node's decoder call, valid message, took
    # effect: the world ignores estimates and done markers before its first step)
    plan = [
        (tracker, tracker.on_configuration, 'config', 'configuration_from_msg',
         lambda m: cv.configuration_from_msg(m, N, min_epoch=0), cv.configuration_to_msg(config0),
         lambda: [c.epoch for c in tracker.protocol.configs] == [0]),
        (tracker, tracker.on_tgc, 'tgc', 'tgc_packet_from_msg',
         lambda m: cv.tgc_packet_from_msg(m, N, max_round=tracker.protocol.rounds), cv.tgc_packet_to_cdr(packet),
         lambda: neighbour in tracker.protocol.inbox.get((0, 0), {})),
        (tracker, tracker.on_measurements, 'meas', 'measurements_with_epoch_from_msg',
         lambda m: cv.measurements_with_epoch_from_msg(m, N), cv.measurements_to_cdr(scan),
         lambda: tracker.protocol.step == 0 or tracker.protocol.last_step == 0),
        (tracker, tracker.on_losses, 'losses', 'losses_from_msg', lambda m: cv.losses_from_msg(m, N),
         cv.losses_to_msg([{'step': 3, 'robot': 4, 'detected': 'timeout'}]), lambda: tracker.protocol.lost_from == {4: 3}),
        (station, station.on_losses, 'losses', 'losses_from_msg', lambda m: cv.losses_from_msg(m, N),
         cv.losses_to_msg([{'step': 3, 'robot': 4, 'detected': 'timeout'}]), lambda: station.lost_from.get(4) == 3),
        (station, station.on_estimate, 'est', 'estimate_from_msg', lambda m: cv.estimate_from_msg(m, N),
         cv.estimate_to_cdr(estimate), lambda: 1 in station.estimates.get(0, {})),
        (station, station.on_diagnostics, 'diag', 'sensor_quality_from_msg',
         lambda m: cv.sensor_quality_from_msg(m, N), cv.sensor_quality_to_msg(qualities),
         lambda: len(station.qualities.get(0, {})) == N),
        (station, station.on_poses, 'poses', 'robot_poses_from_msg', lambda m: cv.robot_poses_from_msg(m, N),
         cv.robot_poses_to_msg(0, rng.normal(size=(N, 3))), lambda: 0 in station.poses),
        (world, world.on_estimate, 'est', 'estimate_from_msg', lambda m: cv.estimate_from_msg(m, N),
         cv.estimate_to_cdr(estimate), lambda: True),
        (world, world.on_done, 'done', 'done_from_msg', lambda m: cv.done_from_msg(m, N, world.period_ns),
         cv.done_to_msg('robot_1', 0), lambda: True),
        (world, world.on_waypoints, 'wp', 'waypoints_from_msg', lambda m: cv.waypoints_from_msg(m, N),
         cv.waypoints_to_msg(Waypoints(1, rng.normal(size=(N, 3))), 0), lambda: 1 in world.waypoints),
        (world, world.on_configuration, 'config', 'configuration_from_msg',
         lambda m: cv.configuration_from_msg(m, N), cv.configuration_to_msg(config0),
         lambda: world.config_latest is not None and world.config_latest.epoch == 0),
        (world, world.on_decision, 'decision', 'decision_from_msg', cv.decision_from_msg,
         cv.decision_to_msg({'step': 0, 'status': 'optimal'}), lambda: world.decisions[-1]['status'] == 'optimal'),
    ]
    try:
        for k, (node, callback, key, case, decode, valid, took_effect) in enumerate(plan):
            before = node.throttle.counts.get(key, 0)
            for bad in _garbage(by_name[case], decode, GARBAGE_PER_CALLBACK, seed=k):
                callback(bad)
            assert node.throttle.counts.get(key, 0) - before == GARBAGE_PER_CALLBACK, (node.get_name(), key)
            callback(valid)
            assert node.throttle.counts.get(key, 0) - before == GARBAGE_PER_CALLBACK, (node.get_name(), key)
            assert took_effect(), (node.get_name(), key)
    finally:
        for node in (tracker, station, world):
            node.destroy_node()
