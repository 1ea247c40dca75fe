"""Small helpers shared by the team's nodes: throttled logging, the ready barrier, spinning.

ROS-side only (nodes and the orchestrator); the cores never import this module.
"""

from __future__ import annotations

import signal
import time
from typing import Callable, Optional

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

#: Latched topic on which every node announces that it is connected (ready barrier).
READY_TOPIC = '/team/ready'
READY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Throttle:
    """Log at most once per ``period_s`` per key (high-rate callbacks must not flood the log)."""

    def __init__(self, period_s: float = 2.0) -> None:
        self.period_s = period_s
        self._last: dict = {}
        self.suppressed: dict = {}

    def __call__(self, log: Callable[[str], None], key: str, text: str) -> None:
        now = time.monotonic()
        last = self._last.get(key)
        if last is None or now - last >= self.period_s:
            skipped = self.suppressed.pop(key, 0)
            suffix = f' ({skipped} similar messages suppressed)' if skipped else ''
            log(text + suffix)
            self._last[key] = now
        else:
            self.suppressed[key] = self.suppressed.get(key, 0) + 1


def steady_clock():
    """A steady (wall) clock for the nodes' housekeeping timers.

    The nodes run on sim time (``use_sim_time``, driven by the world's ``/clock``), but the ready
    barrier, deadlines and re-announcements must tick before the clock starts and while a
    lockstep step waits, so their timers use this clock instead of the node's.
    """
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


def decode_or_drop(node, key: str, what: str, decoder: Callable, *args, **kwargs):
    """``decoder(*args, **kwargs)``, or ``None`` after a throttled warning on a DecodeError.

    The one way every node handles a bad message: log it naming the field, drop it, go on.
    ``node`` must have a ``throttle`` (:class:`Throttle`) and a logger.
    """
    from mtt_msgs_py.errors import DecodeError
    try:
        return decoder(*args, **kwargs)
    except DecodeError as exc:
        node.throttle(node.get_logger().warn, key, f'dropped {what}: {exc}')
        return None


def ready_msg(name: str) -> Header:
    """The ready announcement of node ``name`` (frame_id = name)."""
    return Header(frame_id=name)


def serves(offered, requested) -> bool:
    """Whether a writer with QoS ``offered`` can match a reader asking for ``requested``.

    The two request-offered rules that matter for the team's profiles: a best-effort writer
    cannot serve a reliable reader, a volatile writer cannot serve a transient-local reader.
    (Deadline and liveliness are never set here; ``rclpy.qos.qos_check_compatible`` reports
    the graph's "infinite" against a profile's "default" as a mismatch, so it is not used.)
    """
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    if requested.reliability == ReliabilityPolicy.RELIABLE and offered.reliability == ReliabilityPolicy.BEST_EFFORT:
        return False
    if (requested.durability == DurabilityPolicy.TRANSIENT_LOCAL
            and offered.durability == DurabilityPolicy.VOLATILE):
        return False
    return True


def missing_readers(node, publisher, readers) -> list:
    """What the ready barrier still waits for on ``publisher``: empty once every reader is matched.

    ``publisher`` carries lockstep data (reliable, volatile: a sample published before a reader
    matched is lost for that reader). It is ready when

    * every expected reader (fully qualified node names, e.g. ``/robot_1/tracker``,
      ``/recorder``) has a subscription on the topic in this participant's graph, with a QoS
      the publisher can serve (:func:`serves`); an incompatible one is reported as such, it
      would never receive anything;
    * and the publisher has matched at least as many subscriptions as the graph shows
      compatible ones (and at least one per expected reader).

    Neither test alone is enough: another reader (a recorder, a ``ros2 topic echo``) may be
    matched while an expected one is not yet, and a reader appears in the graph before the
    writer has matched it.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns ``publisher`` (its graph is queried).
    publisher : rclpy.publisher.Publisher
        The publisher to check.
    readers : iterable of str
        Fully qualified names of the nodes that must receive every sample.

    Returns
    -------
    list of str
        One entry per missing reader (``'<name>'`` or ``'<name> (incompatible QoS)'``), or
        ``['<k> of <m> subscriptions matched']`` while the writer is still matching; empty when
        ready.
    """
    want = set(readers)
    if not want:
        return []
    compatible, incompatible = set(), set()
    count = 0
    for info in node.get_subscriptions_info_by_topic(publisher.topic_name):
        name = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
        if serves(publisher.qos_profile, info.qos_profile):
            compatible.add(name)
            count += 1
        else:
            incompatible.add(name)
    missing = [f'{r} (incompatible QoS)' if r in incompatible else r for r in sorted(want - compatible)]
    if missing:
        return missing
    matched = publisher.get_subscription_count()
    needed = max(count, len(want))
    return [] if matched >= needed else [f'{matched} of {needed} subscriptions matched']


#: How long a ready-barrier item must stay missing before a node logs it [s]: longer than a
#: normal start-up (a 30-robot team on 2 cores takes about 15 s).
BARRIER_LOG_AFTER_S = 20.0


