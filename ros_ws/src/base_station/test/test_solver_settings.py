"""The fixed-graph SDPs' Clarabel settings solve an instance on which Clarabel's default clique merge never returns."""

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
