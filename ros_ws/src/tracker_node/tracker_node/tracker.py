"""The per-robot tracker core: local GM-PHD, T-GC selection, fusion rounds, cardinality consensus.

Both the ROS node and the headless engine drive exactly this class, so it is deterministic:
neighbour packets are processed in ascending sender order whatever the dict order, nothing is
random and nothing depends on time.

One consensus round (:meth:`Tracker.fuse`), after Li et al. (2018) partial consensus:

1. drop neighbours whose packet is missing and renormalise the remaining weights of the row of A;
2. fuse the own T-GCs with the neighbours' T-GCs (the rule of
   :data:`tracker_node.fusion_rules.RULES`, e.g. :class:`~tracker_node.gmf.GMFRule` or
   :class:`~tracker_node.amf.AMFRule`, own first, then ascending sender); a neighbour T-GC no own
   T-GC matches is added as new, not matched against the rest of the own PHD: under GMF such a
   match with a low-weight own fragment takes most of the target's mass away (the geometric
   mean of the weights), while the duplicates it would prevent are bounded by the cardinality
   consensus, the rescaling and the merge (``docs/DECISIONS.md``); a round in which no
   neighbour sent a T-GC skips steps 2 and 4 but the rescaling: there is nothing to fuse;
3. cardinality consensus ``c_i <- sum_j A_ij c_j`` (``eqn: consnss crdinlty updte``);
4. the PHD becomes its non-T-GC components plus the fused T-GCs, reduced (prune, merge with
   ``FilterParams.fusion_merge_threshold``, cap: the paper merges "during fusion" too), then
   rescaled so its total weight is ``c_i``. Only the detected part is pruned and merged: fusion
   never changes the undetected part, which the local update has reduced already (re-merging it
   every round would cost a third of the round's time);
5. the T-GCs are re-selected by the rank rule.

A relaying rule (:attr:`tracker_node.fusion_rules.FusionRuleSpec.relay`, ``gmf_flood``) floods
instead: the PHD stays as the local update left it through the rounds; each round's packet
carries, besides the own T-GCs, the other robots' local sets (T-GCs and cardinality) learned in
the round before, so after ``L`` rounds a robot holds the local set of every robot within ``L``
hops. The last round fuses them all at once, as step 2 to 5 above with every set weighted
``1 / (number of sets)``: the one-shot fusion a complete graph's uniform weights would give
among those robots. This is distributed set-theoretic information flooding (Li, Corchado and
Prieto 2017, "collecting consensus": every set is used once, none is averaged in twice) of the
local T-GCs, followed by GCI. A packet relays only the sets new in the round before: a set
crosses each link once per direction.

With scans (:attr:`~tracker_node.fusion_rules.FusionRuleSpec.scans`, ``scan_flood``) the local
update only predicts, and the sets flooded are the predicted T-GCs, each with its robot's scan
and, as its cardinality, the mass of its prediction corrected by that scan alone (what a local
filter reports). The last round fuses the predictions as above (they share most of their past,
which GCI allows for) and scales the result to the own prediction's mass, then corrects it with
every scan heard, in robot order, as :class:`~tracker_node.centralised.CentralisedFilter` does
(the scans are independent given the targets, so each is used in full), and rescales the PHD to
the mean of the heard cardinalities: the iterated corrector's own mass falls with every
overlapping FOV that misses a target, the local masses do not (the cardinality consensus of a
team of local filters).

T-GCs come from the detected part of the PHD only. The tracker keeps, per component, whether it
belongs to ``v_D`` (descends from a measurement update, or from a fused T-GC) or to ``v_U``
(births that no measurement has touched yet; :func:`~tracker_node.gmphd.update_partitioned`).
With limited FOVs ``v_U`` is large and legitimate -- up to ``w_b / (1 - p_S)`` expected unseen
targets per corner, travelling along the diagonals -- but it is not target-likely: Li et al.
(2018) take the T-GCs among the components with the largest weights as the ones that stand for
targets, and the rank rule over the whole PHD picks mostly these diffuse never-seen components
(position covariance trace 100-400 m^2) and leaves in-FOV targets out. So the rank rule runs on
``v_D``: ``N = round(sum of the v_D weights)`` heaviest ``v_D`` components, and the base station
gets T-GC covariances of tracked targets (``docs/DECISIONS.md``). The cardinality consensus still
runs on the whole PHD (``v_U`` included), as the paper's.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Dict, List, Mapping, Optional, Tuple

import numpy as np

from mtt_msgs_py.types import Estimate, GaussianMixture, Measurements, RelayedSet, SensorQuality, TGCPacket
from tracker_node import fusion_rules
from tracker_node.association import FusionRule
from tracker_node.consensus import check_cardinality, heard_weights, local_consensus, rescale
from tracker_node.gmphd import (GMPHDFilter, predict_partitioned, reduce_parts, update_partitioned,
                               update_reduce_partitioned)
from tracker_node.params import FilterParams
from tracker_node.tgc import select_tgc_indices


_KERNELS = None


def _kernels():
    """:mod:`tracker_node.kernels`, imported on first use: only a tracker that runs compiled kernels loads numba."""
    global _KERNELS
    if _KERNELS is None:
        from tracker_node import kernels
        _KERNELS = kernels
    return _KERNELS


class Tracker:
    """GM-PHD tracker of one robot, with GMF or AMF fusion of T-GCs and cardinality consensus.

    Parameters
    ----------
    robot : int
        This robot's index (``>= 0``).
    params : FilterParams
        Filter, reduction and fusion settings.
    fusion : str
        Fusion rule for the T-GCs, a name of :data:`tracker_node.fusion_rules.RULES`
        (``'gmf'``, ``'amf'``).

    Raises
    ------
    ValueError
        On a negative robot index, a wrong ``params`` type or an unknown fusion rule.
    """

    def __init__(self, robot: int, params: FilterParams, fusion: str = 'gmf') -> None:
        if isinstance(robot, bool) or not isinstance(robot, (int, np.integer)) or robot < 0:
            raise ValueError(f'robot: must be a non-negative integer, got {robot!r}')
        if not isinstance(params, FilterParams):
            raise ValueError(f'params: expected FilterParams, got {type(params).__name__}')
        spec = fusion_rules.rule(fusion)
        self.robot = int(robot)
        self.params = params
        self.fusion = fusion
        self._filter = GMPHDFilter(params)
        #: the reduction after a fusion round merges with its own threshold
        self._round_params = dataclasses.replace(params, merge_threshold=params.fusion_merge_threshold)
        self._rule = spec.rule
        # the whole-round kernel stands for the rule's fuse, unless a subclass overrides fuse
        overridden = type(spec.rule).fuse is not FusionRule.fuse
        self._round_kernel: Optional[str] = None if overridden else spec.rule.compiled_kernel
        self._phd = GaussianMixture.empty()
        self._detected = np.zeros(0, dtype=bool)
        self._tgc_idx = np.zeros(0, dtype=np.intp)
        self._cardinality = 0.0
        self._trace_r: Optional[float] = None
        self._relay = spec.relay
        self._scans = spec.scans
        #: relaying rules: origin -> (cardinality, T-GCs, scan or None) of the sets known this step
        self._known: Dict[int, Tuple[float, GaussianMixture, Optional[Measurements]]] = {}
        #: relaying rules: the origins learned in the last round (the next packet relays them)
        self._fresh: List[int] = []
        #: relaying rules: the step's fusion of the known sets is still to come
        self._unfused = False
        #: rules with scans: the mass of the own prediction
        self._prior_mass = 0.0

    # -- local filter -------------------------------------------------------------------------
    def local_update(self, meas: Measurements) -> None:
        """Predict (with birth), update with ``meas``, prune/merge/cap, select the T-GCs.

        The cardinality becomes the total weight of the updated PHD; ``trace(meas.R)`` is kept
        for :meth:`quality`. A rule relaying scans only predicts (it corrects in its last
        round); its cardinality is the mass ``meas`` alone gives the prediction.
        """
        if not isinstance(meas, Measurements):
            raise ValueError(f'meas: expected Measurements, got {type(meas).__name__}')
        if meas.robot != self.robot:
            raise ValueError(f'meas.robot: expected {self.robot}, got {meas.robot!r}')
        f = self._filter
        phd, det = predict_partitioned(self._phd, self._detected, f.F, f.Q, self.params.p_survival, f.birth)
        if self._scans:
            self._prior_mass = phd.total_weight
            self._cardinality = update_partitioned(phd, det, meas, self.params.p_detect, self.params.clutter_rate,
                                                   self.params.kernel)[0].total_weight
        else:
            phd, det = update_reduce_partitioned(phd, det, meas, self.params)
            self._cardinality = phd.total_weight
        self._phd, self._detected = phd, det
        self._select()
        self._trace_r = float(np.trace(meas.R))
        if self._relay:
            self._known = {self.robot: (self._cardinality, self.tgcs, meas if self._scans else None)}
            self._fresh = []
            self._unfused = True

    # -- communication ------------------------------------------------------------------------
    @property
    def tgcs(self) -> GaussianMixture:
        """The current T-GCs (heaviest first), a copy."""
        return self._phd.take(self._tgc_idx)

    @property
    def cardinality(self) -> float:
        """Current cardinality estimate (the consensus variable)."""
        return self._cardinality

    def packet(self, step: int, round: int, epoch: int) -> TGCPacket:
        """The message for consensus round ``round`` of step ``step``: T-GCs + cardinality.

        Under a relaying rule it also carries the sets learned in the round before.
        """
        relayed = tuple(RelayedSet(o, *self._known[o]) for o in self._fresh) if self._relay else ()
        scan = self._known[self.robot][2] if self._scans else None
        return TGCPacket(sender=self.robot, step=int(step), round=int(round), epoch=int(epoch),
                         cardinality=float(self._cardinality), tgcs=self.tgcs, relayed=relayed, scan=scan)

    def fuse(self, weights: Mapping[int, float], packets: Mapping[int, TGCPacket], last: bool = True) -> None:
        """One consensus round with the neighbours' packets (see the module docstring).

        Parameters
        ----------
        weights : mapping int -> float
            This robot's row of A restricted to itself and its neighbours (own id included).
        packets : mapping int -> TGCPacket
            The neighbours' packets of this round (own not included). A neighbour of
            ``weights`` without a packet (timeout) is dropped and the remaining weights are
            renormalised.
        last : bool
            Whether this is the step's last round; a relaying rule fuses only then (the other
            rules fuse every round and ignore it).

        Raises
        ------
        ValueError
            If the own id is missing from ``weights``, a weight is negative, a packet comes from
            a robot that is not in ``weights`` (or from this robot), or a packet's sender differs
            from its key.
        """
        keys = {int(k) for k in weights}
        if self.robot not in keys:
            raise ValueError(f'weights: must contain own robot id {self.robot}, got keys {sorted(keys)}')
        for k, p in packets.items():
            k = int(k)
            if k == self.robot or k not in keys:
                raise ValueError(f'packets: unexpected sender {k} (neighbours {sorted(keys - {self.robot})})')
            if int(p.sender) != k:
                raise ValueError(f'packets[{k}].sender: expected {k}, got {p.sender!r}')
        pk = {int(k): p for k, p in packets.items()}
        w = heard_weights(weights, self.robot, pk)
        if self._relay:
            self._learn(pk)
            if last:
                self.finish_rounds()
            return
        values = {k: (self._cardinality if k == self.robot else float(pk[k].cardinality)) for k in w}
        self._fuse_sets(w[self.robot], [(w[k], pk[k].tgcs) for k in sorted(w) if k != self.robot],
                        local_consensus(w, values))

    @property
    def heard(self) -> List[int]:
        """Relaying rules: the robots whose local sets this step this tracker holds (own included), ascending."""
        return sorted(self._known)

    def _learn(self, packets: Mapping[int, TGCPacket]) -> None:
        """Relaying rules: keep the local sets the packets bring that are new (ascending sender)."""
        fresh = set()
        for k in sorted(packets):
            p = packets[k]
            for origin, card, tgcs, scan in [(int(p.sender), p.cardinality, p.tgcs, p.scan),
                                             *((int(r.origin), r.cardinality, r.tgcs, r.scan) for r in p.relayed)]:
                if origin in self._known:
                    continue
                if self._scans and scan is None:
                    raise ValueError(f'packets[{k}]: the set of robot {origin} carries no scan')
                self._known[origin] = (float(card), tgcs, scan if self._scans else None)
                fresh.add(origin)
        self._fresh = sorted(fresh)

    def finish_rounds(self) -> None:
        """Relaying rules: fuse the local sets known so far, if this step has not fused them yet.

        The last round of :meth:`fuse` calls it; a node whose rounds were cut short (a real-time
        overrun) calls it before publishing its estimate. Every set weighs ``1 / (number of
        sets)``, in the cardinality consensus too; a rule with scans then corrects with them
        (:meth:`_correct`). Other rules: nothing to do.
        """
        if not (self._relay and self._unfused):
            return
        self._unfused = False
        origins = sorted(self._known)
        share = 1.0 / len(origins)
        card = local_consensus({o: share for o in origins}, {o: self._known[o][0] for o in origins})
        self._fuse_sets(share, [(share, self._known[o][1]) for o in origins if o != self.robot],
                        self._prior_mass if self._scans else card)
        if self._scans:
            self._correct([self._known[o][2] for o in origins], card)

    def _correct(self, scans: list, card: float) -> None:
        r"""The iterated corrector with ``scans`` (robot order), rescaled to the mass ``card``.

        .. math::
            v^{(0)} = v_{fused}, \qquad v^{(j+1)} = \mathrm{reduce}\big(\Psi_j v^{(j)}\big), \qquad
            v \leftarrow v^{(s)} \, \frac{c}{\lVert v^{(s)} \rVert}, \qquad
            c = \frac{1}{s} \sum_j \lVert \Psi_j v_{j, k|k-1} \rVert

        with :math:`\Psi_j` the GM-PHD update with scan ``j`` (``eqn: GM-PHD innovation``),
        :math:`v_{j, k|k-1}` robot ``j``'s own prediction and :math:`\lVert v \rVert` a PHD's mass.
        """
        p = self.params
        phd, det = self._phd, self._detected
        for meas in scans:
            phd, det = update_reduce_partitioned(phd, det, meas, p)
        self._phd, self._detected = rescale(phd, card), det
        self._cardinality = card
        self._select()

    def _fuse_sets(self, own_weight: float, neighbours: list, card: float) -> None:
        """Steps 2, 4 and 5 of :meth:`fuse`: the own T-GCs with ``neighbours`` ((weight, T-GCs) pairs)."""
        if all(len(g) == 0 for _, g in neighbours):
            # no neighbour T-GC: the round is the cardinality consensus and the rescaling alone
            # (the PHD was reduced when it was last changed; there is nothing to merge into it)
            if self.params.kernel == 'compiled':
                k = _kernels()
                w, self._tgc_idx = k.rescale_select(k.as_f64(self._phd.weights),
                                                    np.ascontiguousarray(self._detected, dtype=bool),
                                                    check_cardinality(card))
                self._phd = GaussianMixture.unchecked(w, self._phd.means, self._phd.covs)
            else:
                self._phd = rescale(self._phd, card)
                self._select()
            self._cardinality = float(card)
            return
        if self.params.kernel == 'compiled' and self._round_kernel is not None:
            code = _kernels().ROUND_RULES.get(self._round_kernel)
            if code is not None:
                self._round_compiled(code, own_weight, neighbours, card)
                return
        # neighbour T-GCs are matched with own T-GCs only (see the module docstring)
        fused = self._rule.fuse(self.tgcs, own_weight, neighbours, self.params.fusion_gate, self.params.kernel)
        if self.params.kernel == 'compiled':
            self._reduce_compiled(fused, card)
            return
        rest = np.ones(len(self._phd), dtype=bool)
        rest[self._tgc_idx] = False
        others = self._phd.take(rest & self._detected)
        undetected = self._phd.take(~self._detected)
        phd, det = reduce_parts(GaussianMixture.concatenate([others, fused]), undetected, self._round_params,
                                reduce_undetected=False)
        self._phd, self._detected = rescale(phd, card), det
        self._cardinality = float(card)
        self._select()

    def _round_compiled(self, code: int, own_weight: float, neighbours: list, card: float) -> None:
        """Steps 2, 4 and 5 of :meth:`fuse` in one call of :func:`tracker_node.kernels.fusion_round`."""
        check_cardinality(card)
        k, p, phd = _kernels(), self.params, self._phd
        offsets = np.fromiter(itertools.accumulate([len(g) for _, g in neighbours], initial=0), dtype=np.intp,
                              count=len(neighbours) + 1)
        w, mu, P, det, tgc = k.fusion_round(
            code, k.as_f64(phd.weights), k.as_f64(phd.means), k.as_f64(phd.covs),
            np.ascontiguousarray(self._detected, dtype=bool), np.ascontiguousarray(self._tgc_idx, dtype=np.intp),
            k.as_f64(np.concatenate([g.weights for _, g in neighbours])),
            k.as_f64(np.concatenate([g.means for _, g in neighbours])),
            k.as_f64(np.concatenate([g.covs for _, g in neighbours])),
            offsets, np.array([float(w_j) for w_j, _ in neighbours]), float(own_weight),
            float(p.fusion_gate), float(p.prune_threshold), float(p.fusion_merge_threshold), int(p.max_components),
            float(card))
        self._phd, self._detected, self._tgc_idx = GaussianMixture.unchecked(w, mu, P), det, tgc
        self._cardinality = float(card)

    def _reduce_compiled(self, fused: GaussianMixture, card: float) -> None:
        """Step 4 and 5 of :meth:`fuse` in one call of :func:`tracker_node.kernels.fusion_reduce`."""
        check_cardinality(card)
        k, p, f = _kernels(), self.params, fused
        phd = self._phd
        w, mu, P, det, tgc = k.fusion_reduce(
            k.as_f64(phd.weights), k.as_f64(phd.means), k.as_f64(phd.covs),
            np.ascontiguousarray(self._detected, dtype=bool), np.ascontiguousarray(self._tgc_idx, dtype=np.intp),
            k.as_f64(f.weights), k.as_f64(f.means), k.as_f64(f.covs),
            float(p.prune_threshold), float(p.fusion_merge_threshold), int(p.max_components), float(card))
        self._phd, self._detected, self._tgc_idx = GaussianMixture.unchecked(w, mu, P), det, tgc
        self._cardinality = float(card)

    # -- whole-team rounds (tracker_node.team_rounds) -------------------------------------------
    @property
    def round_kernel(self) -> Optional[int]:
        """Code of the compiled round kernel this tracker's :meth:`fuse` amounts to, or None.

        Set when the kernel is compiled, the rule fuses every round (not a relaying rule) with a
        kernel of :data:`tracker_node.kernels.ROUND_RULES`, and nothing replaces :meth:`fuse`
        (a subclass, an instance attribute, a patched class attribute: a probe that wraps it
        must see every call): then
        :class:`~tracker_node.team_rounds.TeamRounds` may run this tracker's rounds.
        """
        if (self.params.kernel != 'compiled' or self._relay or self._round_kernel is None
                or 'fuse' in vars(self) or type(self).fuse is not _PLAIN_FUSE):
            return None
        return _kernels().ROUND_RULES.get(self._round_kernel)

    def round_state(self) -> Tuple[GaussianMixture, np.ndarray, np.ndarray, float]:
        """What a consensus round reads and writes: the PHD, its detected flags, the T-GC indices
        and the cardinality (the tracker's own arrays, not copies: read them only)."""
        return self._phd, self._detected, self._tgc_idx, self._cardinality

    def set_round_state(self, phd: GaussianMixture, detected: np.ndarray, tgc_idx: np.ndarray,
                        cardinality: float) -> None:
        """Take the state :meth:`round_state` describes, as rounds run elsewhere left it.

        Raises
        ------
        ValueError
            If the flags or the T-GC indices do not fit the PHD, or the cardinality is not
            finite and >= 0.
        """
        detected = np.asarray(detected, dtype=bool)
        tgc_idx = np.asarray(tgc_idx, dtype=np.intp)
        if detected.shape != (len(phd),):
            raise ValueError(f'detected: expected shape ({len(phd)},), got {detected.shape}')
        if tgc_idx.ndim != 1 or (tgc_idx.size and not (0 <= tgc_idx.min() and tgc_idx.max() < len(phd))):
            raise ValueError(f'tgc_idx: expected indices into {len(phd)} components, got {tgc_idx!r}')
        self._cardinality = check_cardinality(cardinality)
        self._phd, self._detected, self._tgc_idx = phd, detected, tgc_idx

    def _select(self) -> None:
        """T-GCs: the rank rule on the detected part of the PHD (see the module docstring)."""
        self._tgc_idx = select_tgc_indices(self._phd, self._detected)

    # -- outputs ------------------------------------------------------------------------------
    def estimate(self, step: int, epoch: int) -> Estimate:
        """The current T-GCs (their means are the state estimates) and cardinality."""
        return Estimate(robot=self.robot, step=int(step), epoch=int(epoch),
                        cardinality=float(self._cardinality), tgcs=self.tgcs)

    def quality(self, step: int) -> SensorQuality:
        """Sensor-quality report: the trace of the last R seen by :meth:`local_update`.

        Raises
        ------
        ValueError
            If no measurements have been seen yet.
        """
        if self._trace_r is None:
            raise ValueError(f'quality: robot {self.robot} has not seen any measurements yet')
        return SensorQuality(robot=self.robot, step=int(step), trace_r=self._trace_r)

    @property
    def intensity(self) -> GaussianMixture:
        """The full PHD ``v_{k|k}`` (a copy)."""
        return GaussianMixture.unchecked(self._phd.weights.copy(), self._phd.means.copy(),
                                         self._phd.covs.copy())


#: :meth:`Tracker.fuse` as defined here (a probe may replace the class attribute).
_PLAIN_FUSE = Tracker.fuse

__all__ = ['Tracker']
