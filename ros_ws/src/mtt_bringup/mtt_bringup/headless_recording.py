"""A headless run recorded as a ROS run records it: the same topics, messages and sim times, no DDS.

:class:`RecordedTeam` is a :class:`~mtt_bringup.engine.HeadlessTeam` that, after each step, writes
what every node of a ROS team publishes for that step, built with the nodes' own converters
(:mod:`mtt_msgs_py.convert`, :mod:`mtt_msgs_py.markers`) and written by the recorder node's
writer (:class:`~mtt_recorder.mcap_recorder.McapRecorder`) with its channels, offered QoS
profiles and log times (:class:`~mtt_recorder.mcap_recorder.SimTimeReader`: a message's own stamp
or step, else the latest ``/clock``). Per step ``k``, in the order the nodes publish:

1. world: ``/clock``, the truth, the team's and each robot's pose, each robot's scan (naming
   the configuration epoch in force; none for a robot lost by the ``failures`` schedule);
2. trackers: each round's T-GC packets (every robot's, round by round), then each robot's
   estimate, sensor-quality report on ``/diagnostics`` and done marker (no packet is missed;
   a lost robot publishes none of them from its loss step);
3. base station: the decision record, and with a new configuration (starting at ``k + 1``) the
   configuration and the waypoints; its done marker naming the epoch in force from ``k + 1``;
4. world: ``/metrics`` and the markers on ``/visualization``.

Before step 0 the base station's initial configuration; after the last step the summary on
``/run/summary`` and as the file's ``summary`` metadata, whose ``runner`` (``headless``) is what
tells this recording from a ROS one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Dict, List, Optional, Union

import numpy as np
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from mtt_msgs_py import convert, qos, topics
from mtt_msgs_py.markers import build_markers
from mtt_recorder.mcap_recorder import DefinitionSource, McapRecorder, SimTimeReader
from mtt_msgs_py.types import Configuration, Estimate, GaussianMixture, TGCPacket
from mtt_bringup.engine import HeadlessTeam, RunResult, StepRecord
from mtt_bringup.scenario import Scenario


def recorded_topics(n: int) -> List[tuple]:
    """``(topic, type)`` of every channel the recorder node opens for a team of ``n``, in its order:
    ``/clock`` and ``/run/summary``, then :func:`mtt_msgs_py.topics.all_topics` but ``/recorder/ready``."""
    wanted = [(topics.CLOCK, topics.topic_type(topics.CLOCK)), (topics.SUMMARY, topics.topic_type(topics.SUMMARY))]
    wanted += [(t, ty) for t, ty in topics.all_topics(n) if t != topics.RECORDER_READY]
    seen: set = set()
    return [(t, ty) for t, ty in wanted if not (t in seen or seen.add(t))]


def _publishers(topic: str, n: int) -> int:
    """How many nodes publish ``topic``: every tracker publishes on ``/diagnostics``, one node elsewhere."""
    return n if topic == topics.DIAGNOSTICS else 1


class Tape:
    """The recorder node's writing without the node: channels, sim-time log times, summary.

    Parameters
    ----------
    output : path
        MCAP file to write (its folder is created).
    n : int
        Team size.
    period_ns : int
        Sim-time length of a step [ns].
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression, as the recorder node's parameter.
    """

    def __init__(self, output: Union[str, Path], n: int, period_ns: int, compression: str = 'zstd') -> None:
        defs = DefinitionSource()
        self.mcap = McapRecorder(output, defs, compression=compression)
        self.sim_time = SimTimeReader(defs, period_ns)
        self.clock_ns = 0
        for topic, type_name in recorded_topics(n):
            offered = [qos.to_rosbag2_dict(qos.qos_for_topic(topic))] * _publishers(topic, n)
            self.mcap.add_channel(topic, type_name, offered)

    def publish(self, topic: str, msg: Union[bytes, object]) -> None:
        """Record ``msg`` (a message or its CDR bytes) as the recorder node would receive it."""
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        stamp = self.sim_time(topic, self.mcap.topic_type(topic), data)
        if topic == topics.CLOCK and stamp is not None:
            self.clock_ns = max(self.clock_ns, stamp)
        self.mcap.write(topic, data, stamp if stamp is not None else self.clock_ns)

    def close(self, summary_text: Optional[str] = None) -> None:
        """Store the summary JSON (if any) and finish the file."""
        if summary_text is not None:
            self.mcap.attach_summary(summary_text)
        self.mcap.close(self.clock_ns)


class RecordedTeam(HeadlessTeam):
    """A headless team whose run is written to ``output`` as a ROS run's recording.

    Parameters
    ----------
    output : path
        MCAP file to write.
    scenario, n_robots, seed, fusion, strategy
        As :class:`~mtt_bringup.engine.HeadlessTeam`.
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    """

    def __init__(self, output: Union[str, Path], scenario: Scenario, n_robots: int, seed: int,
                 fusion: str = 'gmf', strategy: str = 'none', compression: str = 'zstd', threads: int = 1) -> None:
        self._packets: List[TGCPacket] = []
        super().__init__(scenario, n_robots, seed, fusion=fusion, strategy=strategy,
                         on_packets=self._packets.extend, threads=threads)
        #: The world node's step period: ``dt`` in nanoseconds.
        self.period_ns = int(round(scenario.world.dt * 1e9))
        self.tape = Tape(output, self.n, self.period_ns, compression)
        self._latest_config: Configuration = self.station.configuration
        self._waypoints: Dict[int, np.ndarray] = {}
        self.tape.publish(topics.CONFIGURATION, convert.configuration_to_msg(self._latest_config))
        # the world's latched /world/losses: empty (a headless run detects no loss by timeout)
        self.tape.publish(topics.LOSSES, convert.losses_to_msg([]))

    def step(self) -> StepRecord:
        """One step of the engine, then every message the team publishes for it."""
        self._packets.clear()
        rec = super().step()
        self._record(rec)
        return rec

    def run(self, steps: int, keep_steps: bool = False, burn_in: Optional[int] = None,
            progress: Optional[Callable[[int, int], None]] = None) -> RunResult:
        """:meth:`HeadlessTeam.run`, then the summary; the file is finished even on an error."""
        text = None
        try:
            result = super().run(steps, keep_steps=keep_steps, burn_in=burn_in, progress=progress)
            text = json.dumps(result.summary, default=float)   # as the world node publishes it
            self.tape.publish(topics.SUMMARY, String(data=text))
        finally:
            self.tape.close(text)
        return result

    def _record(self, rec: StepRecord) -> None:
        tape, ws, k = self.tape, rec.world, rec.world.step
        epoch = rec.configuration.epoch
        # the world opens the step
        tape.publish(topics.CLOCK, convert.clock_msg(k, self.period_ns))
        tape.publish(topics.TRUTH, convert.truth_to_msg(ws.truth))
        tape.publish(topics.ROBOT_POSES, convert.robot_poses_to_msg(k, ws.positions, self.period_ns))
        for i in range(self.n):
            tape.publish(topics.pose_topic(i), convert.pose_to_msg(k, ws.positions[i], self.period_ns))
        lost = self.log.lost    # a lost robot gets no scan and publishes nothing, as in a ROS run
        for i, scan in enumerate(ws.measurements):
            if i not in lost:
                tape.publish(topics.measurements_topic(i), convert.measurements_to_cdr(scan, epoch=epoch))
        # the trackers: consensus rounds, then each one's outputs
        for packet in self._packets:
            tape.publish(topics.tgc_topic(packet.sender), convert.tgc_packet_to_cdr(packet))
        for i in (i for i in range(self.n) if i not in lost):
            tape.publish(topics.estimate_topic(i), convert.estimate_to_cdr(rec.estimates[i]))
            tape.publish(topics.DIAGNOSTICS, convert.sensor_quality_to_msg([rec.qualities[i]]))
            tape.publish(topics.done_topic(i), convert.done_to_msg(topics.robot_ns(i), k, missed=0))
        # the base station
        decision = rec.decision
        if decision is not None:
            tape.publish(topics.DECISION, convert.decision_to_msg(decision.record))
            new = decision.configuration
            if new.epoch > 0 and new.start_step == k + 1:
                tape.publish(topics.CONFIGURATION, convert.configuration_to_msg(new))
                tape.publish(topics.WAYPOINTS, convert.waypoints_to_msg(decision.waypoints, k))
                self._latest_config = new
                self._waypoints[decision.waypoints.epoch] = decision.waypoints.positions
        tape.publish(topics.BASE_STATION_DONE, convert.done_to_msg(topics.BASE_STATION_NAME, k,
                                                                   epoch=self.station.configuration.epoch))
        # the world closes the step
        tape.publish(topics.METRICS, convert.metrics_to_msg(rec.evaluation, self.period_ns))
        sc = self.scenario
        # the world node draws a lost robot without an estimate
        estimates = [Estimate(i, k, epoch, 0.0, GaussianMixture.empty()) if i in lost else e
                     for i, e in enumerate(rec.estimates)]
        # births: the corner areas, 2 sigma (86 % of births) around each corner, as the world node
        tape.publish(topics.VISUALIZATION, build_markers(
            k, ws.positions, sc.sensor.fov_radius, truth=ws.truth, estimates=estimates,
            configuration=self._latest_config, degraded=self.world.degraded, birth_centres=sc.world.corners,
            birth_radius=2.0 * sc.targets.birth_spread, waypoints=self._waypoints.get(epoch),
            period_ns=self.period_ns))


__all__ = ['recorded_topics', 'Tape', 'RecordedTeam']
