"""Every topic name of the system, in one place.

Per-robot topics live under the robot's namespace ``/robot_<i>``; a node started in that
namespace can use the relative names (``TGC``, ``ESTIMATE``, ...). The README of this package
has the full table (type, publisher, subscribers, layout).
"""

from __future__ import annotations

# Global topics.
CLOCK = '/clock'
TRUTH = '/world/truth'
ROBOT_POSES = '/world/robot_poses'
DIAGNOSTICS = '/diagnostics'
CONFIGURATION = '/base_station/configuration'
WAYPOINTS = '/base_station/waypoints'
DECISION = '/base_station/decision'
BASE_STATION_DONE = '/base_station/done'
VISUALIZATION = '/visualization'
#: Each step's evaluation (per robot: OSPA, cardinality, the true count it is scored against).
METRICS = '/metrics'
SUMMARY = '/run/summary'
#: Latched: the robots the world declared lost by the liveness rule (``team.node_timeout_s``).
LOSSES = '/world/losses'
RECORDER_READY = '/recorder/ready'
#: Latched topic on which every node announces that it is connected (the ready barrier).
TEAM_READY = '/team/ready'

# Per-robot topics, relative to the robot's namespace.
MEASUREMENTS = 'measurements'
POSE = 'pose'
TGC = 'tgc'
ESTIMATE = 'estimate'
DONE = 'done'
PER_ROBOT = (MEASUREMENTS, POSE, TGC, ESTIMATE, DONE)

BASE_STATION_NAME = 'base_station'
WORLD_NAME = 'world'
RECORDER_NAME = 'recorder'
TRACKER_NAME = 'tracker'

# Full ROS 2 type names, as the recorder and `ros2 topic` spell them.
TYPE_FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
TYPE_HEADER = 'std_msgs/msg/Header'
TYPE_STRING = 'std_msgs/msg/String'
TYPE_POSE_ARRAY = 'geometry_msgs/msg/PoseArray'
TYPE_POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
TYPE_DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
TYPE_MARKER_ARRAY = 'visualization_msgs/msg/MarkerArray'
TYPE_CLOCK = 'rosgraph_msgs/msg/Clock'
TYPE_JOINT_STATE = 'sensor_msgs/msg/JointState'

_GLOBAL_TYPES = {
    CLOCK: TYPE_CLOCK,
    TRUTH: TYPE_FLOAT64_MULTI_ARRAY,
    ROBOT_POSES: TYPE_POSE_ARRAY,
    DIAGNOSTICS: TYPE_DIAGNOSTIC_ARRAY,
    CONFIGURATION: TYPE_FLOAT64_MULTI_ARRAY,
    WAYPOINTS: TYPE_POSE_ARRAY,
    DECISION: TYPE_STRING,
    BASE_STATION_DONE: TYPE_HEADER,
    VISUALIZATION: TYPE_MARKER_ARRAY,
    METRICS: TYPE_JOINT_STATE,
    SUMMARY: TYPE_STRING,
    LOSSES: TYPE_STRING,
    RECORDER_READY: TYPE_HEADER,
}

_ROBOT_TYPES = {
    MEASUREMENTS: TYPE_FLOAT64_MULTI_ARRAY,
    POSE: TYPE_POSE_STAMPED,
    TGC: TYPE_FLOAT64_MULTI_ARRAY,
    ESTIMATE: TYPE_FLOAT64_MULTI_ARRAY,
    DONE: TYPE_HEADER,
}


def robot_ns(i: int) -> str:
    """Namespace (no leading slash) of robot ``i``: ``'robot_<i>'``."""
    if int(i) != i or i < 0:
        raise ValueError(f'i: robot index must be a non-negative integer, got {i!r}')
    return f'robot_{int(i)}'


def robot_index(name: str) -> int:
    """Inverse of :func:`robot_ns`: ``'robot_3'`` (or ``'/robot_3'``) -> 3; else ValueError."""
    s = name[1:] if name.startswith('/') else name
    head, sep, tail = s.partition('_')
    if head != 'robot' or not sep or not (tail.isascii() and tail.isdigit()) or (len(tail) > 1 and tail[0] == '0'):
        raise ValueError(f'name: not a robot namespace, got {name!r}')
    return int(tail)


def robot_topic(i: int, name: str) -> str:
    """Absolute name of per-robot topic ``name`` of robot ``i``, e.g. ``'/robot_3/tgc'``."""
    if name not in PER_ROBOT:
        raise ValueError(f'name: not a per-robot topic, got {name!r} (known: {PER_ROBOT})')
    return f'/{robot_ns(i)}/{name}'


def measurements_topic(i: int) -> str:
    """``/robot_<i>/measurements``."""
    return robot_topic(i, MEASUREMENTS)


def pose_topic(i: int) -> str:
    """``/robot_<i>/pose``."""
    return robot_topic(i, POSE)


def tgc_topic(i: int) -> str:
    """``/robot_<i>/tgc``."""
    return robot_topic(i, TGC)


def estimate_topic(i: int) -> str:
    """``/robot_<i>/estimate``."""
    return robot_topic(i, ESTIMATE)


def done_topic(i: int) -> str:
    """``/robot_<i>/done``."""
    return robot_topic(i, DONE)


def node_fqn(name: str, i: int | None = None) -> str:
    """Fully qualified name of a team node: ``/world``, or ``/robot_<i>/tracker`` with ``i``."""
    return f'/{name}' if i is None else f'/{robot_ns(i)}/{name}'


def all_topics(n: int) -> list:
    """Every ``(topic, type)`` pair of a team of ``n`` robots: global topics, then robot by robot."""
    if int(n) != n or n < 1:
        raise ValueError(f'n: team size must be a positive integer, got {n!r}')
    out = list(_GLOBAL_TYPES.items())
    for i in range(int(n)):
        out.extend((robot_topic(i, t), ty) for t, ty in _ROBOT_TYPES.items())
    return out


def topic_type(topic: str) -> str:
    """The ROS 2 type name of ``topic`` (global or ``/robot_<i>/...``); ValueError if unknown."""
    if topic in _GLOBAL_TYPES:
        return _GLOBAL_TYPES[topic]
    parts = topic.split('/')
    if len(parts) == 3 and parts[0] == '' and parts[2] in _ROBOT_TYPES:
        robot_index(parts[1])
        return _ROBOT_TYPES[parts[2]]
    raise ValueError(f'topic: unknown topic {topic!r}')


__all__ = ['CLOCK', 'TRUTH', 'ROBOT_POSES', 'DIAGNOSTICS', 'CONFIGURATION', 'WAYPOINTS', 'DECISION',
           'BASE_STATION_DONE', 'VISUALIZATION', 'METRICS', 'SUMMARY', 'LOSSES', 'RECORDER_READY', 'TEAM_READY', 'MEASUREMENTS', 'POSE', 'TGC', 'ESTIMATE',
           'DONE', 'PER_ROBOT', 'BASE_STATION_NAME', 'WORLD_NAME', 'RECORDER_NAME', 'TRACKER_NAME', 'node_fqn', 'robot_ns', 'robot_index',
           'robot_topic', 'measurements_topic', 'pose_topic', 'tgc_topic', 'estimate_topic',
           'done_topic', 'all_topics', 'topic_type']
