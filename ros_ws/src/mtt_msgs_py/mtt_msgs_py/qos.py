"""QoS profiles of the system's topics.

Lockstep data (measurements, T-GC packets, estimates, done markers, sensor quality) must never
be lost: reliable, volatile, keep-last with a depth far above what a step can queue. The base
station's configuration, waypoints and decision records are latched (reliable + transient_local)
so a late joiner gets the one in force (and the last decisions). ``/clock`` is published reliable so the recorder sees every tick; rclpy's
own time source subscribes best-effort, which is compatible.

This module only holds data (``rclpy.qos`` needs no ``rclpy.init``).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from . import topics

#: Depth of lockstep queues: a 30-robot team with L = 15 rounds queues at most a few hundred
#: packets per step on one subscription; 1000 leaves room for a slow subscriber.
LOCKSTEP_DEPTH = 1000
LATCHED_DEPTH = 16

LOCKSTEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOCKSTEP_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LATCHED_DEPTH,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOCKSTEP_DEPTH,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: Visualisation is for people: losing a frame is harmless.
VISUALIZATION = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                           reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: Each step's evaluation: every step must reach the recording and the plots (reliable, a
#: lockstep-deep queue), and a late joiner gets the live stream only (volatile).
METRICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOCKSTEP_DEPTH,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: The ready barrier: each node's latest announcement only, kept for late joiners.
TEAM_READY = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)

_LATCHED_TOPICS = (topics.CONFIGURATION, topics.WAYPOINTS, topics.DECISION, topics.SUMMARY, topics.RECORDER_READY,
                   topics.LOSSES)


#: T-GC packets: lockstep, but transient_local with a history of a few steps, so a tracker that
#: subscribes to a new neighbour when a configuration arrives still receives every packet the
#: neighbour published before the two endpoints matched (stale steps are dropped on receipt).
TGC_DEPTH = 64
TGC = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=TGC_DEPTH,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def qos_for_topic(topic: str) -> QoSProfile:
    """The profile publishers and subscribers of ``topic`` use (absolute name)."""
    if topic.endswith('/' + topics.TGC):
        return TGC
    if topic in _LATCHED_TOPICS:
        return LATCHED
    if topic == topics.CLOCK:
        return CLOCK
    if topic == topics.VISUALIZATION:
        return VISUALIZATION
    if topic == topics.TEAM_READY:
        return TEAM_READY
    if topic == topics.METRICS:
        return METRICS
    return LOCKSTEP


def with_liveliness(profile: QoSProfile, lease_s: float) -> QoSProfile:
    """``profile`` with AUTOMATIC liveliness and a lease of ``lease_s`` seconds.

    The participant asserts an automatic writer's liveliness from its own thread, so a node
    busy in Python stays alive; a killed or stopped process lapses within the lease. A reader
    asking for a lease matches writers that offer the same or a shorter one.
    """
    from rclpy.duration import Duration
    if not lease_s > 0:
        raise ValueError(f'lease_s: must be positive, got {lease_s!r}')
    return QoSProfile(history=profile.history, depth=profile.depth, reliability=profile.reliability,
                      durability=profile.durability, liveliness=LivelinessPolicy.AUTOMATIC,
                      liveliness_lease_duration=Duration(seconds=float(lease_s)))


def _duration(d) -> dict:
    ns = int(d.nanoseconds)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def to_rosbag2_dict(profile: QoSProfile) -> dict:
    """``profile`` as one entry of rosbag2's (Jazzy) ``offered_qos_profiles`` YAML list."""
    return {
        'history': HistoryPolicy(profile.history).name.lower(),
        'depth': int(profile.depth),
        'reliability': ReliabilityPolicy(profile.reliability).name.lower(),
        'durability': DurabilityPolicy(profile.durability).name.lower(),
        'deadline': _duration(profile.deadline),
        'lifespan': _duration(profile.lifespan),
        'liveliness': LivelinessPolicy(profile.liveliness).name.lower(),
        'liveliness_lease_duration': _duration(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


__all__ = ['LOCKSTEP_DEPTH', 'LATCHED_DEPTH', 'TGC_DEPTH', 'TGC', 'LOCKSTEP', 'LATCHED', 'CLOCK', 'VISUALIZATION', 'METRICS', 'TEAM_READY',
           'qos_for_topic', 'with_liveliness', 'to_rosbag2_dict']
