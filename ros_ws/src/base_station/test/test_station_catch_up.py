"""A restarted station's catch-up rule, without DDS: it observes nothing before every input has matched."""

from __future__ import annotations

from base_station import station_ros
from base_station.station_ros import CATCH_UP_S, BaseStationNode


class _Sub:
    def __init__(self, count: int) -> None:
        self.count = count

    def get_publisher_count(self) -> int:
        return self.count


def _station(n: int, caught_up_at: float) -> BaseStationNode:
    node = object.__new__(BaseStationNode)   # the rule reads only these attributes
    node.n = n
    node.caught_up_at = caught_up_at
    node.inputs_matched_at = None
    node.subs = [_Sub(1) for _ in range(n)] + [_Sub(n), _Sub(1)]   # estimates, /diagnostics, poses
    return node


def test_a_restarted_station_waits_for_every_input_then_the_catch_up_time(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(station_ros.time, 'monotonic', lambda: clock[0])
    node = _station(4, caught_up_at=100.0)
    team = [0, 1, 2, 3]
    assert node._behind(team)                    # within CATCH_UP_S of its first done marker
    clock[0] += CATCH_UP_S
    node.subs[2].count = 0                       # robot 2's estimate writer not matched yet
    assert node._behind(team)
    node.subs[2].count = 1
    node.subs[4].count = 3                       # one robot's report writer missing
    assert node._behind(team)
    node.subs[4].count = 4
    assert node._behind(team)                    # all matched now: CATCH_UP_S more
    assert node.inputs_matched_at == clock[0]
    clock[0] += CATCH_UP_S
    assert not node._behind(team)
    node.subs[4].count = 0                       # matched once is enough
    assert not node._behind(team)


def test_a_lost_robot_is_not_waited_for(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(station_ros.time, 'monotonic', lambda: clock[0])
    node = _station(4, caught_up_at=100.0 - CATCH_UP_S)
    node.subs[3].count = 0                       # robot 3 is gone: its writer never matches
    node.subs[4].count = 3
    assert node._behind([0, 1, 2, 3])
    assert node._behind([0, 1, 2])               # its three inputs are in: CATCH_UP_S more
    clock[0] += CATCH_UP_S
    assert not node._behind([0, 1, 2])
