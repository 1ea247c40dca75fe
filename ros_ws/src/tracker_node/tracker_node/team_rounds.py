"""The consensus rounds of a whole team, one compiled call per round and block of robots.

A team driven in one process (the headless engine) can run a round of all its trackers as
:func:`tracker_node.kernels.team_round` instead of one :meth:`Tracker.fuse
<tracker_node.tracker.Tracker.fuse>` call per robot: the same kernel body, on the same inputs in
the same order, so the result is the same to the bit, without the Python of building packets and
converting arrays around each call. The team's state stays stacked in padded arrays through the
step's rounds and goes back into the trackers at the end (:meth:`TeamRounds.finish`).

Only trackers whose :attr:`~tracker_node.tracker.Tracker.round_kernel` is set take part: the
compiled kernel, a rule that fuses every round, and :meth:`fuse` not replaced.
"""

from __future__ import annotations

from typing import Callable, List, Mapping, Optional, Sequence

import numpy as np

from mtt_msgs_py.types import GaussianMixture
from tracker_node.tracker import Tracker


#: ``run_blocks(work, blocks)``: call ``work(block)`` for every block (in any order, on threads or not).
BlockRunner = Callable[[Callable[[np.ndarray], None], List[np.ndarray]], None]


def _serial(work: Callable[[np.ndarray], None], blocks: List[np.ndarray]) -> None:
    for block in blocks:
        work(block)


