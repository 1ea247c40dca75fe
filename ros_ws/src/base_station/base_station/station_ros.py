"""ROS 2 node of the base station: a thin wrapper around :class:`base_station.station.BaseStation`.

Publishes the initial configuration (line graph, Metropolis-Hastings weights, epoch 0) on the
latched ``/base_station/configuration``. Each step ``k`` it collects every robot's estimate, its
sensor-quality report on ``/diagnostics`` and the robot poses; then ``observe``: on a
degradation it publishes the new configuration (``start_step = k + 1``), the waypoints and the
decision record (JSON on ``/base_station/decision``, also logged); in every case it then
publishes its done marker for ``k``, which carries the configuration epoch in force from
``k + 1`` so the world waits for the matching waypoints. The done marker asserts AUTOMATIC DDS
liveliness with lease ``liveliness_lease_s`` (the world's liveness rule, ``team.node_timeout_s``).

Robots lost by the schedule (``losses``) or declared lost by the world (latched
``/world/losses``) are left out of the team from their loss step; ``observe`` reconfigures around
them.

A restarted station (``resume``: true) publishes no initial configuration: it waits for the
configuration in force on ``/base_station/configuration`` (held there by the world once the
dead station's writer lapsed), adopts it (``BaseStation.resume``: the next decision has the next
epoch). While it catches up it marks steps done without observing them: it jumps to the
newest step it holds robot poses for, and for ``CATCH_UP_S`` (0.5 s) after its first done
marker it observes nothing, since the world does not wait for a station it declared down
and a decision for a step the world has passed would start in the past. Once the world hears a
done marker it waits for the station again, so the queued steps drain within that time. It also
goes on marking steps done until every input of the team's live robots (their estimates and
sensor-quality reports, the poses) has matched its publishers and ``CATCH_UP_S`` has passed
since: a report published before its reader matched is lost to it (volatile), and the step
would wait for it for ever. From then on the station observes every step and decides as before
(its first observed reports are the traces' baseline).
"""

from __future__ import annotations

import sys
import time
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, Header, String
from mtt_msgs_py.types import Configuration

from base_station import strategies
from base_station.params import FormationParams, ReconfigParams
from base_station.station import BaseStation
from mtt_msgs_py import convert, qos, topics
from mtt_runtime.log_throttle import Throttle
from mtt_runtime.rejections import RejectionCounter, decode_or_drop
from mtt_runtime.robot_losses import losses_from_parameter
from mtt_runtime.ready_barrier import ReadyBarrier, declare_reader_names
from mtt_runtime.node_main import run_node
from mtt_runtime.node_params import declare, declare_dataclass
from tracker_node import fusion_rules


#: How long a restarted station only marks steps done after its first done marker [s]: the
#: messages queued before the world heard it take milliseconds to drain.
CATCH_UP_S = 0.5


