"""Fuzzer node: malformed messages on every topic the team decodes, while the team runs.

``rate_hz`` times a second it publishes one malformed message on each topic of
:func:`mtt_bringup.fuzz_mutations.team_targets` (every robot's T-GC packets, scans, estimates and done
markers; the configuration, the base station's done marker, the sensor-quality reports, the
robot poses, the waypoints, the decision records and the world's losses), drawn by
:class:`mtt_bringup.fuzz_mutations.Garbage` from the seeded mutator of the decoder fuzz. Only
mutations that every subscriber's decoder rejects are sent, so the team's results do not change:
each one costs its receivers a throttled warning and a count (``RejectionCounter``).

Its publishers are reliable and transient-local with a history of one message: that serves
every reader the team has (a transient-local reader matches only a transient-local writer), a
late subscriber is replayed at most one malformed message, and the team's own history is not
crowded out. They offer no liveliness lease, so they never match a reader that asks for one
(the world's done markers under ``team.node_timeout_s``): a second writer on a robot's done
topic must not keep that robot alive.

Parameters: ``n_robots``, ``consensus_rounds``, ``rate_hz``, ``seed``, ``step_period_ns``.
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mtt_msgs_py.convert import STEP_PERIOD_NS
from mtt_bringup.fuzz_mutations import Garbage, team_targets
from mtt_runtime.node_main import run_node
from mtt_runtime.node_params import declare
from mtt_runtime.spinning import steady_clock

#: The node's name (``/fuzzer``).
FUZZER_NAME = 'fuzzer'

#: Highest rate the node accepts [messages per second per topic].
MAX_RATE_HZ = 1000.0


def fuzzer_profile() -> QoSProfile:
    """Reliable, transient-local, a history of one (see the module docstring)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


class FuzzerNode(Node):
    """Publishes malformed messages on the team's decoded topics; see the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__(FUZZER_NAME, **kwargs)
        n = declare(self, 'n_robots', 5, 'team size n', integer_range=(1, 1000))
        rounds = declare(self, 'consensus_rounds', 1, 'consensus rounds L (the trackers\' max_round)',
                         integer_range=(1, 1000))
        self.rate_hz = declare(self, 'rate_hz', 10.0, 'malformed messages per second on each topic',
                               floating_point_range=(0.01, MAX_RATE_HZ))
        seed = declare(self, 'seed', 0, 'seed of the mutations', integer_range=(0, 2 ** 31 - 1))
        period_ns = declare(self, 'step_period_ns', STEP_PERIOD_NS, 'sim-time length of one step [ns]',
                            integer_range=(1, 10 ** 12))
        rng = np.random.default_rng(seed)
        self.targets = team_targets(n, rounds, period_ns, rng)
        self.garbage = Garbage(self.targets, rng, n, rounds)
        self.pubs = {t.topic: self.create_publisher(t.msg_type, t.topic, fuzzer_profile()) for t in self.targets}
        #: Malformed messages published so far, per topic.
        self.sent = {t.topic: 0 for t in self.targets}
        self.timer = self.create_timer(1.0 / self.rate_hz, self.on_timer, clock=steady_clock())

    def on_timer(self) -> None:
        for target in self.targets:
            self.pubs[target.topic].publish(self.garbage.draw(target))
            self.sent[target.topic] += 1


def main(args=None) -> int:
    """Console script ``fuzzer``: publish malformed messages until SIGINT/SIGTERM."""
    return run_node(FuzzerNode, FUZZER_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
