"""``visualization_msgs/MarkerArray`` of one step: the paper's Fig. 2 in Foxglove or RViz.

Overhead view in frame ``map``: robots as dark blue triangles at their altitude, their sensing
discs as light blue translucent cylinders on the ground, target birth areas as light grey discs,
true targets as black crosses, each robot's estimates as orange spheres, communication edges as
lines between robots (drawn red to a degraded robot), and a text label per robot.

Every array starts with a ``DELETEALL`` marker, so markers of the previous step (a target that
died, an edge that was removed) vanish; namespaces and ids are stable across steps
(``ns='robots'``, ``id=i`` for robot ``i``, and so on), so viewers update in place.
"""

from __future__ import annotations

from typing import Iterable, Optional, Sequence

import numpy as np
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from .convert import MAP_FRAME, STEP_PERIOD_NS, step_to_time
from .types import Configuration, Estimate, TruthSnapshot

ROBOT_COLOR = ColorRGBA(r=0.05, g=0.15, b=0.55, a=1.0)
DEGRADED_COLOR = ColorRGBA(r=0.85, g=0.1, b=0.1, a=1.0)
FOV_COLOR = ColorRGBA(r=0.55, g=0.8, b=1.0, a=0.35)
BIRTH_COLOR = ColorRGBA(r=0.75, g=0.75, b=0.75, a=0.35)
TARGET_COLOR = ColorRGBA(r=0.0, g=0.0, b=0.0, a=1.0)
ESTIMATE_COLOR = ColorRGBA(r=1.0, g=0.55, b=0.0, a=0.9)
EDGE_COLOR = ColorRGBA(r=0.2, g=0.2, b=0.2, a=0.8)
WAYPOINT_COLOR = ColorRGBA(r=0.1, g=0.6, b=0.1, a=0.8)

NAMESPACES = ('robots', 'fov', 'labels', 'births', 'targets', 'estimates', 'edges', 'waypoints')
TARGET_CROSS = 1.5   # half-width of a truth '+' [m]
ROBOT_SIZE = 3.0     # side of a robot triangle [m]


def _marker(header: Header, ns: str, mid: int, mtype: int, color: ColorRGBA,
            scale: Sequence[float] = (1.0, 1.0, 1.0),
            position: Sequence[float] = (0.0, 0.0, 0.0)) -> Marker:
    m = Marker(header=header, ns=ns, id=int(mid), type=mtype, action=Marker.ADD, color=color,
               frame_locked=False)
    m.pose = Pose(position=Point(x=float(position[0]), y=float(position[1]), z=float(position[2])),
                  orientation=Quaternion(w=1.0))
    m.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
    return m


def _pt(x: float, y: float, z: float = 0.0) -> Point:
    return Point(x=float(x), y=float(y), z=float(z))


def build_markers(step: int, positions: np.ndarray, fov_radius: "float | Sequence[float]",
                  truth: Optional[TruthSnapshot] = None, estimates: Iterable[Estimate] = (),
                  configuration: Optional[Configuration] = None, degraded: Iterable[int] = (),
                  birth_centres: Optional[np.ndarray] = None, birth_radius: float = 0.0,
                  waypoints: Optional[np.ndarray] = None,
                  period_ns: int = STEP_PERIOD_NS) -> MarkerArray:
    """The MarkerArray of step ``step``.

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Robot positions [m].
    fov_radius : float or sequence of n floats
        Ground sensing-disc radius ``d_sen`` [m].
    truth : TruthSnapshot, optional
        True targets (black '+').
    estimates : iterable of Estimate
        Per-robot estimates; their T-GC means are drawn as orange spheres (``id`` = robot).
    configuration : Configuration, optional
        Communication graph: one line per edge.
    degraded : iterable of int
        Robots with a degraded sensor (drawn red, as are their edges).
    birth_centres : ndarray, shape (b, 2), optional
        Target birth areas, with ``birth_radius`` [m] (light grey discs).
    waypoints : ndarray, shape (n, 3), optional
        Formation targets (green spheres).
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = pos.shape[0]
    radii = np.broadcast_to(np.asarray(fov_radius, dtype=np.float64), (n,))
    bad = {int(i) for i in degraded}
    header = Header(stamp=step_to_time(step, period_ns), frame_id=MAP_FRAME)
    out = MarkerArray()
    out.markers.append(Marker(header=header, action=Marker.DELETEALL))

    for i in range(n):
        x, y, z = pos[i]
        color = DEGRADED_COLOR if i in bad else ROBOT_COLOR
        tri = _marker(header, 'robots', i, Marker.TRIANGLE_LIST, color)
        s = ROBOT_SIZE
        tri.points = [_pt(x, y + s, z), _pt(x - 0.87 * s, y - 0.5 * s, z), _pt(x + 0.87 * s, y - 0.5 * s, z)]
        out.markers.append(tri)
        out.markers.append(_marker(header, 'fov', i, Marker.CYLINDER, FOV_COLOR,
                                   (2 * radii[i], 2 * radii[i], 0.05), (x, y, 0.0)))
        label = _marker(header, 'labels', i, Marker.TEXT_VIEW_FACING, color, (1, 1, 3.0), (x, y, z + 4.0))
        label.text = f'{i}' + (' (degraded)' if i in bad else '')
        out.markers.append(label)

    if birth_centres is not None:
        for b, c in enumerate(np.asarray(birth_centres, dtype=np.float64).reshape(-1, 2)):
            out.markers.append(_marker(header, 'births', b, Marker.CYLINDER, BIRTH_COLOR,
                                       (2 * birth_radius, 2 * birth_radius, 0.02), (c[0], c[1], -0.05)))

    if truth is not None:
        cross = _marker(header, 'targets', 0, Marker.LINE_LIST, TARGET_COLOR, (0.4, 0, 0))
        d = TARGET_CROSS
        for x, y in np.asarray(truth.states, dtype=np.float64).reshape(-1, 4)[:, :2]:
            cross.points.extend([_pt(x - d, y), _pt(x + d, y), _pt(x, y - d), _pt(x, y + d)])
        out.markers.append(cross)

    for e in estimates:
        sph = _marker(header, 'estimates', e.robot, Marker.SPHERE_LIST, ESTIMATE_COLOR, (1.5, 1.5, 1.5))
        sph.points = [_pt(x, y, 0.2) for x, y in e.tgcs.means[:, :2]]
        out.markers.append(sph)

    if configuration is not None:
        lines = _marker(header, 'edges', 0, Marker.LINE_LIST, EDGE_COLOR, (0.3, 0, 0))
        for i, j in configuration.edges():
            if i >= n or j >= n:
                raise ValueError(f'configuration: edge ({i}, {j}) for a team of {n} positions')
            lines.points.extend([_pt(*pos[i]), _pt(*pos[j])])
            c = DEGRADED_COLOR if (i in bad or j in bad) else EDGE_COLOR
            lines.colors.extend([c, c])
        out.markers.append(lines)

    if waypoints is not None:
        wp = _marker(header, 'waypoints', 0, Marker.SPHERE_LIST, WAYPOINT_COLOR, (1.0, 1.0, 1.0))
        wp.points = [_pt(*p) for p in np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)]
        out.markers.append(wp)
    return out


__all__ = ['NAMESPACES', 'build_markers']
