"""The tracker's step and round protocol without ROS: each case against the core driven by hand.

A team of 3; the protocol under test drives one robot's :class:`Tracker`, its neighbours are
plain trackers that only make packets. The truth of every case is a second tracker of the same
robot, given the scan and exactly the packets that should count, by direct ``fuse`` calls.
"""

from __future__ import annotations

import numpy as np
import pytest

from tracker_node.packet_drop import packet_dropped
from mtt_msgs_py.types import Configuration, Measurements
from tracker_node.params import FilterParams
from tracker_node.round_protocol import (Listen, Log, RoundProtocol, SendDone, SendEstimate, SendPacket, SendQuality,
                                         StopListening)
from tracker_node.tracker import Tracker

N, L, TIMEOUT = 3, 2, 10.0
PARAMS = FilterParams(process_noise=0.01, clutter_rate=1.0, consensus_rounds=L)
POS = np.array([[-30.0, -30.0, 10.0], [30.0, -30.0, 10.0], [30.0, 30.0, 10.0]])
TARGETS = np.array([[-42.0, -44.0], [44.0, -42.0], [40.0, 43.0]])
H = np.hstack([np.eye(2), np.zeros((2, 2))])
#: the line 0-1-2 with Metropolis weights, from step 0
LINE = Configuration(epoch=0, start_step=0, adjacency=np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]]),
                     weights=np.array([[2 / 3, 1 / 3, 0], [1 / 3, 1 / 3, 1 / 3], [0, 1 / 3, 2 / 3]]))


def triangle(start_step: int) -> Configuration:
    """Every pair linked, equal weights: epoch 1 from ``start_step``."""
    return Configuration(epoch=1, start_step=start_step, adjacency=1 - np.eye(3, dtype=int),
                         weights=np.full((3, 3), 1 / 3))


def row(config: Configuration, robot: int) -> dict:
    return {j: float(config.weights[robot, j]) for j in range(N) if j == robot or config.adjacency[robot, j]}


def scan(robot: int, step: int) -> Measurements:
    """The targets in the robot's FOV with noise, and one clutter return."""
    rng = np.random.default_rng(100 * robot + step)
    seen = TARGETS[np.linalg.norm(TARGETS - POS[robot, :2], axis=1) <= 30.0]
    z = np.vstack([seen + rng.normal(0.0, 0.7, seen.shape), POS[robot, :2] + rng.uniform(-15, 15, (1, 2))])
    return Measurements(robot, step, z, H, 0.5 * np.eye(2), POS[robot], 30.0)


class Neighbours:
    """Packet sources: each neighbour's tracker after its own scan of the step (it does not fuse)."""

    def __init__(self, fusion: str = 'gmf') -> None:
        self.trackers = {j: Tracker(j, PARAMS, fusion) for j in range(N)}

    def step(self, k: int, epoch: int) -> dict:
        """``(sender, round) -> packet`` of step ``k``."""
        for j, t in self.trackers.items():
            t.local_update(scan(j, k))
        return {(j, r): t.packet(k, r, epoch) for j, t in self.trackers.items() for r in range(L)}


def of(actions: list, kind: type) -> list:
    return [a for a in actions if isinstance(a, kind)]


def assert_same_estimate(got, want) -> None:
    assert (got.robot, got.step, got.epoch) == (want.robot, want.step, want.epoch)
    assert got.cardinality == want.cardinality
    for name in ('weights', 'means', 'covs'):
        assert np.array_equal(getattr(got.tgcs, name), getattr(want.tgcs, name)), name


def assert_same_packet(got, want) -> None:
    assert (got.sender, got.step, got.round, got.epoch) == (want.sender, want.step, want.round, want.epoch)
    assert got.cardinality == want.cardinality
    assert np.array_equal(got.tgcs.means, want.tgcs.means) and np.array_equal(got.tgcs.weights, want.tgcs.weights)


def protocol(robot: int = 1, fusion: str = 'gmf', **kwargs) -> RoundProtocol:
    p = RoundProtocol(Tracker(robot, PARAMS, fusion), N, L, TIMEOUT, **kwargs)
    assert p.on_configuration(LINE, 0.0) == [Listen(j) for j in LINE.neighbours(robot)]
    return p


