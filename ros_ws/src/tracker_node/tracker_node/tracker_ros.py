"""ROS 2 node of one robot's tracker: a thin wrapper around :class:`tracker_node.tracker.Tracker`.

Started in the robot's namespace (``/robot_<i>``), node name ``tracker``. Per step ``k``:

1. on ``measurements`` (step k, configuration epoch e named in the scan): ``local_update``;
2. ``L`` consensus rounds: publish the round's T-GC packet on ``tgc``, wait for the round's
   packets of the neighbours under the configuration in force at ``k`` (subscribed to their
   ``/robot_<j>/tgc``), then ``fuse``; a neighbour that stays silent past ``round_timeout_s``
   is left out of that round (logged). With ``drop_rate`` > 0 the seeded message-loss rule
   (:mod:`mtt_runtime.packet_drop`, keyed by ``(seed, step, round, sender)``) decides which
   packets are dropped at the sender: the node does not publish its own dropped packets and,
   since every node evaluates the same rule, does not wait for a neighbour's. A robot lost by the
   schedule (``losses``), or declared lost by the world's liveness rule (the latched
   ``/world/losses``), is nobody's neighbour from its loss step on (a round waiting for it is
   fused without it at once), and its own node takes no scan from then;
3. publish ``estimate``, the sensor-quality report on ``/diagnostics`` and ``done``; the done
   marker counts the neighbour packets the step was fused without (``missed``: a timed-out round,
   or the rounds a real-time overrun cut short; not the dropped ones), so the world can tell a
   run that broke lockstep.

Configurations arrive on ``/base_station/configuration`` (latched); the node subscribes to a
new neighbour's topic as soon as a configuration naming it arrives, and switches at the
configuration's ``start_step``; a copy of an epoch already held (the world republishes the
configuration in force when the base station goes down) is ignored. The done marker is published
with AUTOMATIC DDS liveliness of lease ``liveliness_lease_s`` (the world's liveness rule). Malformed messages are logged (throttled) and dropped.

The hot topics skip Python message objects: scans and neighbours' T-GC packets are taken as
CDR bytes (``raw=True``) and decoded by :mod:`mtt_msgs_py.convert` straight from them, and the
node's own T-GC packets and estimates are published as bytes (``publish_raw``). The messages
on the wire are the same Float64MultiArrays.
"""

from __future__ import annotations

import sys
from collections import deque
import time
from typing import Optional

from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, Header, String
from diagnostic_msgs.msg import DiagnosticArray

from mtt_msgs_py import convert, qos, topics
from mtt_runtime.log_throttle import Throttle
from mtt_runtime.rejections import RejectionCounter, decode_or_drop
from mtt_runtime.robot_losses import losses_from_parameter
from mtt_runtime.packet_drop import packet_dropped
from mtt_runtime.ready_barrier import ReadyBarrier, declare_reader_names
from mtt_runtime.node_main import run_node
from mtt_runtime.spinning import steady_clock
from mtt_runtime.node_params import declare, declare_dataclass
from mtt_msgs_py.types import Configuration
from tracker_node.params import FilterParams
from tracker_node import fusion_rules
from tracker_node.consensus import fusion_row
from tracker_node.tracker import Tracker


#: Rounds :attr:`TrackerNode.fusion_log` keeps (about 200 bytes each).
FUSION_LOG_ROUNDS = 2000


