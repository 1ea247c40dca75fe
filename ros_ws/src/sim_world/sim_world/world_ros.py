"""ROS 2 node of the simulated world: owns the lockstep clock; a thin wrapper around :class:`World`.

Waits at a ready barrier (every tracker and the base station, and the recorder if one is
expected, announce on ``/team/ready`` once connected), then runs ``steps`` steps. Step ``k``:
publish ``/clock`` (sim time ``k dt``), the truth, the robot poses, every robot's scan (naming
the configuration epoch in force) and the visualisation markers; then wait until every
tracker's estimate and done marker and the base station's done marker for ``k`` are in (and
the waypoints of the epoch the base station announced), or until ``step_timeout_s`` passes
(logging who was late). In ``rate`` mode steps start at a fixed real-time rate instead.

A robot lost by the scenario's ``failures`` schedule (the orchestrator stops its node) gets no
scan from its loss step on, and the world no longer waits for it; the loss is logged, kept in
the summary's ``losses`` and the metrics leave the robot out.

Liveness rule (lockstep, ``team.node_timeout_s`` = T): the done markers are read with AUTOMATIC
DDS liveliness of lease T, which the nodes' participants assert from their own threads. When T
has passed since step ``k`` started and a robot's estimate or done marker of ``k`` is missing
while its done writer's liveliness has lapsed (a killed process, or one stopped for longer than
about T), the robot is declared lost from ``k`` (``detected: timeout``): logged, in the summary's
``losses``, and on the latched ``/world/losses``, from which the trackers and the base station
learn it. A slow node (its writer alive) is waited for up to ``step_timeout_s`` as before, so a
node stopped for less than T rejoins. The same rule for the base station declares it down: the
world no longer waits for its done marker (the team keeps the configuration in force) until it
hears a done marker from it again (a restarted station). When the station's done writer lapses
the world republishes the configuration in force on ``/base_station/configuration``, since a
latched sample dies with its writer and a restarted station reads the configuration there.

The world also evaluates each step (OSPA, cardinality) with the same functions as the headless
engine, counts the T-GC packets the seeded message-loss rule dropped (``faults.drop_rate``; the
trackers evaluate the same rule, :mod:`tracker_node.packet_drop`), publishes the evaluation on ``/metrics`` (stamped with the step's sim time) and, at
the end, writes the summary JSON and publishes it on ``/run/summary``.

Scans are published as CDR bytes and estimates taken as bytes (``raw=True``): no Python
message objects on the per-robot topics (:mod:`mtt_msgs_py.cdr`).
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Optional

from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, String
from visualization_msgs.msg import MarkerArray

from mtt_msgs_py import convert, qos, topics
from mtt_msgs_py.markers import build_markers
from tracker_node.packet_drop import dropped_senders
from mtt_runtime.log_throttle import Throttle
from mtt_runtime.rejections import RejectionCounter, decode_or_drop
from mtt_runtime.ready_barrier import ReadyBarrier, declare_reader_names
from mtt_runtime.node_main import run_node
from mtt_runtime.spinning import steady_clock
from mtt_runtime.node_params import declare
from mtt_msgs_py.types import Estimate, GaussianMixture
from rclpy.event_handler import SubscriptionEventCallbacks
from sim_world.config import WorldScenario, load_world_file
from sim_world.evaluation import RunLog
from sim_world.run_summary import build_summary
from sim_world.world import World


#: Values of the ``mode`` parameter: wait for the team at every step, or step at ``rate_hz``.
MODES = ('lockstep', 'rate')


class WorldNode(Node):
    """The simulated world and the team's lockstep clock."""

    def __init__(self, **kwargs) -> None:
        super().__init__('world', **kwargs)
        scenario_file = declare(self, 'scenario_file', '',
                                "resolved scenario YAML (its world sections are used); '' = the world's defaults")
        self.n = declare(self, 'n_robots', 5, 'team size n', integer_range=(1, 64))
        self.seed = declare(self, 'seed', 0, 'world seed', integer_range=(0, 2 ** 31 - 1))
        self.steps = declare(self, 'steps', 60, 'number of steps K', integer_range=(1, 10 ** 9))
        self.fusion = declare(self, 'fusion', 'gmf', 'fusion rule of the team (for the summary)')
        self.strategy = declare(self, 'strategy', 'none', 'base-station strategy (for the summary)')
        self.edge_budget = declare(self, 'edge_budget', 0, 'edge budget of the reconfiguration (for the summary)',
                                   integer_range=(0, 10 ** 6))
        self.consensus_rounds = declare(self, 'consensus_rounds', 0, 'consensus rounds L (for the summary)',
                                        integer_range=(0, 10 ** 6))
        self.layout = declare(self, 'layout', 'process-per-node', 'process layout (for the summary)')
        self.mode = declare(self, 'mode', 'lockstep', "stepping: 'lockstep' or 'rate'", choices=MODES)
        self.rate_hz = declare(self, 'rate_hz', 2.0, 'step rate in rate mode [Hz]', floating_point_range=(0.01, 1000.0))
        self.step_timeout_s = declare(self, 'step_timeout_s', 60.0,
                                      'lockstep: wait at most this long for the team at each step [s]',
                                      floating_point_range=(0.01, 86400.0))
        self.reader_names = declare_reader_names(self)
        self.summary_path = declare(self, 'summary_path', '', "write the summary JSON here ('' = do not)")
        burn_in = declare(self, 'burn_in', -1, 'burn-in steps of the summary (-1 = automatic)')
        self.burn_in = None if burn_in < 0 else int(burn_in)
        self.markers = declare(self, 'markers', True, 'publish visualisation markers')
        self.progress_path = declare(self, 'progress_path', '', "write the number of finished steps here ('' = do not)")
        self.settle_s = declare(self, 'settle_s', 0.3, 'pause after the ready barrier before step 0 [s]',
                                floating_point_range=(0.0, 60.0))
        if scenario_file:
            self.scenario, self.scenario_dict = load_world_file(scenario_file)
        else:
            self.scenario = WorldScenario()
            self.scenario_dict = self.scenario.to_dict()
        self.log = RunLog(self.scenario)
        self.core = World(self.scenario, self.n, self.seed)
        self.loss_schedule = self.scenario.failures.schedule(self.n, self.seed, self.steps)
        self.period_ns = int(round(self.scenario.world.dt * 1e9))
        self.liveness_path = declare(self, 'liveness_path', '',
                                     "write the liveness rule's declarations here as JSON ('' = do not)")
        #: The liveness rule's wait [s]; None = no rule (rate mode, or a step timeout not longer than it).
        self.node_timeout_s = self.scenario.team.node_timeout(self.step_timeout_s) if self.mode == 'lockstep' else None
        self.throttle = Throttle()
        self.rejections = RejectionCounter()

        self.late_steps: list = []  # steps advanced at their deadline, for the summary
        self.lost_packets: list = []  # {step, robot, missed}: trackers that fused without a neighbour
        self.started = False
        self.finished = False
        self.current = None            # WorldStep being processed
        self.estimates: dict = {}      # robot -> Estimate of the current step
        self.done: set = set()         # robots done with the current step
        self.base_done: Optional[int] = None  # epoch announced by the base station for the current step
        self.waypoints: dict = {}      # epoch -> Waypoints
        self.epoch = 0                 # configuration epoch in force at the current step
        self.config = None
        self.deadline = 0.0
        self.decisions: list = []
        self.t_start = 0.0
        self.first_step_unix: Optional[float] = None   # wall clock of the first step (start-up ends)
        self.created = time.monotonic()
        self.config_latest = None
        self.summary: Optional[dict] = None
        self._progress_fd: Optional[int] = None
        self.node_deadline = 0.0
        self.alive = [True] * self.n     # robot -> its done writer's liveliness (alive_count > 0)
        self.base_lapsed = False         # the station's done writer lapsed since its last done marker
        self.base_down: Optional[dict] = None   # the outage in progress: {'from_step', 'to_step'}
        self.base_outages: list = []
        self.pub_held_config = None      # created when the station's writer first lapses

        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
        self.pub_truth = self.create_publisher(Float64MultiArray, topics.TRUTH, qos.LOCKSTEP)
        self.pub_poses = self.create_publisher(PoseArray, topics.ROBOT_POSES, qos.LOCKSTEP)
        self.pub_pose = [self.create_publisher(PoseStamped, topics.pose_topic(i), qos.LOCKSTEP) for i in range(self.n)]
        self.pub_meas = [self.create_publisher(Float64MultiArray, topics.measurements_topic(i), qos.LOCKSTEP)
                         for i in range(self.n)]
        self.pub_markers = self.create_publisher(MarkerArray, topics.VISUALIZATION, qos.VISUALIZATION)
        self.pub_metrics = self.create_publisher(JointState, topics.METRICS, qos.METRICS)
        self.pub_summary = self.create_publisher(String, topics.SUMMARY, qos.LATCHED)
        self.pub_losses = self.create_publisher(String, topics.LOSSES, qos.LATCHED)
        self.pub_losses.publish(convert.losses_to_msg([]))   # latched: a late joiner learns there is none yet
        done_qos = qos.LOCKSTEP if self.node_timeout_s is None else qos.with_liveliness(qos.LOCKSTEP, self.node_timeout_s)

        def events(robot):
            if self.node_timeout_s is None:
                return None
            return SubscriptionEventCallbacks(liveliness=lambda info, r=robot: self.on_liveliness(r, info))

        for i in range(self.n):
            self.create_subscription(Float64MultiArray, topics.estimate_topic(i), self.on_estimate, qos.LOCKSTEP,
                                     raw=True)
            self.create_subscription(Header, topics.done_topic(i), self.on_done, done_qos, event_callbacks=events(i))
        self.create_subscription(Header, topics.BASE_STATION_DONE, self.on_done, done_qos,
                                 event_callbacks=events(None))
        self.create_subscription(Float64MultiArray, topics.CONFIGURATION, self.on_configuration, qos.LATCHED)
        self.create_subscription(PoseArray, topics.WAYPOINTS, self.on_waypoints, qos.LATCHED)
        self.create_subscription(String, topics.DECISION, self.on_decision, qos.LATCHED)
        period = 1.0 / self.rate_hz if self.mode == 'rate' else 0.02
        self.timer = self.create_timer(period, self.on_timer, clock=steady_clock())
        self.barrier = ReadyBarrier(self, outputs=self._barrier_outputs(), announce=False,
                                    wait_for_nodes=self._barrier_nodes(), started=lambda: self.started)

    # -- barrier ------------------------------------------------------------------------------

    def _barrier_nodes(self) -> set:
        """The nodes whose announcements the ready barrier waits for: every tracker, the base
        station and, if one is expected, the recorder."""
        names = {topics.node_fqn(topics.TRACKER_NAME, i) for i in range(self.n)} | {self.reader_names['base_station']}
        return names | set(self.reader_names['recorder'])

    def _barrier_outputs(self) -> list:
        """The world's outputs and their readers: robot ``i``'s tracker for its scans, the base
        station for the poses, and the recorder, if one is expected, for all of them."""
        rec = self.reader_names['recorder']
        out = [(p, [topics.node_fqn(topics.TRACKER_NAME, i)] + rec) for i, p in enumerate(self.pub_meas)]
        out.append((self.pub_poses, [self.reader_names['base_station']] + rec))
        if rec:
            out.extend((p, rec) for p in [self.pub_clock, self.pub_truth, self.pub_markers, self.pub_metrics,
                                          *self.pub_pose])
        return out

    # -- inputs -------------------------------------------------------------------------------

    def on_estimate(self, msg: bytes) -> None:
        est = decode_or_drop(self, 'est', 'estimate', convert.estimate_from_msg, msg, self.n)
        if est is None:
            return
        if self.current is not None and est.step == self.current.step and est.robot not in self.log.lost:
            self.estimates[est.robot] = est
            self._try_advance()

    def on_done(self, msg: Header) -> None:
        marker = decode_or_drop(self, 'done', 'done marker', convert.done_from_msg, msg, self.n, self.period_ns)
        if marker is None:
            return
        if marker.robot is None and marker.sender == topics.BASE_STATION_NAME:
            self._on_station_marker(marker)
        if self.current is None or marker.step != self.current.step:
            return
        if marker.robot is not None:
            if marker.robot in self.log.lost:
                return
            if marker.robot not in self.done and marker.missed:
                self.lost_packets.append({'step': int(marker.step), 'robot': int(marker.robot),
                                          'missed': int(marker.missed)})
            self.done.add(marker.robot)
        elif marker.sender == topics.BASE_STATION_NAME:
            self.base_done = marker.epoch if marker.epoch is not None else self.epoch
        self._try_advance()

    def _on_station_marker(self, marker) -> None:
        # any done marker of the station, of any step: it is back (the world waits for it again)
        self.base_lapsed = False
        if self.base_down is not None:
            self.base_down['to_step'] = int(self.current.step if self.current is not None else marker.step)
            self.get_logger().info(f"step {self.base_down['to_step']}: the base station is back "
                                   f'(done marker of step {marker.step}); waiting for it again')
            self.base_down = None
            self._write_liveness()

    def on_liveliness(self, robot: Optional[int], info) -> None:
        """Liveliness of a done writer changed: robot ``robot``'s, or the base station's (None)."""
        if robot is None:
            if info.not_alive_count_change > 0:
                self.base_lapsed = True
                self._hold_configuration()
        else:
            self.alive[robot] = info.alive_count > 0
        self._check_liveness()

    def _hold_configuration(self) -> None:
        """Republish the configuration in force: the station's latched sample died with its writer."""
        if self.config_latest is None or self.finished:
            return
        if self.pub_held_config is None:
            self.pub_held_config = self.create_publisher(Float64MultiArray, topics.CONFIGURATION, qos.LATCHED)
        self.pub_held_config.publish(convert.configuration_to_msg(self.config_latest))
        self.get_logger().info(f'the base station\'s done writer lapsed; holding configuration epoch '
                               f'{self.config_latest.epoch} on {topics.CONFIGURATION}')

    def _check_liveness(self) -> None:
        """The liveness rule (module docstring) at the current step, once its node deadline has passed."""
        if (self.node_timeout_s is None or self.finished or self.current is None
                or time.monotonic() < self.node_deadline):
            return
        k = self.current.step
        dead = [i for i in range(self.n) if i not in self.log.lost and not self.alive[i]
                and (i not in self.done or i not in self.estimates)]
        live = self.n - len(self.log.lost) - len(dead)
        if dead and live < 1:
            dead = dead[1:]      # the team keeps one robot: the step deadline handles the last one
        changed = False
        for entry in self.log.robots_lost(k, dead, detected='timeout'):
            changed = True
            self.get_logger().warn(f"step {k}: robot {entry['robot']} lost (timeout: no estimate or done marker "
                                   f'within {self.node_timeout_s} s and its liveliness lapsed); '
                                   'the team goes on without it')
        if changed:
            self.pub_losses.publish(convert.losses_to_msg([e for e in self.log.losses if e['detected'] == 'timeout']))
        if self.base_done is None and self.base_lapsed and self.base_down is None:
            self.base_down = {'from_step': int(k), 'to_step': None}
            self.base_outages.append(self.base_down)
            changed = True
            self.get_logger().warn(f'step {k}: the base station is down (no done marker within {self.node_timeout_s} s '
                                   'and its liveliness lapsed); the team keeps the configuration in force')
        if changed:
            self._write_liveness()
            self._try_advance()

    def _write_liveness(self) -> None:
        if not self.liveness_path:
            return
        doc = {'lost': [e for e in self.log.losses if e['detected'] == 'timeout'], 'base_station': self.base_outages}
        tmp = f'{self.liveness_path}.tmp'
        with open(tmp, 'w', encoding='utf-8') as fh:
            json.dump(doc, fh)
        os.replace(tmp, self.liveness_path)

    def on_waypoints(self, msg: PoseArray) -> None:
        wp = decode_or_drop(self, 'wp', 'waypoints', convert.waypoints_from_msg, msg, self.n)
        if wp is None:
            return
        self.waypoints[wp.epoch] = wp
        self._try_advance()

    def on_configuration(self, msg: Float64MultiArray) -> None:
        config = decode_or_drop(self, 'config', 'configuration', convert.configuration_from_msg, msg, self.n)
        if config is not None:
            self.config_latest = config

    def on_decision(self, msg: String) -> None:
        record = decode_or_drop(self, 'decision', 'decision record', convert.decision_from_msg, msg)
        if record is not None:
            self.decisions.append(record)

    # -- stepping -----------------------------------------------------------------------------

    def _publish_step(self) -> None:
        ws = self.core.step()
        self.current, self.estimates, self.done, self.base_done = ws, {}, set(), None
        k = ws.step
        for entry in self.log.robots_lost(k, [r for step, r in self.loss_schedule if step == k]):
            self.get_logger().info(f"step {k}: robot {entry['robot']} lost ({entry['detected']}); "
                                   'the team goes on without it')
        self.pub_clock.publish(convert.clock_msg(k, self.period_ns))
        self.pub_truth.publish(convert.truth_to_msg(ws.truth))
        self.pub_poses.publish(convert.robot_poses_to_msg(k, ws.positions, self.period_ns))
        for i in range(self.n):
            self.pub_pose[i].publish(convert.pose_to_msg(k, ws.positions[i], self.period_ns))
        for i, scan in enumerate(ws.measurements):
            if i not in self.log.lost:
                self.pub_meas[i].publish(convert.measurements_to_cdr(scan, epoch=self.epoch))
        for entry in self.log.degraded(k, ws.degraded, self.core.R):
            self.get_logger().info(f"step {k}: sensor of robot {entry['robot']} degraded, "
                                   f"trace(R) = {entry['trace_r']:.3f}")
        self.deadline = time.monotonic() + self.step_timeout_s
        self.node_deadline = time.monotonic() + (self.node_timeout_s or 0.0)

    def _complete(self) -> bool:
        if self.current is None:
            return False
        team = [i for i in range(self.n) if i not in self.log.lost]
        if any(i not in self.estimates or i not in self.done for i in team):
            return False
        if self.base_done is None:
            return self.base_down is not None
        return self.base_done == self.epoch or self.base_done in self.waypoints

    def _try_advance(self, forced: bool = False) -> None:
        if self.finished or self.current is None or not (forced or self._complete()):
            return
        ws = self.current
        if forced:
            late = [f'robot_{i}' for i in range(self.n)
                    if i not in self.log.lost and (i not in self.done or i not in self.estimates)]
            if self.base_done is None and self.base_down is None:
                late.append('base_station')
            self.get_logger().warn(f'step {ws.step}: deadline passed; late: {", ".join(late) or "nobody"}')
            self.late_steps.append({'step': int(ws.step), 'late': late})
        estimates = [self.estimates.get(i) or Estimate(i, ws.step, self.epoch, 0.0, GaussianMixture.empty())
                     for i in range(self.n)]
        evaluation = self.log.evaluate(ws.truth, ws.positions, estimates)
        self.pub_metrics.publish(convert.metrics_to_msg(evaluation, self.period_ns))
        if self.markers:
            wp = self.waypoints.get(self.epoch)
            # births: the corner areas, 2 sigma (86 % of births) around each corner
            self.pub_markers.publish(build_markers(ws.step, ws.positions, self.scenario.sensor.fov_radius,
                                                   truth=ws.truth, estimates=estimates,
                                                   configuration=self.config_latest, degraded=self.core.degraded,
                                                   birth_centres=self.scenario.world.corners,
                                                   birth_radius=2.0 * self.scenario.targets.birth_spread,
                                                   waypoints=None if wp is None else wp.positions,
                                                   period_ns=self.period_ns))
        if self.base_done is not None and self.base_done != self.epoch and self.base_done in self.waypoints:
            self.core.set_waypoints(self.waypoints[self.base_done])
            self.epoch = self.base_done
        self.current = None
        if self.progress_path:
            self._write_progress(len(self.log.evaluations))
        if len(self.log.evaluations) >= self.steps:
            self._finish()
        elif self.mode == 'lockstep':
            self._publish_step()

    def _write_progress(self, done: int) -> None:
        # one pwrite per step on a file kept open; the count only grows, so no truncation
        if self._progress_fd is None:
            self._progress_fd = os.open(self.progress_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.pwrite(self._progress_fd, str(done).encode(), 0)

    def destroy_node(self) -> None:
        if self._progress_fd is not None:
            os.close(self._progress_fd)
            self._progress_fd = None
        super().destroy_node()

    def _finish(self) -> None:
        wall = time.perf_counter() - self.t_start
        summary = build_summary(self.scenario, self.scenario_dict, self.n, self.steps, self.seed, self.fusion,
                                self.strategy, self.edge_budget, self.consensus_rounds,
                                self.log.evaluations, self.log.degradations, self.decisions, wall, self.burn_in,
                                runner=f'ros-{self.layout}', final_configuration=self.config_latest,
                                late_steps=self.late_steps, lost_packets=self.lost_packets,
                                lockstep=self.mode == 'lockstep',
                                dropped_packets=self._dropped_packets(), losses=self.log.losses)
        if self.base_outages:
            summary['base_station_outages'] = self.base_outages
        summary['first_step_unix'] = self.first_step_unix
        text = json.dumps(summary, default=float)
        if self.summary_path:
            try:
                os.makedirs(os.path.dirname(os.path.abspath(self.summary_path)), exist_ok=True)
                with open(self.summary_path, 'w', encoding='utf-8') as fh:
                    fh.write(text)
            except OSError as exc:
                # the summary still goes out on /run/summary (and into the recording)
                self.get_logger().error(f'summary_path: cannot write {self.summary_path!r}: {exc}')
        self.pub_summary.publish(String(data=text))
        self.summary = summary
        self.finished = True
        self.get_logger().info(f'finished {self.steps} steps in {wall:.2f} s')

    def _dropped_packets(self) -> int:
        """The packets the message-loss rule dropped: the rule over every evaluated step and
        round, for the robots then in the team."""
        rate, total = self.scenario.faults.drop_rate, 0
        for ev in self.log.evaluations:
            live = [i for i in range(self.n) if i not in ev.lost]
            total += sum(len(dropped_senders(self.seed, ev.step, r, live, rate)) for r in range(self.consensus_rounds))
        return total

    def on_timer(self) -> None:
        if self.finished:
            return
        if not self.started:
            if self.barrier.passed and time.monotonic() - self.barrier.passed_at >= self.settle_s:
                self.started = True
                self.t_start, self.first_step_unix = time.perf_counter(), time.time()
                self.get_logger().info(f'ready barrier passed ({len(self.barrier.announced)} nodes); '
                                       f'starting {self.steps} steps')
                self._publish_step()
            return
        if self.mode == 'rate':
            if self.current is not None:
                self._try_advance(forced=not self._complete())
            if not self.finished:
                self._publish_step()
        elif self.current is not None and time.monotonic() > self.deadline:
            self._try_advance(forced=True)
        elif self.current is not None:
            self._check_liveness()


def main(args=None) -> int:
    """Console script ``world``: ``world --ros-args --params-file team.yaml``; exits after the run.

    It lingers a second after the last step so the recorder receives the summary.
    """
    return run_node(WorldNode, 'world', args, finished=lambda node: node.finished, linger_s=1.0)


if __name__ == '__main__':
    sys.exit(main())