def test_a_timeout_fuses_without_the_missing_packet():
    p, nb, ref = protocol(), Neighbours(), Tracker(1, PARAMS)
    pk = nb.step(0, 0)
    [sent] = p.on_scan(scan(1, 0), 0, 100.0)
    ref.local_update(scan(1, 0))
    assert_same_packet(sent.packet, ref.packet(0, 0, 0))
    assert p.on_packet(pk[0, 0], 100.5) == []                  # robot 2 is still to come
    assert p.on_tick(100.0 + TIMEOUT - 1e-3) == []             # before the deadline
    acts = p.on_tick(100.0 + TIMEOUT + 1e-3)
    [warn] = of(acts, Log)
    assert warn.level == 'warn' and 'no packet from [2]' in warn.text
    ref.fuse(row(LINE, 1), {0: pk[0, 0]}, last=False)
    [sent] = of(acts, SendPacket)
    assert_same_packet(sent.packet, ref.packet(0, 1, 0))
    assert p.on_packet(pk[2, 1], 111.0) == []
    acts = p.on_packet(pk[0, 1], 111.0)
    ref.fuse(row(LINE, 1), {0: pk[0, 1], 2: pk[2, 1]}, last=True)
    assert [type(a) for a in acts] == [SendEstimate, SendQuality, SendDone]
    assert_same_estimate(acts[0].estimate, ref.estimate(0, 0))
    assert acts[1].quality == ref.quality(0)
    assert acts[2] == SendDone(step=0, missed=1)
    assert p.missed_total == 1 and p.fusion_log[0] == (0, 0, 0, (0,)) and p.fusion_log[1] == (0, 1, 0, (0, 2))
    # the case discriminates: with robot 2's round-0 packet the estimate would differ
    full = Tracker(1, PARAMS)
    full.local_update(scan(1, 0))
    full.fuse(row(LINE, 1), {0: pk[0, 0], 2: pk[2, 0]}, last=False)
    full.fuse(row(LINE, 1), {0: pk[0, 1], 2: pk[2, 1]}, last=True)
    assert full.estimate(0, 0).cardinality != acts[0].estimate.cardinality


def test_a_scan_before_any_configuration_waits_for_it():
    p, nb, ref = RoundProtocol(Tracker(1, PARAMS), N, L, TIMEOUT), Neighbours(), Tracker(1, PARAMS)
    pk = nb.step(0, 0)
    assert p.on_scan(scan(1, 0), 0, 1.0) == [] and not p.started
    assert p.on_packet(pk[0, 0], 1.1) == [] and p.on_packet(pk[2, 0], 1.2) == []
    acts = p.on_configuration(LINE, 2.0)
    ref.local_update(scan(1, 0))
    assert acts[:2] == [Listen(0), Listen(2)]
    assert_same_packet(acts[2].packet, ref.packet(0, 0, 0))
    ref.fuse(row(LINE, 1), {0: pk[0, 0], 2: pk[2, 0]}, last=False)   # both were in: fused at once
    assert_same_packet(acts[3].packet, ref.packet(0, 1, 0))
    assert len(acts) == 4 and p.round == 1 and p.deadline == 2.0 + TIMEOUT


def test_a_scan_ahead_of_its_configuration_waits_and_then_runs_under_it():
    """Robot 0 (an end of the line) steps 0 under the line; the scan of step 1 names epoch 1 (the
    triangle, which links it to robot 2 too) before epoch 1 arrives."""
    p, nb, ref = protocol(robot=0), Neighbours(), Tracker(0, PARAMS)
    pk = nb.step(0, 0)
    p.on_scan(scan(0, 0), 0, 0.0)
    for r in range(L):
        p.on_packet(pk[1, r], 0.0)
    ref.local_update(scan(0, 0))
    for r in range(L):
        ref.fuse(row(LINE, 0), {1: pk[1, r]}, last=r == L - 1)
    pk = nb.step(1, 1)
    assert p.on_scan(scan(0, 1), 1, 1.0) == []                 # epoch 1 is not here yet
    assert p.on_packet(pk[1, 0], 1.1) == [] and p.step is None
    acts = p.on_configuration(triangle(start_step=1), 1.5)
    assert acts[0] == Listen(2) and p.needed == [1, 2] and p.config.epoch == 1
    ref.local_update(scan(0, 1))
    [sent] = of(acts, SendPacket)
    assert_same_packet(sent.packet, ref.packet(1, 0, 1))
    p.on_packet(pk[2, 0], 1.6)
    acts = p.on_packet(pk[2, 1], 1.7) + p.on_packet(pk[1, 1], 1.8)
    for r in range(L):
        ref.fuse(row(triangle(1), 0), {1: pk[1, r], 2: pk[2, r]}, last=r == L - 1)
    [est] = of(acts, SendEstimate)
    assert_same_estimate(est.estimate, ref.estimate(1, 1))
    assert of(acts, SendDone) == [SendDone(step=1, missed=0)]


