"""World: determinism, independence of the random streams, step order, degradation schedules."""

import dataclasses

import numpy as np
import pytest

from mtt_msgs_py.types import Waypoints
from sim_world.config import DegradationConfig, WorldScenario
from sim_world.degradation import DegradationSchedule, random_pd_matrix
from sim_world.robots import initial_positions
from sim_world.world import World


def with_faults(scenario: WorldScenario, **kw) -> WorldScenario:
    return dataclasses.replace(scenario, degradation=dataclasses.replace(scenario.degradation, **kw))


def assert_steps_equal(a, b):
    assert a.step == b.step and a.degraded == b.degraded
    np.testing.assert_array_equal(a.truth.states, b.truth.states)
    np.testing.assert_array_equal(a.truth.ids, b.truth.ids)
    np.testing.assert_array_equal(a.positions, b.positions)
    for ma, mb in zip(a.measurements, b.measurements):
        np.testing.assert_array_equal(ma.z, mb.z)
        np.testing.assert_array_equal(ma.R, mb.R)


def test_same_seed_same_run_and_different_seed_differs(world_scenario):
    s = world_scenario('paper')
    w1, w2, w3 = World(s, 5, 7), World(s, 5, 7), World(s, 5, 8)
    differs = False
    for k in range(40):
        a, b, c = w1.step(), w2.step(), w3.step()
        assert a.step == k
        assert_steps_equal(a, b)
        differs |= a.truth.states.shape != c.truth.states.shape or not np.array_equal(a.truth.states, c.truth.states)
    assert differs


def test_targets_and_faults_do_not_depend_on_where_robots_fly(world_scenario):
    s = with_faults(world_scenario('paper'), mode='every', every=3)
    still, moving = World(s, 4, 3), World(s, 4, 3)
    moving.set_waypoints(Waypoints(epoch=1, positions=moving.positions + np.array([20.0, 30.0, 10.0])))
    seen_diff = False
    for _ in range(30):
        a, b = still.step(), moving.step()
        np.testing.assert_array_equal(a.truth.states, b.truth.states)
        assert a.degraded == b.degraded
        for ra, rb in zip(still.R, moving.R):
            np.testing.assert_array_equal(ra, rb)
        seen_diff |= any(len(x.z) != len(y.z) for x, y in zip(a.measurements, b.measurements))
    assert seen_diff  # the scans did change
    # nor on the team size (the birth and motion streams are the first children of the seed)
    small, big = World(s, 2, 3), World(s, 9, 3)
    for _ in range(20):
        np.testing.assert_array_equal(small.step().truth.states, big.step().truth.states)


def test_step_order_measurements_use_this_steps_position_and_R(world_scenario):
    s = with_faults(world_scenario(), mode='list', events=((0, 1), (2, 0)))
    w = World(s, 3, 1)
    start = w.positions
    w.set_waypoints(Waypoints(epoch=1, positions=start + np.array([0.0, 40.0, 0.0])))
    r0 = w.R
    ws = w.step()                                     # step 0: robots already moved, robot 1 degraded
    assert ws.degraded == [1]
    np.testing.assert_allclose(ws.positions, start + np.array([0.0, s.robots.max_speed, 0.0]))
    for i, m in enumerate(ws.measurements):
        np.testing.assert_array_equal(m.position, ws.positions[i])
        np.testing.assert_array_equal(m.R, w.R[i])
    assert np.trace(ws.measurements[1].R) > np.trace(r0[1])
    np.testing.assert_array_equal(ws.measurements[0].R, r0[0])


def test_degradation_raises_trace_exactly_at_scheduled_steps(world_scenario):
    events = ((4, 2), (9, 0), (9, 2), (15, 1))
    s = with_faults(world_scenario(), mode='list', events=events)
    w = World(s, 3, 11)
    trace = np.array([np.trace(r) for r in w.R])
    for k in range(20):
        ws = w.step()
        new = np.array([np.trace(r) for r in w.R])
        hit = sorted({r for (step, r) in events if step == k})
        assert ws.degraded == hit
        assert w.degraded == sorted({r for (step, r) in events if step <= k})   # permanent
        rose = np.flatnonzero(new > trace + 1e-12).tolist()
        assert rose == hit
        np.testing.assert_array_equal(new[[i for i in range(3) if i not in hit]],
                                      trace[[i for i in range(3) if i not in hit]])
        for i in hit:  # stays SPD
            assert np.linalg.eigvalsh(w.R[i]).min() > 0
        trace = new