def declare_reader_names(node) -> dict:
    """Declare the fully qualified names of the team nodes the ready barrier waits for.

    Parameters ``world_node``, ``base_station_node`` and ``recorder_node`` (defaults: the
    names the orchestrator gives them), and ``expect_recorder`` (default False). Returns a
    dict with keys ``'world'``, ``'base_station'`` and ``'recorder'``; ``'recorder'`` is a list,
    empty unless a recorder is expected. The tracker of robot ``i`` must run as
    ``/robot_<i>/tracker`` (its ``robot_id`` parameter changes the index it uses, not the name the
    others wait for).
    """
    from mtt_msgs_py import topics
    from mtt_msgs_py.params_ros import declare
    out = {key: declare(node, f'{key}_node', topics.node_fqn(default),
                        f'fully qualified name of the {key.replace("_", " ")} node (ready barrier)')
           for key, default in (('world', topics.WORLD_NAME), ('base_station', topics.BASE_STATION_NAME))}
    recorder = declare(node, 'recorder_node', topics.node_fqn(topics.RECORDER_NAME),
                       'fully qualified name of the recorder node (ready barrier)')
    expect = declare(node, 'expect_recorder', False, 'count a recorder among the readers the ready barrier waits for')
    out['recorder'] = [recorder] if expect else []
    return out


def unheard(subscriptions) -> list:
    """``'<topic>: its publisher'`` for every subscription that has matched no publisher yet."""
    return [f'{s.topic_name}: its publisher' for s in subscriptions if s.get_publisher_count() < 1]


def waiting_outputs(node, outputs) -> list:
    """``'<topic>: <missing readers>'`` for every ``(publisher, readers)`` not ready yet (:func:`missing_readers`)."""
    out = []
    for pub, readers in outputs:
        missing = missing_readers(node, pub, readers)
        if missing:
            out.append(f"{pub.topic_name}: {', '.join(missing)}")
    return out


class BarrierLog:
    """Log (throttled) the ready-barrier items that have been missing for over ``after_s``.

    Call it with the node's current list of missing items (:func:`waiting_outputs` and the
    like) at every check; an item's clock starts when it first appears in the list, so the
    ordinary waits of a start-up (the world is started last) stay quiet.

    Parameters
    ----------
    node : rclpy.node.Node
        The node; it needs a :class:`Throttle` as ``throttle``.
    after_s : float
        Grace per item [s].
    """

    def __init__(self, node, after_s: float = BARRIER_LOG_AFTER_S) -> None:
        self.node = node
        self.after_s = float(after_s)
        self._first_seen: dict = {}

    def __call__(self, waiting: list) -> None:
        now = time.monotonic()
        self._first_seen = {w: self._first_seen.get(w, now) for w in waiting}
        late = [w for w, t in self._first_seen.items() if now - t > self.after_s]
        if late:
            self.node.throttle(self.node.get_logger().info, 'ready-barrier',
                               'ready barrier: waiting for ' + '; '.join(late))


def make_executor(context: Optional[object] = None):
    """The executor the team uses: rclpy's EventsExecutor (low overhead for many nodes).

    Drive it with :class:`SliceSpinner` (or a ``spin_once`` loop): in rclpy 7.1.6 its ``spin()``
    busy-waits and ``spin_until_future_complete`` ignores its timeout while events keep coming.
    """
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