class TeamRounds:
    """The trackers ``trackers`` (ascending robot id) through a step's consensus rounds.

    Parameters
    ----------
    trackers : sequence of Tracker
        The robots that take part, ascending ids, sharing one :class:`FilterParams` and rule.
    blocks : int
        Blocks of robots a round is split into (one kernel call each; :meth:`run_round` hands
        them to its runner, e.g. one thread per block).

    Raises
    ------
    ValueError
        If the trackers are not in ascending id order, differ in parameters or round kernel, or
        one has no round kernel (:meth:`supported` is False).
    """

    def __init__(self, trackers: Sequence[Tracker], blocks: int = 1) -> None:
        if not self.supported(trackers):
            raise ValueError('trackers: every tracker needs a round kernel, and all the same parameters and rule')
        ids = [t.robot for t in trackers]
        if ids != sorted(set(ids)):
            raise ValueError(f'trackers: expected ascending distinct robot ids, got {ids}')
        from tracker_node import kernels
        self._k = kernels
        self.trackers = list(trackers)
        self.slot = {r: s for s, r in enumerate(ids)}
        p = trackers[0].params
        self._code = trackers[0].round_kernel
        self._scalars = (float(p.fusion_gate), float(p.prune_threshold), float(p.fusion_merge_threshold),
                         int(p.max_components))
        n = len(trackers)
        self._blocks = [np.arange(b, n, max(1, blocks), dtype=np.intp) for b in range(min(max(1, blocks), n))]
        states = [t.round_state() for t in trackers]
        d = states[0][0].means.shape[1]
        counts = np.array([len(phd) for phd, *_ in states], dtype=np.intp)
        self._state = self._alloc(n, max(1, int(counts.max(initial=0))), d)
        W, MU, P, DET, CNT, TGC, TCNT, CARD = self._state
        for s, (phd, det, tgc, card) in enumerate(states):
            m = len(phd)
            if m:
                W[s, :m] = phd.weights
                MU[s, :m] = phd.means
                P[s, :m] = phd.covs
                DET[s, :m] = det
            CNT[s] = m
            TGC[s, :len(tgc)] = tgc
            TCNT[s] = len(tgc)
            CARD[s] = card
        self._spare: Optional[tuple] = None
        self._rows_key: Optional[tuple] = None
        self._rows: tuple = ()
        self._rows_ref: list = []

    @staticmethod
    def supported(trackers: Sequence[Tracker]) -> bool:
        """Whether these trackers can run their rounds here: each has a round kernel, all the same one
        and the same parameters."""
        if not trackers:
            return False
        first = trackers[0]
        return all(t.round_kernel is not None and t.round_kernel == first.round_kernel and t.params == first.params
                   for t in trackers)

    @staticmethod
    def _alloc(n: int, cap: int, d: int) -> tuple:
        return (np.zeros((n, cap)), np.zeros((n, cap, d)), np.zeros((n, cap, d, d)), np.zeros((n, cap), dtype=bool),
                np.zeros(n, dtype=np.intp), np.zeros((n, cap), dtype=np.intp), np.zeros(n, dtype=np.intp),
                np.zeros(n))

    def _row_arrays(self, rows: Sequence[Mapping[int, float]]) -> tuple:
        """``row_ptr``, ``row_idx``, ``row_w`` of :func:`~tracker_node.kernels.team_round` (cached while
        the rows are the same objects)."""
        key = tuple(id(r) for r in rows)
        if key != self._rows_key:
            ptr = np.zeros(len(rows) + 1, dtype=np.intp)
            idx: List[int] = []
            wts: List[float] = []
            for s, row in enumerate(rows):
                own = self.trackers[s].robot
                if own not in row:
                    raise ValueError(f'rows[{s}]: must hold its own robot {own}, got keys {sorted(row)}')
                for r in sorted(row):
                    if int(r) not in self.slot:
                        raise ValueError(f'rows[{s}]: robot {r} is not in the team {sorted(self.slot)}')
                    idx.append(self.slot[int(r)])
                    wts.append(float(row[r]))
                ptr[s + 1] = len(idx)
            self._rows = (ptr, np.array(idx, dtype=np.intp), np.array(wts, dtype=np.float64))
            self._rows_key = key
            self._rows_ref = list(rows)   # keeps the ids of ``key`` from being reused
        return self._rows

    def run_round(self, rows: Sequence[Mapping[int, float]], run_blocks: BlockRunner = _serial) -> None:
        """One consensus round of every tracker.

        Parameters
        ----------
        rows : sequence of mapping int -> float
            Per tracker (in order), its row of A over itself and the neighbours heard this
            round, renormalised: what :meth:`Tracker.fuse` computes from its weights and the
            packets present (:func:`tracker_node.consensus.normalise_weights`).
        run_blocks : callable
            Runs the blocks' kernel calls (default: one after the other).
        """
        if len(rows) != len(self.trackers):
            raise ValueError(f'rows: expected {len(self.trackers)} rows, got {len(rows)}')
        ptr, idx, wts = self._row_arrays(rows)
        W, MU, P, DET, CNT, TGC, TCNT, CARD = self._state
        gate, prune, merge, max_c = self._scalars
        # a round's output has at most the own components plus the neighbours' T-GCs, and the cap
        # (every row holds its own robot, so no row is empty)
        heard = np.add.reduceat(TCNT[idx], ptr[:-1])
        need = int(min(max_c, int((CNT + heard).max(initial=1))))
        spare = self._spare
        if spare is None or spare[0].shape[1] < need:
            spare = self._alloc(len(rows), max(need, W.shape[1]), MU.shape[2])
        oW, oMU, oP, oDET, oCNT, oTGC, oTCNT, oCARD = spare
        k = self._k

        def work(block: np.ndarray) -> None:
            k.team_round(self._code, block, W, MU, P, DET, CNT, TGC, TCNT, CARD, ptr, idx, wts, gate, prune, merge,
                         max_c, oW, oMU, oP, oDET, oCNT, oTGC, oTCNT, oCARD)

        run_blocks(work, self._blocks)
        self._spare, self._state = self._state, spare

    def finish(self) -> None:
        """Put each tracker's state after the rounds back into it (copies of the stacked rows)."""
        W, MU, P, DET, CNT, TGC, TCNT, CARD = self._state
        for s, t in enumerate(self.trackers):
            m, c = int(CNT[s]), int(TCNT[s])
            t.set_round_state(GaussianMixture.unchecked(W[s, :m].copy(), MU[s, :m].copy(), P[s, :m].copy()),
                              DET[s, :m].copy(), TGC[s, :c].copy(), float(CARD[s]))


__all__ = ['TeamRounds', 'BlockRunner']
