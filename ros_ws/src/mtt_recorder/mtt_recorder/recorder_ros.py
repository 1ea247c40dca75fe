"""Recorder node: raw subscriptions written to an MCAP file by :mod:`mtt_recorder.mcap_recorder`.

Parameters
----------
output : str
    MCAP file to write (its folder is created).
topics : string array
    Topics to record, ``'name'`` (a topic of :mod:`mtt_msgs_py.topics`) or ``'name:pkg/msg/Type'``.
team_size : int
    When > 0, record every topic of :func:`mtt_msgs_py.topics.all_topics` for that team.
discover : bool
    Also record every other topic that appears in the graph (checked every ``discovery_period``).
compression : str
    ``zstd``, ``lz4`` or ``none``.
step_period_ns : int
    Sim-time length of a step [ns], to time messages that carry a step number.
flush_period_s : float
    No message waits longer than this in memory [s, wall clock]: its chunk is then closed and
    flushed to the file (checked on every message and on a timer of half this period), so a
    killed recorder loses at most about the last ``1.5 flush_period_s``; ``inspect_bag.py
    --recover`` makes the rest a valid file.
chunk_size : int
    A chunk is also closed once it holds this many bytes.

Every parameter is read once, at start-up, and declared read-only. ``/clock`` is always recorded. Log and publish time are sim time: a message's own stamp or step
(:class:`mtt_recorder.mcap_recorder.SimTimeReader`), else the latest ``/clock``. The latest
``/run/summary`` (std_msgs/String JSON) is also stored as the file's ``summary`` metadata.
Once its subscriptions exist the node publishes a latched ``/recorder/ready`` Header. The file
is finished on shutdown (SIGINT, SIGTERM, or :meth:`RecorderNode.close`).
"""

from __future__ import annotations

import contextlib
import importlib
import signal
import threading
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header, String

from mtt_msgs_py import qos, topics
from mtt_msgs_py.convert import STEP_PERIOD_NS
from mtt_runtime.node_main import TEARDOWN_LIMIT_S, init_without_signal_handlers, shut_down_node
from mtt_runtime.spinning import SliceSpinner, make_executor, steady_clock
from mtt_recorder.mcap_recorder import DefinitionSource, McapRecorder, SimTimeReader, normalize_type