class SliceSpinner:
    """Spin an EventsExecutor in slices of about ``slice_s`` seconds.

    Inside ``spin_until_future_complete`` the EventsExecutor runs its event loop in C++, which
    costs less per event than a Python loop around ``spin_once``. But rclpy 7.1.6 checks that
    call's timeout only when no event is pending, so a busy executor would never return. Here a
    helper thread completes the slice's future ``slice_s`` after the slice started, which stops
    the event loop after the callback running at that moment: :meth:`spin_slice` returns after
    about ``slice_s`` however long the executor's queue is (and after ``2 slice_s`` at most when
    idle), and the caller can check its own conditions (run finished, deadlines, progress)
    between slices.

    The slice is not ended by a ROS timer: the EventsExecutor queues a timer's callback behind
    every pending event, and a timer that is reset while that queue is longer than its period
    is dispatched once more per reset, so a reset-per-slice timer floods the queue (the slice
    count doubles on every pass) and starves the subscriptions.

    Parameters
    ----------
    executor : rclpy EventsExecutor
        The executor to spin.
    node : rclpy.node.Node
        A node spun by ``executor`` (the executor this spinner drives must own it, so that a
        caller cannot spin an executor that processes nothing of the node it waits on).
    slice_s : float
        Slice length [s], ``> 0``.

    Raises
    ------
    ValueError
        If ``slice_s`` is not positive or ``node`` is not spun by ``executor``.
    """

    def __init__(self, executor, node, slice_s: float = 0.05) -> None:
        if not slice_s > 0.0:
            raise ValueError(f'slice_s: must be > 0, got {slice_s!r}')
        if node not in executor.get_nodes():
            raise ValueError(f'node: {node.get_name()!r} is not spun by this executor')
        self.executor = executor
        self.slice_s = float(slice_s)
        self._node = node
        #: Number of slices spun so far (for diagnostics and tests).
        self.slices = 0

    def spin_slice(self) -> None:
        """Process events for about one slice."""
        import threading

        from rclpy.task import Future
        future = Future()
        ender = threading.Timer(self.slice_s, future.set_result, (True,))
        ender.daemon = True
        ender.start()
        try:
            self.executor.spin_until_future_complete(future, timeout_sec=2.0 * self.slice_s)
        finally:
            ender.cancel()
        self.slices += 1

    def spin_until(self, done: Callable[[], bool], timeout_s: Optional[float] = None) -> bool:
        """Spin until ``done()`` is true (True) or ``timeout_s`` passes (False)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not done():
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self.spin_slice()
        return True

    def close(self) -> None:
        """Release the spinner: a no-op kept for callers, as it holds no ROS entity."""


class StopSignal:
    """Turn SIGINT and SIGTERM into a stop request; a SIGTERM after that raises KeyboardInterrupt.

    rclpy's own handler shuts the context down and then raises ``KeyboardInterrupt`` wherever
    the main thread happens to be; inside a callback that the EventsExecutor runs from C++ this
    is logged as a FATAL "Exception in 'timers' callback" although the node only stops as told
    (seen at the end of process-per-node runs). Nodes therefore init rclpy without its signal
    handlers and install this one: the spin loop checks :attr:`requested` between slices and the
    node shuts down in order. Repeated SIGINTs only repeat the request: a Ctrl-C in a terminal
    reaches every node of a process-per-node run and the orchestrator then sends its own SIGINT,
    which must not interrupt the recorder while it finishes the MCAP. A node stuck in a long
    callback (a solve) yields to the SIGTERM the orchestrator sends after its grace period.
    :meth:`restore` puts the previous handlers back. Outside the main thread (where Python
    allows no signal handlers) it installs nothing and never requests a stop.
    """

    def __init__(self) -> None:
        import threading
        self.requested = False
        #: The signal that requested the stop (None before).
        self.signum: Optional[int] = None
        self._previous: dict = {}
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._handle) for sig in (signal.SIGINT, signal.SIGTERM)}

    def _handle(self, signum: int, frame: object) -> None:
        if self.requested and signum == signal.SIGTERM:
            import faulthandler
            import sys
            # the node did not stop after the first request: say where it was stuck
            print('stop requested earlier and the node is still running; its threads:', file=sys.stderr)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
            raise KeyboardInterrupt(signum)
        self.requested = True
        self.signum = signum

    def restore(self) -> None:
        """Reinstall the handlers that were in place before (idempotent)."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}


def init_without_signal_handlers(args=None) -> StopSignal:
    """``rclpy.init`` for a node process, with :class:`StopSignal` instead of rclpy's handlers."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return StopSignal()


#: Seconds a node's teardown may take before it dumps its threads' stacks into its log.
TEARDOWN_REPORT_S = 5.0


def run_node(factory: Callable[[], object], name: str, args=None,
             finished: Optional[Callable[[object], bool]] = None, linger_s: float = 0.0) -> int:
    """The ``main()`` of every team node: init, build, spin, always shut down.

    Spins the node built by ``factory`` on :func:`make_executor` until SIGINT / SIGTERM /
    shutdown or, if given, until ``finished(node)`` holds (then for ``linger_s`` more so the last
    messages go out). Signals are handled by :class:`StopSignal`. A ``ValueError`` while building
    (a bad parameter) is printed naming the node and ends with exit code 2, no traceback. Returns
    the process exit code: 0, or 130 when a node that has a ``finished`` condition is stopped by a
    signal before it holds.
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException

    stop = init_without_signal_handlers(args)
    node, code = None, 0
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        spinner = SliceSpinner(executor, node, 0.1)
        spinner.spin_until(lambda: stop.requested or not rclpy.ok() or (finished is not None and finished(node)))
        if stop.requested:
            code = 130 if finished is not None and not finished(node) else 0
        else:
            end = time.monotonic() + linger_s
            spinner.spin_until(lambda: stop.requested or not rclpy.ok() or time.monotonic() >= end)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130 if finished is not None else 0
    except ValueError as exc:
        print(f'{name}: bad parameter: {exc}', file=sys.stderr)
        code = 2
    finally:
        import faulthandler
        # a teardown that hangs (inside the middleware) says where, before it is killed
        faulthandler.dump_traceback_later(TEARDOWN_REPORT_S, exit=False, file=sys.stderr)
        try:
            if node is not None:
                close = getattr(node, 'close', None)
                if callable(close):
                    close()
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            faulthandler.cancel_dump_traceback_later()
            stop.restore()
    return code
