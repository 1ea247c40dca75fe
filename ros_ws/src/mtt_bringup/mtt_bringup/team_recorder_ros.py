"""The team's recorder: :class:`mtt_recorder.recorder_ros.RecorderNode` joined to the ready barrier.

It announces itself on ``/team/ready`` only once every one of its subscriptions has matched a
publisher, so the world does not start the clock before the recording can see every topic.
"""

from __future__ import annotations

import sys

from mtt_msgs_py import topics
from mtt_runtime.node_main import run_node
from mtt_runtime.ready_barrier import ReadyBarrier
from mtt_recorder.recorder_ros import RecorderNode

#: Topics that may legitimately have no publisher when the run starts.
OPTIONAL_TOPICS = {topics.RECORDER_READY}


class TeamRecorderNode(RecorderNode):
    """Recorder that passes the ready barrier once all its subscriptions are matched."""

    def __init__(self, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        # announced until the clock starts
        self.barrier = ReadyBarrier(self, inputs=self._barrier_inputs, started=lambda: self._clock_ns > 0)

    def _barrier_inputs(self) -> list:
        return [s for t, s in self._subs.items() if s is not None and t not in OPTIONAL_TOPICS]


def main(args=None) -> int:
    """Record until SIGINT/SIGTERM, then finish the MCAP file."""
    return run_node(TeamRecorderNode, 'recorder', args)


if __name__ == '__main__':
    sys.exit(main())
