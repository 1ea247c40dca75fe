"""The ready barrier: a node announces itself once every reader of its lockstep data is matched.

ROS-side only (nodes and the orchestrator); the cores never import this module.
"""

from __future__ import annotations

import time

from std_msgs.msg import Header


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
    from mtt_msgs_py.node_params import declare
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
