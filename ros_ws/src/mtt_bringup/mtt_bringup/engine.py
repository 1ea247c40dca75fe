"""Headless team engine: the world, n trackers and the base station in one loop, no ROS.

It is the reference for the ROS system (which must reproduce its per-step numbers) and the
engine of large experiment sweeps. One step follows docs/ARCHITECTURE.md:

1. ``world.step()``;
2. every tracker's ``local_update`` with its own scan;
3. ``L`` synchronous consensus rounds: every tracker's packet of round ``l`` is built before
   any tracker fuses, then each fuses its neighbours' packets with its row of ``A``; a packet
   the message-loss rule drops (``faults.drop_rate``, :mod:`tracker_node.packet_drop`) reaches
   nobody, and its receivers fuse the round without it (renormalising their row); with the
   compiled kernel a round is one call for the whole team (:mod:`tracker_node.team_rounds`),
   the same to the bit;
4. estimates and sensor-quality reports;
5. ``station.observe``: a decision holds from step ``k + 1`` (configuration and waypoints).

A robot lost at step ``k`` (``failures``, :meth:`sim_world.config.FailuresConfig.schedule`)
takes no part from ``k`` on: no local update, no packets, no estimate. Its neighbours fuse
without it (their rows renormalise, as for a dropped packet) until the base station's
reconfiguration around the loss holds (from ``k + 1``, :mod:`base_station.station`), and the
metrics leave it out.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from base_station import strategies
from base_station.station import BaseStation, Decision
from tracker_node.packet_drop import dropped_senders
from mtt_msgs_py.types import Configuration
from mtt_bringup.scenario import Scenario
from sim_world.evaluation import RunLog, StepEvaluation
from sim_world.run_summary import build_summary
from sim_world.world import World, WorldStep
from tracker_node import fusion_rules
from tracker_node.consensus import fusion_row, heard_weights
from tracker_node.team_rounds import TeamRounds
from tracker_node.tracker import Tracker


#: Most threads a headless team runs its trackers on.
MAX_THREADS = 64


@dataclass
class StepRecord:
    """Everything one step produced (kept only when the caller asks for it)."""

    world: WorldStep
    configuration: Configuration
    estimates: list
    qualities: list
    evaluation: StepEvaluation
    decision: Optional[Decision] = None


@dataclass
class RunResult:
    """Outcome of :meth:`HeadlessTeam.run`: the summary dict and, optionally, every step."""

    summary: dict
    steps: list = field(default_factory=list)


class HeadlessTeam:
    """A whole team driven in one process, deterministically for a seed.

    Parameters
    ----------
    scenario : Scenario
        World, sensor, filter, reconfiguration and formation settings.
    n_robots : int
        Team size ``n`` (>= 1).
    seed : int
        Seed of the world and the base station (same seed, same run).
    fusion : str
        Fusion rule of every tracker, a name of :data:`tracker_node.fusion_rules.RULES`
        (``'gmf'``, ``'amf'``).
    strategy : str
        Reconfiguration strategy of the base station, a name of
        :data:`base_station.strategies.STRATEGIES` (``'tc'``, ``'rc'``, ``'greedy'``, ``'random'``,
        ``'none'``).
    on_packets : callable, optional
        Called with each consensus round's packets once they are built, before any tracker
        fuses them (the recording of a headless run): one per robot in robot order, without
        the packets the message-loss rule dropped (a ROS sender does not publish those).
    threads : int
        Threads that run the trackers' local updates and fusions (default 1, ``1..64``). The
        compiled kernels release the GIL, so on several cores the rounds take less wall time.
        The run is the same to the bit: within a step's phase every tracker reads only its own
        state and the packets built before the round.
    team_rounds : bool
        Run each step's consensus rounds as :class:`~tracker_node.team_rounds.TeamRounds` (one
        compiled call per round and thread) when the trackers support it and no ``on_packets``
        needs the packets (default True); False calls every tracker's ``fuse``. Both give the
        same run to the bit.

    Raises
    ------
    ValueError
        On an unknown fusion rule or strategy, ``n_robots < 1`` or a bad ``threads``.
    """

    def __init__(self, scenario: Scenario, n_robots: int, seed: int, fusion: str = 'gmf',
                 strategy: str = 'none', on_packets: Optional[Callable[[list], None]] = None,
                 threads: int = 1, team_rounds: bool = True) -> None:
        fusion_rules.rule(fusion)  # ValueErrors naming the known rules and strategies
        strategies.strategy(strategy)
        if n_robots < 1:
            raise ValueError(f'n_robots: must be >= 1, got {n_robots!r}')
        if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= MAX_THREADS:
            raise ValueError(f'threads: expected an integer in 1..{MAX_THREADS}, got {threads!r}')
        self.threads = threads
        self.team_rounds = bool(team_rounds)
        self._pool: Optional[ThreadPoolExecutor] = None
        self.scenario = scenario
        self.n = int(n_robots)
        self.seed = int(seed)
        self.fusion = fusion
        self.strategy = strategy
        self.on_packets = on_packets
        self.world = World(scenario, self.n, self.seed)
        self.trackers = [Tracker(i, scenario.filter, fusion) for i in range(self.n)]
        self.station = BaseStation(self.n, scenario.reconfig, scenario.formation, strategy, fusion, self.seed,
                                   initial_positions=np.array(self.world.positions, dtype=float))
        self.configuration = self.station.configuration
        self._pending: Optional[Configuration] = None
        self.rounds = scenario.filter.rounds(self.n)
        self.log = RunLog(scenario)
        self.degradations = self.log.degradations
        self.reconfigurations: list = []
        # the horizon is unbounded: a schedule's prefix does not depend on the run's length
        self.loss_schedule = scenario.failures.schedule(self.n, self.seed, 2 ** 62)
        self._last_reports: dict = {}   # robot -> (Estimate, SensorQuality) of its last step
        self.drop_rate = float(scenario.faults.drop_rate)
        #: T-GC packets dropped at the sender so far (the message-loss rule).
        self.dropped_packets = 0

    def step(self) -> StepRecord:
        """Run one full time step and return what it produced."""
        ws = self.world.step()
        k = ws.step
        if self._pending is not None and self._pending.start_step <= k:
            self.configuration, self._pending = self._pending, None
        config = self.configuration
        self.log.robots_lost(k, [r for step, r in self.loss_schedule if step == k])
        live = [i for i in range(self.n) if i not in self.log.lost]
        self._each(live, lambda i: self.trackers[i].local_update(ws.measurements[i]))
        rows = {i: fusion_row(config, i) for i in live}
        team = [self.trackers[i] for i in live]
        if self.team_rounds and self.on_packets is None and TeamRounds.supported(team):
            self._team_rounds(k, live, rows, team)
        else:
            for rnd in range(self.rounds):
                dropped = set(dropped_senders(self.seed, k, rnd, live, self.drop_rate))
                self.dropped_packets += len(dropped)
                packets = {i: self.trackers[i].packet(k, rnd, config.epoch) for i in live if i not in dropped}
                if self.on_packets is not None:
                    self.on_packets(list(packets.values()))
                last = rnd == self.rounds - 1
                self._each(live, lambda i: self.trackers[i].fuse(
                    rows[i], {j: packets[j] for j in config.neighbours(i) if j in packets}, last=last))
        for i in live:
            t = self.trackers[i]
            self._last_reports[i] = (t.estimate(k, config.epoch), t.quality(k))
        estimates = [self._last_reports[i][0] for i in range(self.n)]
        qualities = [self._last_reports[i][1] for i in range(self.n)]
        self.log.degraded(k, ws.degraded, self.world.R)
        decision = self.station.observe(k, qualities, estimates, ws.positions, lost=sorted(self.log.lost))
        if decision is not None:
            self.reconfigurations.append(decision.record)
            if decision.configuration.epoch != config.epoch:
                self._pending = decision.configuration
                self.world.set_waypoints(decision.waypoints)
        evaluation = self.log.evaluate(ws.truth, ws.positions, estimates)
        return StepRecord(ws, config, estimates, qualities, evaluation, decision)

    def _team_rounds(self, k: int, live: list, rows: dict, team: list) -> None:
        """The step's rounds as :class:`~tracker_node.team_rounds.TeamRounds` (what the per-robot
        :meth:`Tracker.fuse` calls give, to the bit, without building the packets).

        A robot's row in a round is its row of A over itself and the live neighbours whose packet
        the message-loss rule kept, renormalised, as :meth:`Tracker.fuse` renormalises it.
        """
        rounds = TeamRounds(team, blocks=self.threads)
        alive = set(live)
        full = [heard_weights(rows[i], i, alive) for i in live]
        for rnd in range(self.rounds):
            dropped = set(dropped_senders(self.seed, k, rnd, live, self.drop_rate))
            self.dropped_packets += len(dropped)
            sent = alive - dropped
            # a row changes only where a neighbour's packet is missing
            heard = [full[s] if dropped.isdisjoint(set(rows[i]) - {i}) else heard_weights(rows[i], i, sent)
                     for s, i in enumerate(live)]
            rounds.run_round(heard, self._blocks)
        rounds.finish()

    def _blocks(self, work: Callable, blocks: list) -> None:
        """``work(block)`` for every block, on :attr:`threads` threads."""
        if self.threads == 1 or len(blocks) < 2:
            for block in blocks:
                work(block)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix='trackers')
        # list() re-raises the first exception of a block here
        list(self._pool.map(work, blocks))

    def _each(self, robots: list, work: Callable[[int], None]) -> None:
        """``work(i)`` for every robot of ``robots``; on :attr:`threads` threads, one block of robots each."""
        blocks = [robots[b::self.threads] for b in range(self.threads)]
        self._blocks(lambda block: [work(i) for i in block], [b for b in blocks if b])

    def close(self) -> None:
        """Stop the threads of :attr:`threads` (:meth:`run` does at its end; a later step starts them again)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def run(self, steps: int, keep_steps: bool = False, burn_in: Optional[int] = None,
            progress: Optional[Callable[[int, int], None]] = None) -> RunResult:
        """Run ``steps`` steps and return the summary (see :func:`build_summary`)."""
        if steps < 1:
            raise ValueError(f'steps: must be >= 1, got {steps!r}')
        t0 = time.perf_counter()
        evaluations, kept = [], []
        try:
            for k in range(steps):
                rec = self.step()
                evaluations.append(rec.evaluation)
                if keep_steps:
                    kept.append(rec)
                if progress is not None:
                    progress(k + 1, steps)
        finally:
            self.close()
        wall = time.perf_counter() - t0
        sc = self.scenario
        summary = build_summary(sc, sc.to_dict(), self.n, steps, self.seed, self.fusion, self.strategy,
                                sc.reconfig.edge_budget, self.rounds, evaluations, self.degradations,
                                self.reconfigurations, wall, burn_in, runner='headless',
                                final_configuration=self.configuration if self._pending is None else self._pending,
                                dropped_packets=self.dropped_packets, losses=self.log.losses)
        return RunResult(summary, kept)
