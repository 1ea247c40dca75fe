"""One robot's step and round protocol: when to send its T-GC packet, when to fuse, when a step is done.

Pure: decoded inputs and the time ``now`` (monotonic seconds) go in, a list of actions comes out,
which the tracker node (:mod:`tracker_node.tracker_ros`) turns into publications, subscriptions
and log lines. Per step ``k``:

1. on the scan of step k (naming configuration epoch e): :meth:`Tracker.local_update
   <tracker_node.tracker.Tracker.local_update>` under the configuration in force at ``k``; a scan
   that names an epoch not received yet waits for it (the world is ahead of the configuration
   topic);
2. ``L`` consensus rounds: send the round's T-GC packet, wait for the round's packets of the
   neighbours, then fuse; a neighbour that stays silent ``round_timeout_s`` past the start of
   the round is left out of that round. With ``drop_rate`` > 0 the seeded message-loss rule
   (:func:`tracker_node.packet_drop.packet_dropped`, keyed by ``(seed, step, round, sender)``)
   decides which packets are dropped at the sender: the robot does not send its own dropped
   packets and, since every robot evaluates the same rule, does not wait for a neighbour's. A
   robot lost (``lost_from``, or declared by :meth:`RoundProtocol.on_losses`) is nobody's
   neighbour from its loss step on (a round waiting for it is fused without it at once), and
   takes no scan from then;
3. send the estimate, the sensor-quality report and the done marker; the done marker counts the
   neighbour packets the step was fused without (``missed``: a timed-out round, or the rounds a
   real-time overrun cut short; not the dropped ones).

A scan of a later step that arrives while a step is still in its rounds (a real-time overrun)
ends that step with the rounds done so far, so the team moves on together instead of drifting
onto different steps. Packets of a step already done are ignored (history replayed to a new
subscription, or a late packet). Configurations come in ascending epoch; a copy of an epoch
already held is ignored, and the configuration in force switches at each one's ``start_step``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Deque, Dict, List, Mapping, Optional, Sequence, Tuple, Union

from tracker_node.packet_drop import check_rate, packet_dropped
from mtt_msgs_py.types import Configuration, Estimate, Measurements, SensorQuality, TGCPacket
from tracker_node.consensus import fusion_row
from tracker_node.tracker import Tracker

#: Rounds :attr:`RoundProtocol.fusion_log` keeps (about 200 bytes each).
FUSION_LOG_ROUNDS = 2000


@dataclass(frozen=True)
class SendPacket:
    """Publish this robot's T-GC packet of a round."""
    packet: TGCPacket


@dataclass(frozen=True)
class SendEstimate:
    """Publish the step's estimate."""
    estimate: Estimate


@dataclass(frozen=True)
class SendQuality:
    """Publish the step's sensor-quality report."""
    quality: SensorQuality


@dataclass(frozen=True)
class SendDone:
    """Publish the done marker of ``step``, which was fused without ``missed`` neighbour packets."""
    step: int
    missed: int


@dataclass(frozen=True)
class Listen:
    """Subscribe to robot ``robot``'s T-GC packets."""
    robot: int


@dataclass(frozen=True)
class StopListening:
    """Unsubscribe from robot ``robot``'s T-GC packets."""
    robot: int


@dataclass(frozen=True)
class Log:
    """A log line of ``level`` (``'info'`` or ``'warn'``); throttled under ``key`` when it is given."""
    level: str
    text: str
    key: Optional[str] = None


Action = Union[SendPacket, SendEstimate, SendQuality, SendDone, Listen, StopListening, Log]