class BaseStationNode(Node):
    """Watches sensor-quality reports, solves configuration generation, publishes decisions."""

    def __init__(self, **kwargs) -> None:
        super().__init__('base_station', **kwargs)
        self.n = declare(self, 'n_robots', 5, 'team size n', integer_range=(1, 64))
        strategy = declare(self, 'strategy', 'none', 'reconfiguration strategy: ' + ', '.join(strategies.STRATEGIES))
        strategies.strategy(strategy)  # ValueErrors naming the tables' entries: main() reports a bad parameter
        fusion = declare(self, 'fusion', 'gmf', 'fusion rule of the team: ' + ', '.join(fusion_rules.RULES))
        fusion_rules.rule(fusion)
        seed = declare(self, 'seed', 0, 'seed of the random baseline and the formation annealing',
                       integer_range=(0, 2 ** 31 - 1))
        initial = declare(self, 'initial_positions', [0.0] * (3 * self.n),
                          'initial robot positions, row-major (n x 3) [m]')
        initial = np.asarray(initial, dtype=float)
        if initial.size != 3 * self.n or not np.all(np.isfinite(initial)):
            raise ValueError(f'initial_positions: expected {3 * self.n} finite numbers, got {initial.size}')
        # a robot lost from step s sends nothing from s on; observe reconfigures around it at s
        self.lost_from = losses_from_parameter(
            declare(self, 'losses', '[]', 'scheduled robot losses, JSON [[step, robot], ...]'), self.n)
        lease = declare(self, 'liveliness_lease_s', 5.0, "the done marker's DDS liveliness lease [s] "
                        '(team.node_timeout_s; 0 = none)', floating_point_range=(0.0, 86400.0))
        self.resume = declare(self, 'resume', False, 'a restarted station: take the configuration in force '
                              'from /base_station/configuration instead of publishing epoch 0')
        self.resumed: Optional[Configuration] = None   # the configuration a restarted station took
        self.observed = False                            # a step observed: the configuration is ours
        self.caught_up_at: Optional[float] = None   # when a restarted station marked its first step done
        self.inputs_matched_at: Optional[float] = None   # when a restarted station's inputs had all matched
        self.reader_names = declare_reader_names(self)
        # the world stamps the poses, and reads the done marker, with the scenario's step period
        self.period_ns = declare(self, 'step_period_ns', convert.STEP_PERIOD_NS,
                                 "sim-time length of one step [ns] (the scenario's world.dt)", integer_range=(1, 10 ** 12))
        reconfig = declare_dataclass(self, ReconfigParams, 'reconfig')
        formation = declare_dataclass(self, FormationParams, 'formation')
        self.core = BaseStation(self.n, reconfig, formation, strategy, fusion, int(seed),
                                initial_positions=initial.reshape(self.n, 3))
        self.throttle = Throttle()
        self.rejections = RejectionCounter()
        self.estimates: dict = {}   # step -> {robot: Estimate}
        self.qualities: dict = {}   # step -> {robot: SensorQuality}
        self.poses: dict = {}       # step -> (n, 3)
        self.last_step = -1

        self.pub_config = self.create_publisher(Float64MultiArray, topics.CONFIGURATION, qos.LATCHED)
        self.pub_waypoints = self.create_publisher(PoseArray, topics.WAYPOINTS, qos.LATCHED)
        self.pub_decision = self.create_publisher(String, topics.DECISION, qos.LATCHED)
        self.pub_done = self.create_publisher(Header, topics.BASE_STATION_DONE,
                                              qos.with_liveliness(qos.LOCKSTEP, lease) if lease > 0 else qos.LOCKSTEP)
        self.subs = [self.create_subscription(Float64MultiArray, topics.estimate_topic(i), self.on_estimate,
                                              qos.LOCKSTEP) for i in range(self.n)]
        self.subs.append(self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.on_diagnostics,
                                                  qos.LOCKSTEP))
        self.subs.append(self.create_subscription(PoseArray, topics.ROBOT_POSES, self.on_poses, qos.LOCKSTEP))
        self.sub_losses = self.create_subscription(String, topics.LOSSES, self.on_losses, qos.LATCHED)
        if self.resume:
            self.sub_config = self.create_subscription(Float64MultiArray, topics.CONFIGURATION, self.on_configuration,
                                                       qos.LATCHED)
        else:
            self.pub_config.publish(convert.configuration_to_msg(self.core.configuration))
        # announced until the first estimate
        self.barrier = ReadyBarrier(
            self, inputs=self.subs, outputs=[(self.pub_done, [self.reader_names['world']] + self.reader_names['recorder'])],
            started=lambda: self.last_step >= 0 or bool(self.estimates))

    def on_configuration(self, msg: Float64MultiArray) -> None:
        """A restarted station, before its first step: adopt the newest configuration in force."""
        config = decode_or_drop(self, 'config', 'configuration', convert.configuration_from_msg, msg, self.n)
        if config is None or self.observed or (self.resumed is not None and config.epoch <= self.resumed.epoch):
            return
        self.core.resume(config)
        self.resumed = config
        self.get_logger().info(f'resumed from configuration epoch {config.epoch} (start step {config.start_step}); '
                               f'robots out of the team: {self.core.lost}')
        self._try_observe()

    def on_losses(self, msg: String) -> None:
        """Robots the world declared lost: out of the team from their loss step."""
        entries = decode_or_drop(self, 'losses', 'losses', convert.losses_from_msg, msg, self.n)
        if entries is None:
            return
        for e in entries:
            if e['robot'] not in self.lost_from:
                self.lost_from[e['robot']] = e['step']
        self._try_observe()

    def on_estimate(self, msg: Float64MultiArray) -> None:
        est = decode_or_drop(self, 'est', 'estimate', convert.estimate_from_msg, msg, self.n)
        if est is None:
            return
        if est.step > self.last_step:
            self.estimates.setdefault(est.step, {})[est.robot] = est
            self._try_observe()

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        reports = decode_or_drop(self, 'diag', 'diagnostics', convert.sensor_quality_from_msg, msg, self.n)
        if reports is None:
            return
        for q in reports:
            if q.step > self.last_step:
                self.qualities.setdefault(q.step, {})[q.robot] = q
        self._try_observe()

    def on_poses(self, msg: PoseArray) -> None:
        poses = decode_or_drop(self, 'poses', 'robot poses', convert.robot_poses_from_msg, msg, self.n,
                               self.period_ns)
        if poses is None:
            return
        if poses.step > self.last_step:
            self.poses[poses.step] = poses.positions
            self._try_observe()

    def _try_observe(self) -> None:
        if self.resume and self.resumed is None:
            return
        k = self.last_step + 1
        if self.resume and self.poses and max(self.poses) > k:
            self._catch_up(max(self.poses))
            return
        est, qual = self.estimates.get(k, {}), self.qualities.get(k, {})
        lost = sorted(i for i, step in self.lost_from.items() if step <= k)
        team = [i for i in range(self.n) if i not in lost]
        # a restarted station drains the steps queued before the world heard it, and observes
        # nothing before it hears every input of the team
        behind = self.resume and self._behind(team)
        if k in self.poses and behind:
            self._catch_up(k)
            return
        if any(i not in est or i not in qual for i in team) or k not in self.poses:
            return
        decision = self.core.observe(k, [qual[i] for i in team], [est[i] for i in team], self.poses[k], lost=lost)
        if decision is not None:
            rec = decision.record
            why = [f"robot {rec['robot']} degraded"] if rec['degraded'] else []
            if rec['lost']:
                why.append(f"robots {rec['lost']} lost, reconnecting edges {rec['reconnected']}, "
                           f"strategy for robot {rec['robot']}")
            self.get_logger().info(
                f"step {k}: {'; '.join(why)}; {rec.get('variant')} [{rec.get('status')}] "
                f"added {rec.get('added')} removed {rec.get('removed')} objective {rec.get('objective')} "
                f"gap {rec.get('gap')} in {rec.get('solve_s', 0.0):.2f} s; epoch {decision.configuration.epoch} "
                f"from step {decision.configuration.start_step}")
            self.pub_decision.publish(convert.decision_to_msg(rec))
            if decision.configuration.epoch > 0 and decision.configuration.start_step == k + 1:
                self.pub_config.publish(convert.configuration_to_msg(decision.configuration))
                self.pub_waypoints.publish(convert.waypoints_to_msg(decision.waypoints, k))
        self._step_done(k)

    def _behind(self, team: list) -> bool:
        """A restarted station: whether it still only marks steps done (module docstring)."""
        now = time.monotonic()
        if self.caught_up_at is None or now - self.caught_up_at < CATCH_UP_S:
            return True
        if self.inputs_matched_at is None:
            if not self._inputs_matched(team):
                return True
            self.inputs_matched_at = now
        return now - self.inputs_matched_at < CATCH_UP_S

    def _inputs_matched(self, team: list) -> bool:
        """Every input of ``team`` has matched a publisher: each robot's estimate, a sensor-quality
        report writer per robot, the poses."""
        estimates, diagnostics, poses = self.subs[:self.n], self.subs[self.n], self.subs[self.n + 1]
        return (all(estimates[i].get_publisher_count() >= 1 for i in team)
                and diagnostics.get_publisher_count() >= len(team) and poses.get_publisher_count() >= 1)

    def _catch_up(self, k: int) -> None:
        """A restarted station behind the world: mark step ``k`` done without observing it.

        The world steps on without a station it declared down, so steps before the newest one
        are past, and a decision made at one would start in the past; the station decides again
        from the step after the one its done marker brought the world back to waiting on.
        """
        self.get_logger().info(f'catching up: step {k} marked done without a decision (last observed '
                               f'{self.last_step})')
        if self.caught_up_at is None:
            self.caught_up_at = time.monotonic()
        self._step_done(k)

    def _step_done(self, k: int) -> None:
        self.pub_done.publish(convert.done_to_msg(topics.BASE_STATION_NAME, k, self.period_ns,
                                                  epoch=self.core.configuration.epoch))
        self.last_step, self.observed = k, True
        for table in (self.estimates, self.qualities, self.poses):
            for key in [key for key in table if key <= k]:
                del table[key]


def main(args=None) -> int:
    """Console script ``base_station``: ``base_station --ros-args --params-file team.yaml``."""
    return run_node(BaseStationNode, 'base_station', args)


if __name__ == '__main__':
    sys.exit(main())