def test_subscriptions_follow_the_configurations():
    """A new neighbour is listened to as soon as its configuration arrives, an old one is let go
    at the first step of a configuration without it."""
    p, nb = protocol(robot=0), Neighbours()
    back = Configuration(epoch=2, start_step=3, adjacency=LINE.adjacency, weights=LINE.weights)
    assert p.on_configuration(triangle(start_step=2), 0.0) == [Listen(2)]
    assert p.on_configuration(triangle(start_step=2), 0.0) == []       # a copy of an epoch held
    assert p.on_configuration(back, 0.0) == []
    for k in range(4):
        pk = nb.step(k, p.config_for(k).epoch)
        acts = p.on_scan(scan(0, k), p.config_for(k).epoch, float(k))
        assert of(acts, StopListening) == ([StopListening(2)] if k == 3 else []), k
        for r in range(L):
            for j in p.config_for(k).neighbours(0):
                acts += p.on_packet(pk[j, r], float(k))
        assert of(acts, SendDone) == [SendDone(step=k, missed=0)]
    assert list(p.listening) == [1]


@pytest.mark.parametrize('fusion', ['gmf', 'gmf_flood'])
def test_an_overrun_counts_the_rounds_not_done_as_missed(fusion):
    p, nb, ref = protocol(fusion=fusion), Neighbours(fusion), Tracker(1, PARAMS, fusion)
    pk = nb.step(0, 0)
    p.on_scan(scan(1, 0), 0, 0.0)
    p.on_packet(pk[0, 0], 0.1)
    p.on_packet(pk[2, 0], 0.2)
    assert p.on_packet(pk[0, 1], 0.3) == [] and p.round == 1   # round 1 still waits for robot 2
    acts = p.on_scan(scan(1, 1), 0, 0.4)                        # the next step's scan: an overrun
    ref.local_update(scan(1, 0))
    ref.fuse(row(LINE, 1), {0: pk[0, 0], 2: pk[2, 0]}, last=False)
    ref.finish_rounds()
    assert [type(a) for a in acts] == [Log, SendEstimate, SendQuality, SendDone, SendPacket]
    assert acts[0].key == 'overrun' and 'after 1 of 2 rounds' in acts[0].text
    assert_same_estimate(acts[1].estimate, ref.estimate(0, 0))
    assert acts[3] == SendDone(step=0, missed=2)                # one round short of 2 neighbours
    ref.local_update(scan(1, 1))
    assert_same_packet(acts[4].packet, ref.packet(1, 0, 0))
    assert p.step == 1 and p.round == 0 and p.missed_total == 2 and p.inbox == {}


def test_a_robot_lost_mid_round_is_dropped_at_once():
    p, nb, ref = protocol(), Neighbours(), Tracker(1, PARAMS)
    pk = nb.step(0, 0)
    p.on_scan(scan(1, 0), 0, 0.0)
    assert p.on_packet(pk[0, 0], 0.1) == []
    acts = p.on_losses([{'robot': 2, 'step': 0, 'detected': 'timeout'}], 0.2)
    assert acts[0] == Log('info', 'robot 2 declared lost from step 0 (timeout)')
    ref.local_update(scan(1, 0))
    ref.fuse(row(LINE, 1), {0: pk[0, 0]}, last=False)
    [sent] = of(acts, SendPacket)
    assert_same_packet(sent.packet, ref.packet(0, 1, 0))
    acts = p.on_packet(pk[0, 1], 0.3)
    ref.fuse(row(LINE, 1), {0: pk[0, 1]}, last=True)
    assert_same_estimate(of(acts, SendEstimate)[0].estimate, ref.estimate(0, 0))
    assert of(acts, SendDone) == [SendDone(step=0, missed=0)]  # a lost robot is no missed packet
    # from then on robot 2 is nobody's neighbour
    pk = nb.step(1, 0)
    p.on_scan(scan(1, 1), 0, 1.0)
    assert p.needed == [0]
    acts = p.on_packet(pk[0, 0], 1.1) + p.on_packet(pk[0, 1], 1.2)
    ref.local_update(scan(1, 1))
    for r in range(L):
        ref.fuse(row(LINE, 1), {0: pk[0, r]}, last=r == L - 1)
    assert_same_estimate(of(acts, SendEstimate)[0].estimate, ref.estimate(1, 0))
    assert p.on_losses([{'robot': 2, 'step': 0, 'detected': 'timeout'}], 2.0) == []   # known already


