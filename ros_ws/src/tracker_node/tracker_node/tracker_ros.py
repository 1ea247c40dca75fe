"""ROS 2 node of one robot's tracker: :class:`tracker_node.round_protocol.RoundProtocol` on topics.

Started in the robot's namespace (``/robot_<i>``), node name ``tracker``. It decodes its inputs
(its scans on ``measurements``, the neighbours' T-GC packets on their ``/robot_<j>/tgc``, the
latched ``/base_station/configuration`` and ``/world/losses``), hands them to the protocol with
the monotonic time, a timer ticks the protocol's round deadlines, and the node carries out the
protocol's actions: its T-GC packets on ``tgc``, ``estimate``, the sensor-quality report on
``/diagnostics``, ``done``, and (un)subscribing to the neighbours' ``tgc`` topics. The done
marker is published with AUTOMATIC DDS liveliness of lease ``liveliness_lease_s`` (the world's
liveness rule). Malformed messages are logged (throttled) and dropped.

The hot topics skip Python message objects: scans and neighbours' T-GC packets are taken as
CDR bytes (``raw=True``) and decoded by :mod:`mtt_msgs_py.convert` straight from them, and the
node's own T-GC packets and estimates are published as bytes (``publish_raw``). The messages
on the wire are the same Float64MultiArrays. Trackers of one process may share a
:class:`~tracker_node.packet_cache.PacketCache`, which validates a packet they all receive once.
"""

from __future__ import annotations

import sys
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
from tracker_node.packet_drop import packet_dropped
from mtt_runtime.ready_barrier import ReadyBarrier, declare_reader_names
from mtt_runtime.node_main import run_node
from mtt_runtime.spinning import steady_clock
from mtt_runtime.node_params import declare, declare_dataclass
from mtt_msgs_py.types import Configuration
from tracker_node.params import FilterParams
from tracker_node import fusion_rules
from tracker_node import round_protocol as rp
from tracker_node.packet_cache import PacketCache
from tracker_node.tracker import Tracker