def test_every_f_steps_degrades_a_random_robot(world_scenario):
    s = with_faults(world_scenario(), mode='every', every=5)
    w = World(s, 6, 2)
    chosen = []
    for k in range(61):
        ws = w.step()
        assert (len(ws.degraded) == 1) == (k > 0 and k % 5 == 0), k
        chosen += ws.degraded
    assert len(set(chosen)) > 1   # not always the same robot
    assert World(with_faults(s, mode='none'), 3, 2).step().degraded == []


def test_schedule_does_not_depend_on_query_order():
    cfg = DegradationConfig(mode='every', every=4)
    a = DegradationSchedule(cfg, 5, np.random.default_rng(9))
    b = DegradationSchedule(cfg, 5, np.random.default_rng(9))
    late = b.events_at(40)
    seq = [a.events_at(k) for k in range(41)]
    assert late[0][0] == seq[40][0][0]
    np.testing.assert_array_equal(late[0][1], seq[40][0][1])
    assert [len(e) for e in seq] == [int(k > 0 and k % 4 == 0) for k in range(41)]


def test_list_events_validated_against_team_size(world_scenario):
    s = with_faults(world_scenario(), mode='list', events=((3, 4),))
    with pytest.raises(ValueError, match=r'degradation.events\[0\]'):
        World(s, 3, 0)
    World(s, 5, 0)
    with pytest.raises(ValueError, match='events'):
        DegradationConfig(mode='list', events=((-2, 0),))


def test_random_pd_matrix_eigenvalues():
    rng = np.random.default_rng(3)
    for _ in range(200):
        D = random_pd_matrix(rng, 2.0)
        np.testing.assert_allclose(D, D.T)
        ev = np.linalg.eigvalsh(D)
        assert ev.min() >= 1.0 - 1e-12 and ev.max() <= 3.0 + 1e-12


def test_world_initial_state_and_bad_arguments(world_scenario):
    s = world_scenario()
    w = World(s, 4, 0)
    np.testing.assert_array_equal(w.positions, initial_positions(4, s))
    assert len(w.R) == 4 and all(np.array_equal(r, s.sensor.R_matrix) for r in w.R)
    with pytest.raises(ValueError, match='n_robots'):
        World(s, 0, 0)
    with pytest.raises(ValueError, match='seed'):
        World(s, 2, -1)
    with pytest.raises(ValueError, match='waypoints'):
        w.set_waypoints(Waypoints(epoch=1, positions=np.zeros((3, 3))))


def test_truth_ids_are_unique_over_a_run(world_scenario):
    w = World(world_scenario('paper'), 3, 5)
    seen = {}
    for _ in range(80):
        ws = w.step()
        assert len(np.unique(ws.truth.ids)) == len(ws.truth.ids)
        for tid, st in zip(ws.truth.ids, ws.truth.states):
            seen.setdefault(int(tid), st)
    assert len(seen) > 40


def test_core_modules_do_not_import_rclpy():
    import subprocess
    import sys
    code = ('import sys, sim_world.config, sim_world.targets, sim_world.robots, sim_world.sensors, '
            'sim_world.degradation, sim_world.metrics, sim_world.world; '
            'sys.exit(1 if any(m.split(".")[0] == "rclpy" for m in sys.modules) else 0)')
    assert subprocess.run([sys.executable, '-c', code], check=False).returncode == 0


def test_a_robot_that_flew_away_and_back_sees_what_it_would_have_seen(world_scenario):
    """Common random numbers: a scan draws from the stream of its (step, robot), so a detour
    that used other draws leaves the scans after the return as they were without it."""
    s = world_scenario('paper')
    a, b = World(s, 2, 11), World(s, 2, 11)
    home = a.positions.copy()
    away = home.copy()
    away[0, 0] = s.robots.box_max[0] if home[0, 0] < 0 else s.robots.box_min[0]
    same_after_return, seen_away = 0, set()
    for k in range(100):
        if k == 40:                                     # the box has filled: the detour sees other targets
            b.set_waypoints(Waypoints(epoch=1, positions=away))
        if k == 50:
            b.set_waypoints(Waypoints(epoch=2, positions=home))
        wa, wb = a.step(), b.step()
        if not np.array_equal(wa.positions[0], wb.positions[0]):
            seen_away.add(wb.measurements[0].z.shape[0] - wa.measurements[0].z.shape[0])
        elif k > 50:
            np.testing.assert_array_equal(wa.measurements[0].z, wb.measurements[0].z)
            same_after_return += 1
    assert len(seen_away) > 1 and same_after_return > 20    # the detour drew differently, then nothing differs


def test_a_scan_stream_is_keyed_by_step_and_robot(world_scenario):
    w = World(world_scenario(), 2, 4)
    x = [w.sensor_rng(k, i).random() for k in range(3) for i in range(2)]
    assert len(set(x)) == 6                                        # distinct streams
    assert w.sensor_rng(1, 1).random() == x[3]                     # reproducible
