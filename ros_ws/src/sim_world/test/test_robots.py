"""Robot bodies (bounded-speed flight to waypoints) and the initial line-graph formation."""


import numpy as np
import pytest

from sim_world.robots import RobotBodies, initial_positions


def test_initial_positions_in_a_tight_box_use_layers(world_scenario):
    # a box of 2 x 2 lattice cells per layer forces the snake up into further layers
    s = world_scenario(overrides={'robots': {'box_min': [0.0, 0.0, 0.0], 'box_max': [10.0, 10.0, 40.0],
                                             'initial_spacing': 10.0, 'altitude': 0.0}})
    X = initial_positions(12, s)
    assert len(np.unique(X[:, 2])) == 3
    np.testing.assert_allclose(np.linalg.norm(np.diff(X, axis=0), axis=1), 10.0)
    assert len({tuple(x) for x in X}) == 12
    with pytest.raises(ValueError, match='fit'):
        initial_positions(21, s)
    with pytest.raises(ValueError, match='n'):
        initial_positions(0, s)


def test_robots_never_exceed_max_speed_and_reach_waypoint(world_scenario):
    s = world_scenario()
    rng = np.random.default_rng(31)
    lo, hi = np.array(s.robots.box_min), np.array(s.robots.box_max)
    bodies = RobotBodies(rng.uniform(lo, hi, size=(6, 3)), s.robots)
    for _ in range(5):
        wp = rng.uniform(lo, hi, size=(6, 3))
        expected = int(np.ceil(np.linalg.norm(wp - bodies.positions, axis=1).max() / s.robots.max_speed))
        bodies.set_waypoints(wp)
        steps = 0
        while not np.array_equal(bodies.positions, wp) and steps < 500:
            before = bodies.positions.copy()
            bodies.move()
            steps += 1
            assert np.all(np.linalg.norm(bodies.positions - before, axis=1) <= s.robots.max_speed + 1e-9)
        np.testing.assert_array_equal(bodies.positions, wp)
        # flying straight at full speed, the farthest robot needs ceil(distance / max_speed) steps
        assert steps == expected


def test_robot_moves_along_the_straight_segment(world_scenario):
    s = world_scenario()
    bodies = RobotBodies(np.array([[0.0, 0.0, 10.0]]), s.robots)
    bodies.set_waypoints(np.array([[30.0, 40.0, 10.0]]))   # 50 m away
    bodies.move()
    np.testing.assert_allclose(bodies.positions, [[3.0, 4.0, 10.0]])   # 5 m along (0.6, 0.8)
    for _ in range(9):
        bodies.move()
    np.testing.assert_array_equal(bodies.positions, [[30.0, 40.0, 10.0]])


def test_waypoints_validated(world_scenario):
    s = world_scenario()
    bodies = RobotBodies(np.zeros((2, 3)), s.robots)
    with pytest.raises(ValueError, match='shape'):
        bodies.set_waypoints(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r'waypoints.positions\[1\]'):
        bodies.set_waypoints(np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 500.0]]))
    bodies.set_waypoints(np.array([[0.0, 0.0, -1e-9], [0.0, 0.0, 1.0]]))   # round-off is clipped
    assert bodies.waypoints[0, 2] == 0.0