class TrackerNode(Node):
    """One robot's distributed GM-PHD tracker on ROS topics."""

    def __init__(self, **kwargs) -> None:
        # no parameter or type-description services: they are 14 endpoints per tracker that every
        # participant of the team discovers, and the parameters are read-only, in the run's file
        kwargs.setdefault('start_parameter_services', False)
        overrides = list(kwargs.pop('parameter_overrides', None) or [])
        if not any(p.name == 'start_type_description_service' for p in overrides):
            overrides.append(Parameter('start_type_description_service', value=False))
        super().__init__('tracker', parameter_overrides=overrides, **kwargs)
        self.n = declare(self, 'n_robots', 5, 'team size n', integer_range=(1, 64))
        robot = declare(self, 'robot_id', -1, 'robot index; -1 = from the namespace /robot_<i>',
                        integer_range=(-1, 63))
        self.robot = topics.robot_index(self.get_namespace()) if robot < 0 else int(robot)
        if self.robot >= self.n:
            raise ValueError(f'robot_id: {self.robot} is outside a team of {self.n}')
        fusion = declare(self, 'fusion', 'gmf', 'fusion rule: ' + ', '.join(fusion_rules.RULES))
        fusion_rules.rule(fusion)  # ValueError naming the table's rules: main() reports a bad parameter
        self.round_timeout_s = declare(self, 'round_timeout_s', 10.0,
                                       'wall-clock wait for a neighbour packet before fusing without it [s]',
                                       floating_point_range=(0.01, 3600.0))
        self.drop_rate = declare(self, 'drop_rate', 0.0,
                                 'probability that a T-GC packet is dropped at the sender (faults.drop_rate)',
                                 floating_point_range=(0.0, 1.0))
        # the world reads the done marker's stamp with the scenario's step period
        self.period_ns = declare(self, 'step_period_ns', convert.STEP_PERIOD_NS,
                                 "sim-time length of one step [ns] (the scenario's world.dt)", integer_range=(1, 10 ** 12))
        self.seed = declare(self, 'seed', 0, "the run's seed: keys the message-loss rule",
                            integer_range=(0, 2 ** 31 - 1))
        losses = declare(self, 'losses', '[]', 'scheduled robot losses, JSON [[step, robot], ...]')
        lease = declare(self, 'liveliness_lease_s', 5.0, "the done marker's DDS liveliness lease [s] "
                        '(team.node_timeout_s; 0 = none)', floating_point_range=(0.0, 86400.0))
        #: robot -> the step it is lost from
        self.lost_from = losses_from_parameter(losses, self.n)
        #: Own T-GC packets dropped (not published) over the whole run.
        self.dropped_total = 0
        self.reader_names = declare_reader_names(self)
        params = declare_dataclass(self, FilterParams, 'filter')
        self.core = Tracker(self.robot, params, fusion)
        self.rounds = params.rounds(self.n)
        self.name = topics.robot_ns(self.robot)
        self.throttle = Throttle()
        self.rejections = RejectionCounter()

        self.configs: list = []  # received configurations, ascending epoch
        self.config: Optional[Configuration] = None
        self.step: Optional[int] = None
        self.round = 0
        self.deadline = 0.0
        self.inbox: dict = {}  # (step, round) -> {sender: TGCPacket}
        self.needed: list = []  # the current step's neighbours
        self.row: dict = {}     # the current step's fusion weights, own and neighbours'
        self.waiting_scan = None  # a scan that names an epoch not received yet
        self.missed = 0           # neighbour packets the current step was fused without
        #: Neighbour packets fused without over the whole run.
        self.missed_total = 0
        self.last_step = -1
        #: (step, round, epoch, senders fused) of the last rounds, for inspection and tests; bounded
        #: so that a long run's memory does not grow with it
        self.fusion_log: deque = deque(maxlen=FUSION_LOG_ROUNDS)

        self.pub_tgc = self.create_publisher(Float64MultiArray, topics.tgc_topic(self.robot), qos.TGC)
        self.pub_est = self.create_publisher(Float64MultiArray, topics.estimate_topic(self.robot), qos.LOCKSTEP)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.LOCKSTEP)
        self.pub_done = self.create_publisher(Header, topics.done_topic(self.robot),
                                              qos.with_liveliness(qos.LOCKSTEP, lease) if lease > 0 else qos.LOCKSTEP)
        self.sub_meas = self.create_subscription(Float64MultiArray, topics.measurements_topic(self.robot),
                                                 self.on_measurements, qos.LOCKSTEP, raw=True)
        self.sub_config = self.create_subscription(Float64MultiArray, topics.CONFIGURATION, self.on_configuration,
                                                   qos.LATCHED)
        self.sub_losses = self.create_subscription(String, topics.LOSSES, self.on_losses, qos.LATCHED)
        self.neighbour_subs: dict = {}
        # round timeouts and the barrier's graph checks: a tenth of the timeout is resolution enough
        period = min(0.25, max(0.05, self.round_timeout_s / 10))
        self.timer = self.create_timer(period, self.on_timer, clock=steady_clock())
        # announced until the first scan
        self.barrier = ReadyBarrier(self, outputs=self._barrier_outputs, inputs=self._barrier_inputs,
                                    needs=self._barrier_needs, period_s=period,
                                    started=lambda: self.last_step >= 0 or self.step is not None)

    # -- configuration --------------------------------------------------------------------

    def on_configuration(self, msg: Float64MultiArray) -> None:
        min_epoch = self.configs[-1].epoch if self.configs else 0
        config = decode_or_drop(self, 'config', 'configuration', convert.configuration_from_msg, msg, self.n, min_epoch=min_epoch)
        if config is None or (self.configs and config.epoch == self.configs[-1].epoch):
            return
        self.configs.append(config)
        self._subscribe(config.neighbours(self.robot))
        if self.waiting_scan is not None:
            scan, self.waiting_scan = self.waiting_scan, None
            self.on_measurements(scan)

    def on_losses(self, msg: String) -> None:
        """Robots the world declared lost: nobody's neighbour from their loss step on."""
        entries = decode_or_drop(self, 'losses', 'losses', convert.losses_from_msg, msg, self.n)
        if entries is None:
            return
        new = [e for e in entries if e['robot'] not in self.lost_from]
        for e in new:
            self.lost_from[e['robot']] = e['step']
            self.get_logger().info(f"robot {e['robot']} declared lost from step {e['step']} ({e['detected']})")
        if new and self.step is not None:
            self.needed = [j for j in self.needed if not self._lost(j, self.step)]
            self._try_fuse()

    def _subscribe(self, neighbours: list) -> None:
        for j in neighbours:
            if j not in self.neighbour_subs:
                self.neighbour_subs[j] = self.create_subscription(
                    Float64MultiArray, topics.tgc_topic(j), self.on_tgc, qos.TGC, raw=True)

    def _config_for(self, step: int) -> Optional[Configuration]:
        """The configuration in force at ``step``: the latest epoch whose start_step <= step."""
        best = None
        for c in self.configs:
            if c.start_step <= step:
                best = c
        return best

    def _prune_subscriptions(self) -> None:
        """Drop subscriptions to robots that are no neighbour now or in a future configuration."""
        keep = set(self.config.neighbours(self.robot))
        for c in self.configs:
            if c.epoch > self.config.epoch:
                keep.update(c.neighbours(self.robot))
        for j in [j for j in self.neighbour_subs if j not in keep]:
            self.destroy_subscription(self.neighbour_subs.pop(j))

    # -- one step ---------------------------------------------------------------------------

    def on_measurements(self, msg: bytes) -> None:
        decoded = decode_or_drop(self, 'meas', 'measurements', convert.measurements_with_epoch_from_msg, msg, self.n)
        if decoded is None:
            return
        scan, epoch = decoded
        if scan.robot != self.robot:
            self.throttle(self.get_logger().warn, 'meas-robot', f'dropped scan of robot {scan.robot}')
            return
        if self._lost(self.robot, scan.step):
            self.throttle(self.get_logger().warn, 'meas-lost', f'lost from step {self.lost_from[self.robot]}: '
                                                              f'scan of step {scan.step} ignored')
            return
        if scan.step <= self.last_step or (self.step is not None and scan.step <= self.step):
            self.throttle(self.get_logger().warn, 'meas-step',
                          f'dropped scan of step {scan.step} (last {self.last_step}, busy {self.step})')
            return
        if self.step is not None:
            # real-time mode: the next scan overran this step; publish what the rounds done so far
            # give, so the team moves on together instead of drifting onto different steps
            self.throttle(self.get_logger().warn, 'overrun',
                          f'step {self.step} overrun by the scan of step {scan.step} after '
                          f'{self.round} of {self.rounds} rounds')
            self.missed += (self.rounds - self.round) * len(self.needed)
            self.core.finish_rounds()
            self._finish_step()
        config = self._config_for(scan.step)
        if config is None or config.epoch < epoch:
            self.waiting_scan = msg  # the world is ahead of the configuration topic: wait for it
            return
        self.config = config
        self.needed = [j for j in config.neighbours(self.robot) if not self._lost(j, scan.step)]
        self.row = fusion_row(config, self.robot)
        self._prune_subscriptions()
        self.core.local_update(scan)
        self.step, self.round = scan.step, 0
        self._start_round()

    def _lost(self, robot: int, step: int) -> bool:
        return robot in self.lost_from and step >= self.lost_from[robot]

    def _dropped(self, sender: int) -> bool:
        return packet_dropped(self.seed, self.step, self.round, sender, self.drop_rate)

    def _start_round(self) -> None:
        if self._dropped(self.robot):
            self.dropped_total += 1
        else:
            packet = self.core.packet(self.step, self.round, self.config.epoch)
            self.pub_tgc.publish(convert.tgc_packet_to_cdr(packet))
        self.deadline = time.monotonic() + self.round_timeout_s
        self._try_fuse()

    def on_tgc(self, msg: bytes) -> None:
        packet = decode_or_drop(self, 'tgc', 'T-GC packet', convert.tgc_packet_from_msg, msg, self.n, max_round=self.rounds)
        if packet is None:
            return
        if packet.step <= self.last_step:
            return  # history replayed to a new subscription, or a late packet
        self.inbox.setdefault((packet.step, packet.round), {})[packet.sender] = packet
        self._try_fuse()

    def _try_fuse(self, timed_out: bool = False) -> None:
        while self.step is not None:
            needed = [j for j in self.needed if not self._dropped(j)]
            got = self.inbox.get((self.step, self.round), {})
            missing = [j for j in needed if j not in got]
            if missing and not timed_out:
                return
            if missing:
                self.get_logger().warn(f'step {self.step} round {self.round}: no packet from {missing} '
                                       f'within {self.round_timeout_s} s; fusing without them')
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
            self._start_round()
            return

    def _finish_step(self) -> None:
        k, epoch = self.step, self.config.epoch
        self.pub_est.publish(convert.estimate_to_cdr(self.core.estimate(k, epoch)))
        self.pub_diag.publish(convert.sensor_quality_to_msg([self.core.quality(k)]))
        self.pub_done.publish(convert.done_to_msg(self.name, k, self.period_ns, missed=self.missed))
        self.missed_total += self.missed
        self.last_step, self.step, self.missed = k, None, 0
        for key in [key for key in self.inbox if key[0] <= k]:
            del self.inbox[key]

    # -- readiness and timeouts -------------------------------------------------------------

    def _barrier_needs(self) -> list:
        """The ready barrier's prerequisite: the configuration of step 0."""
        return [] if self._config_for(0) is not None else [f'{topics.CONFIGURATION}: the configuration']

    def _step0_neighbours(self) -> list:
        return self._config_for(0).neighbours(self.robot)

    def _barrier_inputs(self) -> list:
        """The scans and the step-0 neighbours' T-GC packets."""
        return [self.sub_meas] + [self.neighbour_subs[j] for j in self._step0_neighbours() if j in self.neighbour_subs]

    def _barrier_outputs(self) -> list:
        """Every output and its readers: the step-0 neighbours' trackers (T-GC packets), the world
        (estimate, done), the base station (estimate, sensor quality) and the recorder if expected."""
        names, rec = self.reader_names, self.reader_names['recorder']
        world, base = names['world'], names['base_station']
        neighbours = [topics.node_fqn(topics.TRACKER_NAME, j) for j in self._step0_neighbours()]
        return [(self.pub_tgc, neighbours + rec), (self.pub_est, [world, base] + rec),
                (self.pub_diag, [base] + rec), (self.pub_done, [world] + rec)]

    def on_timer(self) -> None:
        if self.step is not None and time.monotonic() > self.deadline:
            self._try_fuse(timed_out=True)


def main(args=None) -> int:
    """Console script ``tracker``: ``tracker --ros-args -r __ns:=/robot_0 --params-file team.yaml``."""
    return run_node(TrackerNode, 'tracker', args)


if __name__ == '__main__':
    sys.exit(main())
