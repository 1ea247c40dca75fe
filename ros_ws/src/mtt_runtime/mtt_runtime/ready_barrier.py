"""The ready barrier: a node announces itself once every reader of its lockstep data is matched.

Every team node declares one :class:`ReadyBarrier`: the trackers, the base station and the
recorder announce themselves on ``/team/ready`` once connected, and the world waits until it has
heard them all and its own readers are matched. The helpers below are its parts.

ROS-side only (nodes and the orchestrator); the cores never import this module.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable, Optional, Sequence, Union

from std_msgs.msg import Header

from mtt_msgs_py import qos, topics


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
#: normal start-up of the largest team, so only a real hold-up is logged.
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
    from mtt_runtime.node_params import declare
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
        from mtt_runtime.log_throttle import Throttle
        self.node = node
        self.after_s = float(after_s)
        self._first_seen: dict = {}
        self._own_throttle = Throttle()   # for a node without a ``throttle``

    def __call__(self, waiting: list) -> None:
        now = time.monotonic()
        self._first_seen = {w: self._first_seen.get(w, now) for w in waiting}
        late = [w for w, t in self._first_seen.items() if now - t > self.after_s]
        if late:
            throttle = getattr(self.node, 'throttle', None) or self._own_throttle
            throttle(self.node.get_logger().info, 'ready-barrier', 'ready barrier: waiting for ' + '; '.join(late))


#: Interval between a ready node's announcements until its run starts [s]: ``/team/ready`` is
#: latched, but a late reader can still miss a sample, so a ready node repeats it.
REANNOUNCE_S = 0.5

Outputs = Union[Sequence[tuple], Callable[[], Sequence[tuple]]]
Inputs = Union[Sequence[object], Callable[[], Sequence[object]]]


class ReadyBarrier:
    """A node's ready barrier, declared once: what the node waits for before the run starts.

    :meth:`waiting` lists what is still missing, in stages (the first stage with a missing item
    is the answer, so the list names what to look at first):

    1. ``needs()``: the node's own prerequisites (a tracker's first configuration);
    2. ``wait_for_nodes``: every one of these nodes has announced itself on ``/team/ready``;
    3. ``inputs``: every subscription has matched a publisher (:func:`unheard`);
    4. ``outputs``: every ``(publisher, readers)`` has matched each named reader
       (:func:`missing_readers`). A publisher once found ready for its readers is not queried
       again: the graph queries are the barrier's cost, and a node counted as announced stays
       counted anyway.

    The barrier runs its own timer on the steady clock (it must tick before the sim clock
    starts). At each tick, until ``started()`` holds, it computes :meth:`waiting` and logs the
    items missing for over ``log_after_s`` (:class:`BarrierLog`); once nothing is missing it is
    :attr:`passed` and, if ``announce``, it publishes the node's name on ``topics.TEAM_READY``
    (``qos.TEAM_READY``), checking and announcing again every :data:`REANNOUNCE_S` until
    ``started()``. A barrier that does not announce stops at :attr:`passed`; one that does
    stops when ``started()`` holds (its timer is cancelled).

    Parameters
    ----------
    node : rclpy.node.Node
        The node; the barrier creates its timer, the ``/team/ready`` publisher (``announce``)
        and subscription (``wait_for_nodes``) on it.
    outputs : sequence of (publisher, readers), or a callable returning one
        Lockstep publishers and the fully qualified names of the nodes that must match each
        (a callable when they depend on what the node has received, e.g. its neighbours).
    inputs : sequence of subscriptions, or a callable returning one
        Subscriptions that must have matched a publisher.
    announce : bool
        Announce the node on ``/team/ready`` once nothing is missing.
    wait_for_nodes : iterable of str
        Fully qualified names of the nodes whose announcements the barrier waits for.
    needs : callable returning a list of str, optional
        Prerequisites checked first; each string names a missing one.
    started : callable returning bool, optional
        Whether the node's run has started (its first step arrived): the barrier stops.
        Default: never.
    period_s : float
        Tick period [s], ``> 0``.
    log_after_s : float, optional
        Grace before a missing item is logged [s] (:class:`BarrierLog`). Default: the node's
        ``barrier_log_after_s`` parameter (declared here; default :data:`BARRIER_LOG_AFTER_S`).

    Attributes
    ----------
    passed : bool
        Whether a tick has found nothing missing (it stays True).
    passed_at : float or None
        ``time.monotonic()`` of that tick.
    announced : set of str
        The names heard on ``/team/ready`` (only with ``wait_for_nodes``).
    announcements : int
        Number of announcements this node has published.

    Raises
    ------
    ValueError
        If ``period_s`` is not positive.
    """

    def __init__(self, node, outputs: Outputs = (), inputs: Inputs = (), announce: bool = True,
                 wait_for_nodes: Iterable[str] = (), needs: Optional[Callable[[], list]] = None,
                 started: Optional[Callable[[], bool]] = None, period_s: float = 0.05,
                 log_after_s: Optional[float] = None) -> None:
        from mtt_runtime.spinning import steady_clock
        if not period_s > 0.0:
            raise ValueError(f'period_s: must be > 0, got {period_s!r}')
        if log_after_s is None:
            from mtt_runtime.node_params import declare
            log_after_s = declare(node, 'barrier_log_after_s', BARRIER_LOG_AFTER_S,
                                  'how long a ready-barrier item stays missing before it is logged [s]',
                                  floating_point_range=(0.0, 3600.0))
        self.node = node
        self.wait_for_nodes = frozenset(wait_for_nodes)
        self.announced: set = set()
        self.passed = False
        self.passed_at: Optional[float] = None
        self.announcements = 0
        self._outputs = outputs
        self._inputs = inputs
        self._needs = needs
        self._started = started
        self._matched: set = set()     # (publisher, readers) found ready
        self._next_announce = 0.0
        self._log = BarrierLog(node, log_after_s)
        self._pub = node.create_publisher(Header, topics.TEAM_READY, qos.TEAM_READY) if announce else None
        self._sub = (node.create_subscription(Header, topics.TEAM_READY, self._on_ready, qos.TEAM_READY)
                     if self.wait_for_nodes else None)
        self._timer = node.create_timer(float(period_s), self._tick, clock=steady_clock())

    def _on_ready(self, msg: Header) -> None:
        self.announced.add(msg.frame_id)

    def waiting(self) -> list:
        """What the barrier still waits for (empty: nothing); see the class docstring for the stages."""
        if self._needs is not None:
            missing = list(self._needs())
            if missing:
                return missing
        missing = sorted(self.wait_for_nodes - self.announced)
        if missing:
            return [f"{topics.TEAM_READY}: {', '.join(missing)}"]
        inputs = self._inputs() if callable(self._inputs) else self._inputs
        silent = unheard(inputs)
        if silent:
            return silent
        outputs = self._outputs() if callable(self._outputs) else self._outputs
        waiting = []
        for pub, readers in outputs:
            key = (pub, tuple(readers))
            if key in self._matched:
                continue
            missing = waiting_outputs(self.node, [(pub, readers)])
            waiting.extend(missing)
            if not missing:
                self._matched.add(key)
        return waiting

    def _tick(self) -> None:
        if self._started is not None and self._started():
            self._timer.cancel()
            return
        now = time.monotonic()
        if now < self._next_announce:
            return
        waiting = self.waiting()
        self._log(waiting)
        if waiting:
            return
        if not self.passed:
            self.passed, self.passed_at = True, now
        if self._pub is None:
            self._timer.cancel()
            return
        self._pub.publish(ready_msg(self.node.get_fully_qualified_name()))
        self.announcements += 1
        self._next_announce = now + REANNOUNCE_S
