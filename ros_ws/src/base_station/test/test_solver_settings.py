"""Clarabel's settings: an instance on which its default clique merge never returns is solved; overrides copy."""

import json
import subprocess
import sys
from pathlib import Path

DATA = Path(__file__).parent / 'data' / 'clarabel_clique_merge_hang.npz'

#: Solves the recorded SDP (RCAMC, a 30-robot line plus chords) with the given settings, in a child
#: process: a hang inside Clarabel holds the GIL, so only a process boundary can time it out.
_SOLVE = '''
import json, sys
import clarabel, numpy as np, scipy.sparse as sp
from base_station.clarabel_settings import solver_settings
d = np.load(sys.argv[1])
A = sp.csc_matrix((d['A_data'], d['A_indices'], d['A_indptr']), shape=tuple(d['A_shape']))
cones = [getattr(clarabel, t)(int(k)) for t, k in zip(d['cone_types'], d['cone_dims'])]
s = solver_settings()
s.time_limit = 20.0
if sys.argv[2] == 'dense':
    s.chordal_decomposition_enable = False
r = clarabel.DefaultSolver(sp.csc_matrix((A.shape[1], A.shape[1])), d['q'], A, d['b'], cones, s).solve()
print(json.dumps({'status': str(r.status), 'obj': r.obj_val}))
'''


def _solve(mode: str) -> dict:
    res = subprocess.run([sys.executable, '-c', _SOLVE, str(DATA), mode], capture_output=True, text=True, timeout=90)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_the_recorded_instance_is_solved_and_equals_the_dense_solve():
    got, dense = _solve('decomposed'), _solve('dense')     # a hang fails here, at the timeout
    assert got['status'] == dense['status'] == 'Solved'
    assert abs(got['obj'] - dense['obj']) <= 1e-6 * max(1.0, abs(dense['obj']))


def test_overrides_copy_every_setting_and_leave_the_original_alone():
    import pytest

    from base_station.clarabel_settings import (CHORDAL_MERGE_METHOD, SETTING_NAMES, cvxpy_options, solver_settings,
                                                with_overrides)
    base = solver_settings()
    base.max_iter = 6                                  # a caller's change is kept by the copy
    copy = with_overrides(base, {'equilibrate_enable': False})
    assert copy.equilibrate_enable is False and base.equilibrate_enable is True
    assert all(getattr(copy, a) == getattr(base, a) for a in SETTING_NAMES if a != 'equilibrate_enable')
    assert copy.max_iter == 6 and copy.chordal_decomposition_merge_method == CHORDAL_MERGE_METHOD
    with pytest.raises(ValueError, match=r"overrides: unknown Clarabel settings \['max_iters'\]"):
        with_overrides(base, {'max_iters': 6})
    assert cvxpy_options() == {'chordal_decomposition_merge_method': CHORDAL_MERGE_METHOD}
    assert cvxpy_options(time_limit_s=0.0, tol=1e-9) == {'chordal_decomposition_merge_method': CHORDAL_MERGE_METHOD,
                                                         'time_limit': 1e-3, 'tol_gap_abs': 1e-9,
                                                         'tol_gap_rel': 1e-9, 'tol_feas': 1e-9}
