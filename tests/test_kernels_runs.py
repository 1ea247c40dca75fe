"""The compiled kernels on the paper preset's own inputs, and whole runs with either kernel.

* Recorded: a short paper-preset run (n = 5, numpy kernel) records every call of the local
  update, of the reductions (local and fusion rounds) and of the T-GC assignment; each is
  replayed with both kernels and must agree to 1e-9 (the assignment exactly).
* Whole runs: a merge or gate decision that flips on the last bit may make two runs drift
  apart, so the runs are compared statistically: the mean OSPA over 8 seeds must agree between
  the kernels within the spread of the seeds.

They need the world and the engine (sim_world, mtt_bringup), hence this folder rather than the
tracker package's tests (``ros_ws/src/tracker_node/test/test_kernels.py``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mtt_bringup.engine import HeadlessTeam
from mtt_bringup.scenario import load_scenario
from mtt_msgs_py.types import GaussianMixture
from tracker_node import association, gmphd, tracker
from tracker_node.assignment import min_cost_assignment

RTOL, ATOL = 1e-9, 1e-12


def _paper(kernel: str):
    sc = load_scenario(None, preset='paper')
    return dataclasses.replace(sc, degradation=dataclasses.replace(sc.degradation, mode='none', events=()),
                               filter=dataclasses.replace(sc.filter, kernel=kernel))


def _close(got: GaussianMixture, ref: GaussianMixture) -> None:
    assert len(got) == len(ref)
    for a, b in ((got.weights, ref.weights), (got.means, ref.means), (got.covs, ref.covs)):
        np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL)


@pytest.fixture(scope='module')
def recorded():
    """Inputs of every local update, reduction and assignment of a paper-preset run (n = 5)."""
    calls = {'update': [], 'reduce': [], 'assign': []}
    mp = pytest.MonkeyPatch()
    upd, red, parts, assign = (tracker.update_partitioned, tracker.reduce_partitioned, tracker.reduce_parts,
                               association.min_cost_assignment)

    def rec_update(mixture, detected, meas, p_detect, clutter_rate, kernel='numpy'):
        calls['update'].append((mixture, meas, p_detect, clutter_rate))
        return upd(mixture, detected, meas, p_detect, clutter_rate, kernel)

    def rec_partitioned(mixture, detected, params, reduce_undetected=True):
        d = np.asarray(detected, dtype=bool)
        calls['reduce'].append((mixture.take(d), mixture.take(~d), params, reduce_undetected))
        return red(mixture, detected, params, reduce_undetected)

    def rec_parts(d_part, u_part, params, reduce_undetected=True):
        calls['reduce'].append((d_part, u_part, params, reduce_undetected))
        return parts(d_part, u_part, params, reduce_undetected)

    def rec_assign(cost, kernel='numpy'):
        calls['assign'].append(np.array(cost, dtype=float))
        return assign(cost, kernel)

    mp.setattr(tracker, 'update_partitioned', rec_update)
    mp.setattr(tracker, 'reduce_partitioned', rec_partitioned)
    mp.setattr(tracker, 'reduce_parts', rec_parts)
    mp.setattr(association, 'min_cost_assignment', rec_assign)
    try:
        HeadlessTeam(_paper('numpy'), 5, 11, fusion='gmf', strategy='none').run(30)
    finally:
        mp.undo()
    return calls


def test_the_recording_covers_the_hot_path(recorded):
    assert len(recorded['update']) == 5 * 30
    # local reductions plus 3 fusion rounds per robot and step (some rounds have nothing to fuse)
    assert len(recorded['reduce']) > 5 * 30 * 2
    assert len(recorded['assign']) >= 20
    sizes = [len(m) for m, *_ in recorded['update']]
    assert max(sizes) >= 30 and max(len(meas.z) for _, meas, *_ in recorded['update']) >= 3


def test_recorded_local_updates_replay_equal(recorded):
    for mixture, meas, p_detect, clutter in recorded['update']:
        _close(gmphd.update(mixture, meas, p_detect, clutter, 'compiled'),
               gmphd.update(mixture, meas, p_detect, clutter, 'numpy'))


def test_recorded_reductions_replay_equal(recorded):
    merged = 0
    for d_part, u_part, params, reduce_undetected in recorded['reduce']:
        ref, ref_flags = gmphd.reduce_parts(d_part, u_part, dataclasses.replace(params, kernel='numpy'),
                                            reduce_undetected)
        got, got_flags = gmphd.reduce_parts(d_part, u_part, dataclasses.replace(params, kernel='compiled'),
                                            reduce_undetected)
        _close(got, ref)
        np.testing.assert_array_equal(got_flags, ref_flags)
        merged += len(ref) < len(d_part) + len(u_part)
    assert merged >= 50


def test_recorded_assignments_replay_equal(recorded):
    for cost in recorded['assign']:
        ref, got = min_cost_assignment(cost), min_cost_assignment(cost, kernel='compiled')
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])


def test_mean_ospa_over_seeds_agrees_between_kernels():
    seeds = range(8)
    ospa = {k: np.array([HeadlessTeam(_paper(k), 3, s, fusion='gmf', strategy='none').run(30)
                         .summary['mean_ospa_after_burn_in'] for s in seeds]) for k in ('numpy', 'compiled')}
    spread = float(np.std(ospa['numpy'], ddof=1))
    assert spread > 0.0
    assert abs(ospa['compiled'].mean() - ospa['numpy'].mean()) <= spread