def test_a_robot_lost_itself_takes_no_scan():
    p, nb = protocol(lost_from={1: 1}), Neighbours()
    pk = nb.step(0, 0)
    acts = p.on_scan(scan(1, 0), 0, 0.0)
    acts += [a for r in range(L) for j in (0, 2) for a in p.on_packet(pk[j, r], 0.1)]
    assert of(acts, SendDone) == [SendDone(step=0, missed=0)]
    acts = p.on_scan(scan(1, 1), 0, 1.0)
    assert [(type(a), a.key) for a in acts] == [(Log, 'meas-lost')]
    assert p.step is None and p.last_step == 0


def test_a_late_packet_of_an_old_round_is_ignored():
    p, nb, ref = protocol(), Neighbours(), Tracker(1, PARAMS)
    pk = nb.step(0, 0)
    p.on_scan(scan(1, 0), 0, 0.0)
    p.on_packet(pk[0, 0], 0.1)
    p.on_tick(TIMEOUT + 1.0)                                   # round 0 without robot 2
    assert p.on_packet(pk[2, 0], TIMEOUT + 1.5) == []          # its round-0 packet, late
    acts = p.on_packet(pk[0, 1], TIMEOUT + 2.0) + p.on_packet(pk[2, 1], TIMEOUT + 2.0)
    ref.local_update(scan(1, 0))
    ref.fuse(row(LINE, 1), {0: pk[0, 0]}, last=False)
    ref.fuse(row(LINE, 1), {0: pk[0, 1], 2: pk[2, 1]}, last=True)
    assert_same_estimate(of(acts, SendEstimate)[0].estimate, ref.estimate(0, 0))
    # a packet of the step already done: nothing happens, nothing is kept
    assert p.on_packet(pk[2, 0], TIMEOUT + 3.0) == [] and p.inbox == {}
    pk = nb.step(1, 0)
    p.on_scan(scan(1, 1), 0, 20.0)
    acts = [a for r in range(L) for j in (0, 2) for a in p.on_packet(pk[j, r], 20.0)]
    ref.local_update(scan(1, 1))
    for r in range(L):
        ref.fuse(row(LINE, 1), {0: pk[0, r], 2: pk[2, r]}, last=r == L - 1)
    assert_same_estimate(of(acts, SendEstimate)[0].estimate, ref.estimate(1, 0))
    assert p.missed_total == 1


def test_dropped_packets_are_neither_sent_nor_waited_for():
    rate, k = 0.5, 0
    # a seed whose rule drops one of robot 1's own packets and one of a neighbour's in step 0
    seed = next(s for s in range(1000)
                if any(packet_dropped(s, k, r, 1, rate) for r in range(L))
                and any(packet_dropped(s, k, r, j, rate) for r in range(L) for j in (0, 2))
                and not all(packet_dropped(s, k, r, 1, rate) for r in range(L)))
    p, nb, ref = protocol(drop_rate=rate, seed=seed), Neighbours(), Tracker(1, PARAMS)
    pk = nb.step(k, 0)
    ref.local_update(scan(1, k))
    acts = p.on_scan(scan(1, k), 0, 0.0)
    for r in range(L):
        heard = {j: pk[j, r] for j in (0, 2) if not packet_dropped(seed, k, r, j, rate)}
        for packet in heard.values():
            acts += p.on_packet(packet, 0.1)
        ref.fuse(row(LINE, 1), heard, last=r == L - 1)
    sent = [a.packet.round for a in of(acts, SendPacket)]
    assert sent == [r for r in range(L) if not packet_dropped(seed, k, r, 1, rate)]
    assert p.dropped_total == L - len(sent)
    assert_same_estimate(of(acts, SendEstimate)[0].estimate, ref.estimate(k, 0))
    assert of(acts, SendDone) == [SendDone(step=k, missed=0)]  # dropped is not missed


@pytest.mark.parametrize('kwargs, needle', [
    (dict(n=1), 'n: robot 1 is outside a team of 1'),
    (dict(rounds=0), 'rounds: must be >= 1, got 0'),
    (dict(round_timeout_s=0.0), 'round_timeout_s: must be > 0, got 0.0'),
    (dict(drop_rate=1.5), r'drop_rate: expected a probability in \[0, 1\], got 1.5'),
])
def test_bad_settings_name_the_field_and_value(kwargs, needle):
    args = dict(n=N, rounds=L, round_timeout_s=TIMEOUT)
    args.update(kwargs)
    with pytest.raises(ValueError, match=needle):
        RoundProtocol(Tracker(1, PARAMS), **args)


def test_a_configuration_older_than_one_held_is_refused():
    p = protocol()
    p.on_configuration(triangle(0), 0.0)
    with pytest.raises(ValueError, match='config.epoch: expected >= 1, got 0'):
        p.on_configuration(LINE, 0.0)