class TrackerNode(Node):
    """One robot's distributed GM-PHD tracker on ROS topics.

    Parameters
    ----------
    packet_cache : PacketCache, optional
        Shared by the trackers of one process: decodes each neighbour packet once for all of
        them. Without it the node decodes every packet itself.
    **kwargs
        For ``rclpy.node.Node`` (``context``, ``namespace``, ``parameter_overrides``, ...).
    """

    def __init__(self, packet_cache: Optional[PacketCache] = None, **kwargs) -> None:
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
        round_timeout_s = declare(self, 'round_timeout_s', 10.0,
                                  'wall-clock wait for a neighbour packet before fusing without it [s]',
                                  floating_point_range=(0.01, 3600.0))
        drop_rate = declare(self, 'drop_rate', 0.0,
                            'probability that a T-GC packet is dropped at the sender (faults.drop_rate)',
                            floating_point_range=(0.0, 1.0))
        # the world reads the done marker's stamp with the scenario's step period
        self.period_ns = declare(self, 'step_period_ns', convert.STEP_PERIOD_NS,
                                 "sim-time length of one step [ns] (the scenario's world.dt)", integer_range=(1, 10 ** 12))
        seed = declare(self, 'seed', 0, "the run's seed: keys the message-loss rule", integer_range=(0, 2 ** 31 - 1))
        losses = declare(self, 'losses', '[]', 'scheduled robot losses, JSON [[step, robot], ...]')
        lease = declare(self, 'liveliness_lease_s', 5.0, "the done marker's DDS liveliness lease [s] "
                        '(team.node_timeout_s; 0 = none)', floating_point_range=(0.0, 86400.0))
        self.reader_names = declare_reader_names(self)
        params = declare_dataclass(self, FilterParams, 'filter')
        self.protocol = rp.RoundProtocol(Tracker(self.robot, params, fusion), self.n, params.rounds(self.n),
                                         round_timeout_s, drop_rate, seed, losses_from_parameter(losses, self.n))
        self.decode_tgc = packet_cache.decode if packet_cache is not None else convert.tgc_packet_from_msg
        self.name = topics.robot_ns(self.robot)
        self.throttle = Throttle()
        self.rejections = RejectionCounter()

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
        period = min(0.25, max(0.05, round_timeout_s / 10))
        self.timer = self.create_timer(period, self.on_timer, clock=steady_clock())
        # announced until the first scan
        self.barrier = ReadyBarrier(self, outputs=self._barrier_outputs, inputs=self._barrier_inputs,
                                    needs=self._barrier_needs, period_s=period, started=lambda: self.protocol.started)

    # -- inputs -----------------------------------------------------------------------------

    def on_configuration(self, msg: Float64MultiArray) -> None:
        config = decode_or_drop(self, 'config', 'configuration', convert.configuration_from_msg, msg, self.n,
                                min_epoch=self.protocol.min_epoch)
        if config is not None:
            self._act(self.protocol.on_configuration(config, time.monotonic()))

    def on_losses(self, msg: String) -> None:
        entries = decode_or_drop(self, 'losses', 'losses', convert.losses_from_msg, msg, self.n)
        if entries is not None:
            self._act(self.protocol.on_losses(entries, time.monotonic()))

    def on_measurements(self, msg: bytes) -> None:
        decoded = decode_or_drop(self, 'meas', 'measurements', convert.measurements_with_epoch_from_msg, msg, self.n)
        if decoded is not None:
            self._act(self.protocol.on_scan(*decoded, time.monotonic()))

    def on_tgc(self, msg: bytes) -> None:
        packet = decode_or_drop(self, 'tgc', 'T-GC packet', self.decode_tgc, msg, self.n, max_round=self.protocol.rounds)
        if packet is not None:
            self._act(self.protocol.on_packet(packet, time.monotonic()))

    def on_timer(self) -> None:
        self._act(self.protocol.on_tick(time.monotonic()))

    # -- outputs ----------------------------------------------------------------------------

    def _act(self, actions: list) -> None:
        for a in actions:
            if isinstance(a, rp.SendPacket):
                self.pub_tgc.publish(convert.tgc_packet_to_cdr(a.packet))
            elif isinstance(a, rp.SendEstimate):
                self.pub_est.publish(convert.estimate_to_cdr(a.estimate))
            elif isinstance(a, rp.SendQuality):
                self.pub_diag.publish(convert.sensor_quality_to_msg([a.quality]))
            elif isinstance(a, rp.SendDone):
                self.pub_done.publish(convert.done_to_msg(self.name, a.step, self.period_ns, missed=a.missed))
            elif isinstance(a, rp.Listen):
                if a.robot not in self.neighbour_subs:
                    self.neighbour_subs[a.robot] = self.create_subscription(
                        Float64MultiArray, topics.tgc_topic(a.robot), self.on_tgc, qos.TGC, raw=True)
            elif isinstance(a, rp.StopListening):
                if a.robot in self.neighbour_subs:
                    self.destroy_subscription(self.neighbour_subs.pop(a.robot))
            elif a.key is not None:
                self.throttle(getattr(self.get_logger(), a.level), a.key, a.text)
            else:
                getattr(self.get_logger(), a.level)(a.text)

    # -- readiness --------------------------------------------------------------------------

    def _barrier_needs(self) -> list:
        """The ready barrier's prerequisite: the configuration of step 0."""
        return [] if self.protocol.config_for(0) is not None else [f'{topics.CONFIGURATION}: the configuration']

    def _step0_neighbours(self) -> list:
        return self.protocol.config_for(0).neighbours(self.robot)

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


def main(args=None) -> int:
    """Console script ``tracker``: ``tracker --ros-args -r __ns:=/robot_0 --params-file team.yaml``."""
    return run_node(TrackerNode, 'tracker', args)


if __name__ == '__main__':
    sys.exit(main())