class RoundProtocol:
    """The protocol of one robot's tracker ``core`` in a team of ``n`` (see the module docstring).

    Parameters
    ----------
    core : Tracker
        The robot's filter; the protocol calls its ``local_update``, ``packet``, ``fuse``,
        ``finish_rounds``, ``estimate`` and ``quality``.
    n : int
        Team size.
    rounds : int
        Consensus rounds per step, ``L``.
    round_timeout_s : float
        Wait for a neighbour's packet before a round is fused without it [s].
    drop_rate : float
        Probability that a T-GC packet is dropped at the sender, in ``[0, 1]``.
    seed : int
        The run's seed: keys the message-loss rule.
    lost_from : mapping int -> int, optional
        Scheduled losses: robot -> the step it is lost from.

    Raises
    ------
    ValueError
        Naming the parameter and its value when it is out of range.
    """

    def __init__(self, core: Tracker, n: int, rounds: int, round_timeout_s: float, drop_rate: float = 0.0,
                 seed: int = 0, lost_from: Optional[Mapping[int, int]] = None) -> None:
        if int(n) < 1 or not 0 <= core.robot < int(n):
            raise ValueError(f'n: robot {core.robot} is outside a team of {n!r}')
        if int(rounds) < 1:
            raise ValueError(f'rounds: must be >= 1, got {rounds!r}')
        if not float(round_timeout_s) > 0.0:
            raise ValueError(f'round_timeout_s: must be > 0, got {round_timeout_s!r}')
        self.core = core
        self.robot = core.robot
        self.n, self.rounds = int(n), int(rounds)
        self.round_timeout_s = float(round_timeout_s)
        self.drop_rate = check_rate(drop_rate)
        self.seed = int(seed)
        #: robot -> the step it is lost from
        self.lost_from: Dict[int, int] = dict(lost_from or {})
        #: Received configurations, ascending epoch.
        self.configs: List[Configuration] = []
        #: The configuration of the current (or last) step.
        self.config: Optional[Configuration] = None
        #: The step in its rounds, or None between steps.
        self.step: Optional[int] = None
        self.round = 0
        #: When the current round is fused without the packets still missing [s, monotonic].
        self.deadline = 0.0
        #: (step, round) -> {sender: packet}
        self.inbox: Dict[Tuple[int, int], Dict[int, TGCPacket]] = {}
        self.needed: List[int] = []     # the current step's neighbours
        self.row: Dict[int, float] = {}  # the current step's fusion weights, own and neighbours'
        #: A scan (and the epoch it names) waiting for its configuration.
        self.waiting_scan: Optional[Tuple[Measurements, int]] = None
        self.missed = 0                 # neighbour packets the current step was fused without
        #: Neighbour packets fused without over the whole run.
        self.missed_total = 0
        #: Own T-GC packets dropped (not sent) over the whole run.
        self.dropped_total = 0
        self.last_step = -1
        #: (step, round, epoch, senders fused) of the last rounds, for inspection and tests;
        #: bounded so that a long run's memory does not grow with it.
        self.fusion_log: Deque[tuple] = deque(maxlen=FUSION_LOG_ROUNDS)
        #: Robots whose packets this robot listens to (insertion order).
        self.listening: Dict[int, None] = {}
        self._out: List[Action] = []

    # -- state ------------------------------------------------------------------------------

    @property
    def min_epoch(self) -> int:
        """The oldest configuration epoch still of use (older ones are stale)."""
        return self.configs[-1].epoch if self.configs else 0

    @property
    def started(self) -> bool:
        """Whether the robot has taken its first scan."""
        return self.last_step >= 0 or self.step is not None

    def config_for(self, step: int) -> Optional[Configuration]:
        """The configuration in force at ``step``: the latest epoch whose start_step <= step."""
        best = None
        for c in self.configs:
            if c.start_step <= step:
                best = c
        return best

    def lost(self, robot: int, step: int) -> bool:
        """Whether ``robot`` is lost at ``step``."""
        return robot in self.lost_from and step >= self.lost_from[robot]

    # -- inputs -----------------------------------------------------------------------------

    def on_configuration(self, config: Configuration, now: float) -> List[Action]:
        """A configuration: listen to its new neighbours, and take a scan that waited for it."""
        if self.configs and config.epoch <= self.configs[-1].epoch:
            if config.epoch < self.configs[-1].epoch:
                raise ValueError(f'config.epoch: expected >= {self.configs[-1].epoch}, got {config.epoch}')
            return []
        self.configs.append(config)
        for j in config.neighbours(self.robot):
            if j not in self.listening:
                self.listening[j] = None
                self._out.append(Listen(j))
        if self.waiting_scan is not None:
            (scan, epoch), self.waiting_scan = self.waiting_scan, None
            self._scan(scan, epoch, now)
        return self._take()

    def on_losses(self, entries: Sequence[Mapping], now: float) -> List[Action]:
        """Robots declared lost (``{'robot', 'step', 'detected'}`` each): nobody's neighbour from their loss step on."""
        new = [e for e in entries if e['robot'] not in self.lost_from]
        for e in new:
            self.lost_from[e['robot']] = e['step']
            self._out.append(Log('info', f"robot {e['robot']} declared lost from step {e['step']} ({e['detected']})"))
        if new and self.step is not None:
            self.needed = [j for j in self.needed if not self.lost(j, self.step)]
            self._advance(now)
        return self._take()

    def on_scan(self, scan: Measurements, epoch: int, now: float) -> List[Action]:
        """This robot's scan, which names configuration epoch ``epoch``."""
        self._scan(scan, epoch, now)
        return self._take()

    def on_packet(self, packet: TGCPacket, now: float) -> List[Action]:
        """A neighbour's T-GC packet."""
        if packet.step <= self.last_step:
            return []   # history replayed to a new subscription, or a late packet
        self.inbox.setdefault((packet.step, packet.round), {})[packet.sender] = packet
        self._advance(now)
        return self._take()

    def on_tick(self, now: float) -> List[Action]:
        """The clock: a round past its deadline is fused without the packets still missing."""
        if self.step is not None and now > self.deadline:
            self._advance(now, timed_out=True)
        return self._take()

    # -- the protocol -----------------------------------------------------------------------

    def _take(self) -> List[Action]:
        out, self._out = self._out, []
        return out

    def _warn(self, key: str, text: str) -> None:
        self._out.append(Log('warn', text, key))

    def _scan(self, scan: Measurements, epoch: int, now: float) -> None:
        if scan.robot != self.robot:
            self._warn('meas-robot', f'dropped scan of robot {scan.robot}')
            return
        if self.lost(self.robot, scan.step):
            self._warn('meas-lost', f'lost from step {self.lost_from[self.robot]}: scan of step {scan.step} ignored')
            return
        if scan.step <= self.last_step or (self.step is not None and scan.step <= self.step):
            self._warn('meas-step', f'dropped scan of step {scan.step} (last {self.last_step}, busy {self.step})')
            return
        if self.step is not None:
            self._warn('overrun', f'step {self.step} overrun by the scan of step {scan.step} after '
                                  f'{self.round} of {self.rounds} rounds')
            self.missed += (self.rounds - self.round) * len(self.needed)
            self.core.finish_rounds()
            self._finish_step()
        config = self.config_for(scan.step)
        if config is None or config.epoch < epoch:
            self.waiting_scan = (scan, epoch)
            return
        self.config = config
        self.needed = [j for j in config.neighbours(self.robot) if not self.lost(j, scan.step)]
        self.row = fusion_row(config, self.robot)
        self._stop_listening()
        self.core.local_update(scan)
        self.step, self.round = scan.step, 0
        self._send(now)
        self._advance(now)

    def _stop_listening(self) -> None:
        """Stop listening to robots that are no neighbour now or in a future configuration."""
        keep = set(self.config.neighbours(self.robot))
        for c in self.configs:
            if c.epoch > self.config.epoch:
                keep.update(c.neighbours(self.robot))
        for j in [j for j in self.listening if j not in keep]:
            del self.listening[j]
            self._out.append(StopListening(j))

    def _dropped(self, sender: int) -> bool:
        return packet_dropped(self.seed, self.step, self.round, sender, self.drop_rate)

    def _send(self, now: float) -> None:
        """Start the current round: send the own packet unless the rule drops it; set the deadline."""
        if self._dropped(self.robot):
            self.dropped_total += 1
        else:
            self._out.append(SendPacket(self.core.packet(self.step, self.round, self.config.epoch)))
        self.deadline = now + self.round_timeout_s

    def _advance(self, now: float, timed_out: bool = False) -> None:
        """Fuse every round whose packets are all in (or whose deadline passed), in order."""
        while self.step is not None:
            needed = [j for j in self.needed if not self._dropped(j)]
            got = self.inbox.get((self.step, self.round), {})
            missing = [j for j in needed if j not in got]
            if missing and not timed_out:
                return
            if missing:
                self._out.append(Log('warn', f'step {self.step} round {self.round}: no packet from {missing} '
                                             f'within {self.round_timeout_s} s; fusing without them'))
            good = {j: p for j, p in got.items() if j in needed and p.epoch == self.config.epoch}
            self.missed += len(needed) - len(good)
            self.core.fuse(dict(self.row), good, last=self.round == self.rounds - 1)
            self.fusion_log.append((self.step, self.round, self.config.epoch, tuple(sorted(good))))
            self.inbox.pop((self.step, self.round), None)
            self.round += 1
            timed_out = False
            if self.round >= self.rounds:
                self._finish_step()
                return
            self._send(now)

    def _finish_step(self) -> None:
        k, epoch = self.step, self.config.epoch
        self._out += [SendEstimate(self.core.estimate(k, epoch)), SendQuality(self.core.quality(k)),
                      SendDone(k, self.missed)]
        self.missed_total += self.missed
        self.last_step, self.step, self.missed = k, None, 0
        for key in [key for key in self.inbox if key[0] <= k]:
            del self.inbox[key]


__all__ = ['RoundProtocol', 'Action', 'SendPacket', 'SendEstimate', 'SendQuality', 'SendDone', 'Listen',
           'StopListening', 'Log', 'FUSION_LOG_ROUNDS']
