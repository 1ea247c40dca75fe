#!/usr/bin/env python3
"""Benchmark the tracker_node GM-PHD filter against Stone Soup's, and time consensus rounds.

Usage: ``bench_filter.py [--json PATH] [--seed S] [--steps T]``

Filter: one sensor whose FOV disc covers the whole box (Stone Soup's PHD updater takes a single
P_D), clutter rate 2, about 5 / 20 / 50 targets born at the four corners during the first steps
and moving along the diagonals. Both filters see the same measurement stream and use the same
birth (Stone Soup's birth component is pre-transformed so that its prediction equals ours),
p_S, p_D, clutter density, prune threshold, merge threshold (squared Mahalanobis, as both use)
and cap. Time per step covers predict + update + prune/merge/cap. OSPA (c = 5, p = 1) between the
true positions and the rank-rule estimates (the ``round(sum w)`` heaviest components, the rule the
tracker publishes), averaged over the steps after all targets are born.

Consensus: one round (every robot fuses its T-GCs with its neighbours' and runs the cardinality
consensus) for a line of n = 5, 10, 30 robots with Metropolis-Hastings weights.

Kernels: our filter runs with both ``FilterParams.kernel`` values on the same streams, in the
same process. The top-level keys are the default kernel's (``kernel``); ``by_kernel`` holds
both, and ``compiled_vs_numpy`` / ``consensus_compiled_vs_numpy`` the ratios of their times.

Timings are wall-clock on a shared machine: noisy.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import time

import numpy as np

from base_station.graphs import line_graph, metropolis_hastings
from mtt_msgs_py.types import GaussianMixture, Measurements
from sim_world.metrics import ospa
from tracker_node.gmphd import GMPHDFilter, process_noise_matrix, transition_matrix
from tracker_node.params import KERNELS, FilterParams
from tracker_node.tgc import select_tgcs
from tracker_node.tracker import Tracker

H = np.hstack([np.eye(2), np.zeros((2, 2))])
R = 0.5 * np.eye(2)
FOV = 75.0                       # covers [-50, 50]^2 from the origin
SPAWN_STEPS = 8


def make_stream(n_targets: int, steps: int, params: FilterParams, rng: np.random.Generator):
    """Truth positions and measurement arrays per step for one full-coverage sensor."""
    corners = np.asarray(params.birth_means, dtype=float)
    F = transition_matrix(params.dt)
    born = np.sort(rng.integers(0, SPAWN_STEPS, n_targets))
    states = np.zeros((0, 4))
    truth, scans = [], []
    for k in range(steps):
        states = states @ F.T
        new = int((born == k).sum())
        c = corners[rng.integers(0, len(corners), new)]
        s = c + np.c_[rng.normal(0, 5.0, (new, 2)), rng.normal(0, 0.2, (new, 2))]
        states = np.vstack([states, s])
        det = rng.random(len(states)) < params.p_detect
        z = states[det, :2] + rng.multivariate_normal(np.zeros(2), R, int(det.sum()))
        nc = rng.poisson(params.clutter_rate)
        r, th = FOV * np.sqrt(rng.random(nc)), 2 * np.pi * rng.random(nc)
        z = np.vstack([z, np.c_[r * np.cos(th), r * np.sin(th)]])
        truth.append(states[:, :2].copy())
        scans.append(z[rng.permutation(len(z))])
    return truth, scans


def run_ours(params: FilterParams, scans):
    filt = GMPHDFilter(params)
    filt.step(GaussianMixture.empty(), Measurements(0, 0, scans[0], H, R, np.array([0.0, 0.0, 50.0]), FOV))
    mix = GaussianMixture.empty()
    est, times = [], []
    for k, z in enumerate(scans):
        meas = Measurements(0, k, z, H, R, np.array([0.0, 0.0, 50.0]), FOV)
        t0 = time.perf_counter()
        mix = filt.step(mix, meas)
        times.append(time.perf_counter() - t0)
        est.append(select_tgcs(mix).means[:, :2])
    return est, times


def run_stonesoup(params: FilterParams, scans):
    from stonesoup.hypothesiser.distance import DistanceHypothesiser
    from stonesoup.hypothesiser.gaussianmixture import GaussianMixtureHypothesiser
    from stonesoup.measures import Mahalanobis
    from stonesoup.mixturereducer.gaussianmixture import GaussianMixtureReducer
    from stonesoup.models.measurement.linear import LinearGaussian
    from stonesoup.models.transition.linear import CombinedLinearGaussianTransitionModel, ConstantVelocity
    from stonesoup.predictor.kalman import KalmanPredictor
    from stonesoup.types.detection import Detection
    from stonesoup.types.state import TaggedWeightedGaussianState
    from stonesoup.updater.kalman import KalmanUpdater
    from stonesoup.updater.pointprocess import PHDUpdater

    # Stone Soup orders the state [x, vx, y, vy]; ours is [x, y, vx, vy]
    perm = np.array([0, 2, 1, 3])
    tm = CombinedLinearGaussianTransitionModel([ConstantVelocity(params.process_noise)] * 2)
    mm = LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=R)
    predictor = KalmanPredictor(tm)
    kupdater = KalmanUpdater(mm)
    hyp = GaussianMixtureHypothesiser(
        DistanceHypothesiser(predictor, kupdater, measure=Mahalanobis(), missed_distance=1e9,
                             include_all=True), order_by_detection=True)
    updater = PHDUpdater(kupdater, clutter_spatial_density=params.clutter_rate / (np.pi * FOV ** 2),
                         prob_detection=params.p_detect, prob_survival=params.p_survival)
    reducer = GaussianMixtureReducer(prune_threshold=params.prune_threshold, pruning=True,
                                     merge_threshold=params.merge_threshold, merging=True,
                                     max_number_components=int(params.max_components))
    F, Q = transition_matrix(params.dt), process_noise_matrix(params.dt, params.process_noise)
    Finv = np.linalg.inv(F)
    Pb = np.diag(np.asarray(params.birth_std, dtype=float) ** 2)
    t0 = datetime.datetime(2026, 1, 1)
    births = []
    for m in np.asarray(params.birth_means, dtype=float):
        # pre-image of our birth under Stone Soup's prediction: F m0 = m_b, F P0 F^T + Q = P_b
        m0, P0 = Finv @ m, Finv @ (Pb - Q) @ Finv.T
        births.append((m0[perm], P0[np.ix_(perm, perm)]))
    states, est, times = [], [], []
    for k, z in enumerate(scans):
        ts = t0 + datetime.timedelta(seconds=(k + 1) * params.dt)
        dets = {Detection(zz.reshape(2, 1), timestamp=ts, measurement_model=mm) for zz in z}
        t_start = time.perf_counter()
        comps = list(states) + [TaggedWeightedGaussianState(
            m.reshape(4, 1), P, weight=params.birth_weight, tag='birth',
            timestamp=ts - datetime.timedelta(seconds=params.dt)) for m, P in births]
        hypotheses = hyp.hypothesise(comps, dets, timestamp=ts, order_by_detection=True)
        updated = updater.update(hypotheses)
        states = reducer.reduce(list(updated))
        times.append(time.perf_counter() - t_start)
        w = np.array([float(s.weight) for s in states])
        n = int(np.floor(w.sum() + 0.5)) if len(w) else 0
        order = np.lexsort((np.arange(len(w)), -w))[:n]
        est.append(np.array([[float(states[i].state_vector[0, 0]), float(states[i].state_vector[2, 0])]
                             for i in order]).reshape(-1, 2))
    return est, times


def bench_consensus(n: int, params: FilterParams, rng: np.random.Generator, repeats: int = 5) -> float:
    """Median wall time [ms] of one consensus round (all n robots fuse) on a line of n robots."""
    A = metropolis_hastings(line_graph(n))
    xs = np.linspace(-40, 40, n)
    team = [Tracker(i, params, 'gmf') for i in range(n)]
    truth = np.c_[rng.uniform(-45, 45, 20), rng.uniform(-20, 20, 20)]
    for k in range(6):
        for i, t in enumerate(team):
            pos = np.array([xs[i], 0.0, 20.0])
            vis = np.linalg.norm(truth - pos[:2], axis=1) <= 20.0
            z = truth[vis] + rng.normal(0, 0.7, (int(vis.sum()), 2))
            t.local_update(Measurements(i, k, z, H, R, pos, 20.0))
    out = []
    for rep in range(repeats):
        pk = {i: t.packet(6, rep, 0) for i, t in enumerate(team)}
        t0 = time.perf_counter()
        for i, t in enumerate(team):
            row = {j: A[i, j] for j in range(max(0, i - 1), min(n, i + 2))}
            t.fuse(row, {j: pk[j] for j in row if j != i})
        out.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--json', default=None, help='write the results to this JSON file')
    ap.add_argument('--seed', type=int, default=7)
    ap.add_argument('--steps', type=int, default=20)
    args = ap.parse_args()
    params = FilterParams(clutter_rate=2.0)
    by_kernel = {kernel: {k: {} for k in ('gmphd_ms_per_step', 'speedup_vs_stonesoup', 'ospa', 'consensus_round_ms')}
                 for kernel in KERNELS}
    res = {k: {} for k in ('stonesoup_ms_per_step', 'stonesoup_ospa', 'compiled_vs_numpy',
                           'consensus_compiled_vs_numpy')}
    for n_t in (5, 20, 50):
        truth, scans = make_stream(n_t, args.steps, params, np.random.default_rng(args.seed + n_t))
        theirs, t_ss = run_stonesoup(params, scans)
        tail = range(SPAWN_STEPS, args.steps)
        key = str(n_t)
        res['stonesoup_ms_per_step'][key] = 1e3 * float(np.mean(t_ss))
        res['stonesoup_ospa'][key] = float(np.mean([ospa(truth[k], theirs[k], 5.0, 1.0) for k in tail]))
        for kernel in KERNELS:
            ours, t_ours = run_ours(dataclasses.replace(params, kernel=kernel), scans)
            row = by_kernel[kernel]
            row['gmphd_ms_per_step'][key] = 1e3 * float(np.mean(t_ours))
            row['speedup_vs_stonesoup'][key] = float(np.mean(t_ss) / np.mean(t_ours))
            row['ospa'][key] = float(np.mean([ospa(truth[k], ours[k], 5.0, 1.0) for k in tail]))
        res['compiled_vs_numpy'][key] = (by_kernel['numpy']['gmphd_ms_per_step'][key]
                                         / by_kernel['compiled']['gmphd_ms_per_step'][key])
    for n in (5, 10, 30):
        for kernel in KERNELS:
            by_kernel[kernel]['consensus_round_ms'][str(n)] = bench_consensus(
                n, dataclasses.replace(params, kernel=kernel), np.random.default_rng(args.seed + n))
        res['consensus_compiled_vs_numpy'][str(n)] = (by_kernel['numpy']['consensus_round_ms'][str(n)]
                                                      / by_kernel['compiled']['consensus_round_ms'][str(n)])
    res.update(by_kernel[params.kernel], kernel=params.kernel, by_kernel=by_kernel)
    print(f"{'targets':>8} {'kernel':>9} {'ours ms':>9} {'stonesoup ms':>13} {'speedup':>8} {'OSPA':>6} {'SS OSPA':>8}")
    for key in ('5', '20', '50'):
        for kernel in KERNELS:
            row = by_kernel[kernel]
            print(f"{key:>8} {kernel:>9} {row['gmphd_ms_per_step'][key]:9.2f} {res['stonesoup_ms_per_step'][key]:13.1f} "
                  f"{row['speedup_vs_stonesoup'][key]:8.0f} {row['ospa'][key]:6.3f} {res['stonesoup_ospa'][key]:8.3f}")
        print(f"{'':>8} compiled is {res['compiled_vs_numpy'][key]:.1f}x numpy")
    print(f"{'robots':>8} {'numpy ms':>9} {'compiled ms':>12} {'ratio':>6}")
    for key in ('5', '10', '30'):
        print(f"{key:>8} {by_kernel['numpy']['consensus_round_ms'][key]:9.2f} "
              f"{by_kernel['compiled']['consensus_round_ms'][key]:12.2f} {res['consensus_compiled_vs_numpy'][key]:6.2f}")
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(res, f, indent=2)


if __name__ == '__main__':
    main()
