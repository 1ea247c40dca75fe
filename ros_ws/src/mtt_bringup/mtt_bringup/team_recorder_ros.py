"""The team's recorder: :class:`mtt_msgs_py.recorder_ros.RecorderNode` joined to the ready barrier.

It announces itself on ``/team/ready`` only once every one of its subscriptions has matched a
publisher, so the world does not start the clock before the recording can see every topic.
"""

from __future__ import annotations

import sys
import time

from std_msgs.msg import Header

from mtt_msgs_py import qos, topics
from mtt_msgs_py.ready_barrier import ready_msg
from mtt_msgs_py.node_main import run_node
from mtt_msgs_py.spinning import steady_clock
from mtt_msgs_py.recorder_ros import RecorderNode

#: Topics that may legitimately have no publisher when the run starts.
OPTIONAL_TOPICS = {topics.RECORDER_READY}


class TeamRecorderNode(RecorderNode):
    """Recorder that passes the ready barrier once all its subscriptions are matched."""

    def __init__(self, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        self._team_ready = self.create_publisher(Header, topics.TEAM_READY, qos.TEAM_READY)
        self._next_ready = 0.0
        self._barrier_timer = self.create_timer(0.05, self._check_ready, clock=steady_clock())

    def _check_ready(self) -> None:
        # re-announced until the clock starts: a latched sample can be missed by a late reader
        if self._clock_ns > 0 or time.monotonic() < self._next_ready:
            return
        subs = [s for t, s in self._subs.items() if s is not None and t not in OPTIONAL_TOPICS]
        if subs and all(s.get_publisher_count() >= 1 for s in subs):
            self._team_ready.publish(ready_msg(self.get_fully_qualified_name()))
            self._next_ready = time.monotonic() + 0.5


def main(args=None) -> int:
    """Record until SIGINT/SIGTERM, then finish the MCAP file."""
    return run_node(TeamRecorderNode, 'recorder', args)


if __name__ == '__main__':
    sys.exit(main())