_SKIP_TOPICS = ('/rosout', '/parameter_events')


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM that arrive inside the block are delivered when it ends.

    Finishing the MCAP file (summary, indexes, footer) must not be cut by the SIGTERM with which
    a stop request escalates (:class:`mtt_runtime.node_main.StopSignal`): that would leave the
    file as truncated as a SIGKILL. Outside the main thread, where Python has no signal
    handlers, it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: List[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: held.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in held:
            signal.raise_signal(sig)


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type``."""
    pkg, _, name = normalize_type(type_name).split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def parse_topic_spec(spec: str) -> Tuple[str, str]:
    """``'/a/b'`` (a known topic) or ``'/a/b:pkg/msg/T'`` -> ``(topic, normalised type)``."""
    name, sep, type_name = spec.partition(':')
    if not name.startswith('/'):
        raise ValueError(f'topics: topic names must be absolute, got {spec!r}')
    return name, normalize_type(type_name) if sep else topics.topic_type(name)


class RecorderNode(Node):
    """Records topics to MCAP; see the module docstring for parameters."""

    def __init__(self, node_name: str = 'recorder', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter('output', 'out/recording.mcap',
                                   ParameterDescriptor(description='MCAP file to write', read_only=True))
        self._output = p.value
        spec = self.declare_parameter(
            'topics', [''], ParameterDescriptor(type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
                                                description="topics to record: 'name' or 'name:pkg/msg/Type'"))
        n = self.declare_parameter('team_size', 0, ParameterDescriptor(
            description='record every topic of a team of this size (0: none)', read_only=True)).value
        self._discover = self.declare_parameter('discover', False, ParameterDescriptor(
            description='also record every topic that appears in the graph', read_only=True)).value
        period = self.declare_parameter('discovery_period', 0.5, ParameterDescriptor(
            description='graph polling period for discover [s]', read_only=True)).value
        compression = self.declare_parameter('compression', 'zstd', ParameterDescriptor(
            description='chunk compression: zstd, lz4 or none', read_only=True)).value
        period_ns = self.declare_parameter('step_period_ns', STEP_PERIOD_NS, ParameterDescriptor(
            description='sim-time length of one step [ns] (to time messages that carry a step)', read_only=True)).value
        flush_period = self.declare_parameter('flush_period_s', 0.5, ParameterDescriptor(
            description='longest wait of a message in memory before its chunk is written [s]',
            read_only=True, floating_point_range=[FloatingPointRange(from_value=0.01, to_value=60.0)])).value
        chunk_size = self.declare_parameter('chunk_size', 1 << 20, ParameterDescriptor(
            description='chunk size at which a chunk is written [bytes]', read_only=True,
            integer_range=[IntegerRange(from_value=1024, to_value=1 << 30)])).value

        self._defs = DefinitionSource()
        self._mcap = McapRecorder(self._output, self._defs, compression=compression, chunk_size=chunk_size,
                                  flush_period_s=flush_period)
        # a quiet recording must not hold its last messages back either
        self._flush_timer = self.create_timer(flush_period / 2, self._mcap.flush_if_due, clock=steady_clock())
        self._clock_ns = 0
        self._sim_time = SimTimeReader(self._defs, period_ns)
        self._subs: Dict[str, object] = {}
        wanted: List[Tuple[str, str]] = [(topics.CLOCK, topics.topic_type(topics.CLOCK)),
                                         (topics.SUMMARY, topics.topic_type(topics.SUMMARY))]
        if n > 0:
            wanted.extend(topics.all_topics(n))
        wanted.extend(parse_topic_spec(s) for s in spec.value if s)
        for name, type_name in wanted:
            self.subscribe(name, type_name)
        self._ready_pub = self.create_publisher(Header, topics.RECORDER_READY, qos.LATCHED)
        self._ready_pub.publish(Header(frame_id=self.get_name()))
        self._timer = self.create_timer(period, self._discover_topics, clock=steady_clock()) if self._discover else None

    @property
    def recorder(self) -> McapRecorder:
        return self._mcap

    def subscribe(self, topic: str, type_name: str, profile: Optional[QoSProfile] = None) -> None:
        """Record ``topic`` (no-op if it is already recorded)."""
        if topic in self._subs or topic == topics.RECORDER_READY:
            return
        type_name = normalize_type(type_name)
        try:
            cls = message_class(type_name)
            offered = [qos.to_rosbag2_dict(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
            if profile is None:
                try:
                    topics.topic_type(topic)
                    profile = qos.qos_for_topic(topic)
                    if profile is qos.TGC:
                        # a volatile reader matches volatile and transient-local writers alike,
                        # and a recording wants live data, not a replayed history
                        profile = qos.LOCKSTEP
                except ValueError:
                    profile = self._profile_for(topic)
            self._mcap.add_channel(topic, type_name, offered or [qos.to_rosbag2_dict(profile)])
        except Exception as exc:  # noqa: BLE001 - an unknown type must not stop the recording
            self.get_logger().warning(f'not recording {topic} ({type_name}): {exc}')
            self._subs[topic] = None
            return
        self._subs[topic] = self.create_subscription(
            cls, topic, lambda data, t=topic: self._on_message(t, data), profile, raw=True)

    def _profile_for(self, topic: str) -> QoSProfile:
        """A subscription profile compatible with every publisher of an unknown topic."""
        infos = self.get_publishers_info_by_topic(topic)
        reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        return QoSProfile(depth=qos.LOCKSTEP_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _discover_topics(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name not in self._subs and name not in _SKIP_TOPICS and types:
                self.subscribe(name, types[0])

    def _on_message(self, topic: str, data: bytes) -> None:
        if self._mcap.closed:
            return
        stamp = self._sim_time(topic, self._mcap.topic_type(topic), data)
        if topic == topics.CLOCK and stamp is not None:
            self._clock_ns = max(self._clock_ns, stamp)
        self._mcap.write(topic, data, stamp if stamp is not None else self._clock_ns)
        if topic == topics.SUMMARY:
            from rclpy.serialization import deserialize_message
            try:
                self._mcap.attach_summary(deserialize_message(data, String).data)
            except ValueError as exc:
                self.get_logger().warning(f'ignoring a {topics.SUMMARY} that is not JSON: {exc}')

    def close(self) -> None:
        """Finish the MCAP file (idempotent; SIGINT and SIGTERM wait until it is finished)."""
        with signals_held():
            self._mcap.close(self._clock_ns)

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: Optional[Sequence[str]] = None) -> None:
    """Console script ``recorder``: record until SIGINT/SIGTERM, then finish the file."""
    stop = init_without_signal_handlers(args)
    node = executor = spinner = None
    try:
        node = RecorderNode()
        # Far less CPU than SingleThreadedExecutor for ~100 subscriptions
        executor = make_executor()
        executor.add_node(node)
        spinner = SliceSpinner(executor, node, 0.1)
        spinner.spin_until(lambda: stop.requested or not rclpy.ok())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.hold()   # a signal raised inside rclpy's teardown would abort the process
        shut_down_node(node, executor, spinner, limit_s=TEARDOWN_LIMIT_S)
        rclpy.try_shutdown()   # signals stay ignored (StopSignal.hold): the process ends here


if __name__ == '__main__':
    main()
