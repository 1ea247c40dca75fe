r"""Compiled kernels (numba) of the formation's annealing: move energies and the move loop.

:func:`move_energies` computes what :func:`base_station.formation_search.move_energies`
computes, and :func:`anneal_moves` makes the moves of :func:`base_station.formation_search.anneal`
from the same pre-drawn random numbers, as plain loops: the numpy versions spend most of a move
in numpy's per-call overhead on (K, n) arrays of a few hundred entries. ``FormationParams.kernel``
selects between the two; the tests hold the compiled layouts to the numpy ones within 1e-9.

The energy of robot ``i`` at candidate position ``x`` (``eqn: obj-coverage`` corrected, plus
``w`` times the squared violations of ``eqn: con-collision`` .. ``eqn: teamdist2target``, plus
the warm start's pull):

.. math::
    U_i(x) = \sum_{j \in M} \max(0, 2 d_{sen} - d_j)^2
      + w \Big( \sum_{j \in M} \max(0, d_s - d_j)^2 + \sum_{j \in M \cap N_i} \max(0, d_j - d_{mc})^2
      + \|(B_{min} - x)_+\|^2 + \|(x - B_{max})_+\|^2
      + \max(0, \|c + (x - x_i)_{xy} / n - X_{target}\| - E)^2 \Big)
      + \mu \|x - a_i\|^2,

with ``d_j = ||x - X_j||``, ``M`` the robots counted and ``c`` the current ground centroid.

Conventions (those of :mod:`tracker_node.kernels`):

* No ``fastmath``: the same IEEE operations as the reference, so the candidates and positions
  are bit-identical; only the energies' sums (BLAS order in numpy) may differ in the last bits,
  which changes a heat-bath choice only if a draw falls within that rounding of a boundary.
* Every kernel has one explicit signature (C-contiguous float64 / bool / int64 arrays), compiled
  when this module is imported, or loaded from the on-disk cache (``cache=True``, built by
  ``make setup``), then frozen.
* numba's first use of its CPU target imports ``scipy.linalg`` for BLAS, which these kernels
  do not use: the import is hidden unless the process has loaded it already.
"""

from __future__ import annotations

import contextlib
import sys
from typing import Callable, Iterator, List, Tuple

import numpy as np


@contextlib.contextmanager
def _scipy_linalg_hidden() -> Iterator[None]:
    """Make ``import scipy.linalg`` (or ``import scipy`` when scipy is not loaded) fail inside the
    block, unless that module is loaded already; the ``None`` entry is removed afterwards."""
    name = 'scipy.linalg' if 'scipy' in sys.modules else 'scipy'
    if name in sys.modules:
        yield
        return
    sys.modules[name] = None
    try:
        yield
    finally:
        if sys.modules.get(name, 0) is None:
            del sys.modules[name]


with _scipy_linalg_hidden():
    import numba
# numba's typeof of an ndarray reads numpy.ma, which numpy imports on first use (about 0.1 s):
# imported with the kernels, so that it is not paid inside a node's first step
import numpy.ma  # noqa: E402,F401

_OPTIONS = dict(cache=True, nogil=True, error_model='numpy')
_jit = numba.njit(**_OPTIONS)
_SIGNATURES: List[Tuple[object, str]] = []


def _kernel(signature: str) -> Callable:
    """Declare a public kernel with its signature (compiled by :func:`_compile_all`)."""
    def wrap(func: Callable) -> object:
        dispatcher = numba.njit(**_OPTIONS)(func)
        _SIGNATURES.append((dispatcher, signature))
        return dispatcher
    return wrap


_F1 = 'float64[::1]'
_F2 = 'float64[:, ::1]'
_F3 = 'float64[:, :, ::1]'
_B1 = 'boolean[::1]'
_B2 = 'boolean[:, ::1]'
_I1 = 'int64[::1]'


@_jit
def _energy(c0, c1, c2, X, mask, edge, lo, hi, two_sen, d_safe, d_comm, weight, use_centroid, centroid,
            x_old, target, team_distance, use_anchor, anchor, anchor_weight):
    """``U_i`` at the candidate ``(c0, c1, c2)`` (module docstring), in the reference's order of terms."""
    n = X.shape[0]
    cov = 0.0
    near = 0.0
    far = 0.0
    for j in range(n):
        if not mask[j]:
            continue
        e0 = c0 - X[j, 0]
        e1 = c1 - X[j, 1]
        e2 = c2 - X[j, 2]
        d = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        over = two_sen - d
        if over > 0.0:
            cov += over * over
        close = d_safe - d
        if close > 0.0:
            near += close * close
        if edge[j]:
            stretch = d - d_comm
            if stretch > 0.0:
                far += stretch * stretch
    viol = near + far
    below = 0.0
    above = 0.0
    for a in range(3):
        c = c0 if a == 0 else (c1 if a == 1 else c2)
        b = lo[a] - c
        if b > 0.0:
            below += b * b
        b = c - hi[a]
        if b > 0.0:
            above += b * b
    viol += below + above
    if use_centroid:
        g0 = centroid[0] + (c0 - x_old[0]) / n - target[0]
        g1 = centroid[1] + (c1 - x_old[1]) / n - target[1]
        out = np.sqrt(g0 * g0 + g1 * g1) - team_distance
        if out > 0.0:
            viol += out * out
    energy = cov + weight * viol
    if use_anchor:
        a0 = c0 - anchor[0]
        a1 = c1 - anchor[1]
        a2 = c2 - anchor[2]
        energy += anchor_weight * (a0 * a0 + a1 * a1 + a2 * a2)
    return energy


@_kernel(f'{_F1}({_F2}, {_F2}, {_B1}, {_B1}, {_F1}, {_F1}, float64, float64, float64, float64, boolean, '
         f'{_F1}, {_F1}, {_F1}, float64, boolean, {_F1}, float64)')
def move_energies(cand, X, mask, edge, lo, hi, two_sen, d_safe, d_comm, weight, use_centroid, centroid, x_old,
                  target, team_distance, use_anchor, anchor, anchor_weight):
    """``U_i`` (module docstring) of each candidate position ``cand`` (K, 3) against the robots
    ``X`` (n, 3) selected by ``mask`` (n,), with ``edge`` (n,) the counted neighbours of ``i``;
    the centroid term with ``use_centroid`` (ground ``centroid`` (2,), ``x_old`` (3,) the position
    of ``i``), the pull to ``anchor`` (3,) with ``use_anchor``. Returns (K,)."""
    K = cand.shape[0]
    out = np.empty(K)
    for k in range(K):
        out[k] = _energy(cand[k, 0], cand[k, 1], cand[k, 2], X, mask, edge, lo, hi, two_sen, d_safe, d_comm,
                         weight, use_centroid, centroid, x_old, target, team_distance, use_anchor, anchor,
                         anchor_weight)
    return out


@_kernel(f'void({_F2}, {_B2}, {_I1}, {_I1}, {_F1}, {_F1}, float64, float64, float64, float64, {_F1}, float64, '
         f'{_I1}, {_F1}, {_F1}, {_F3}, {_F2}, {_F1}, {_F1}, boolean, {_F2}, float64)')
def anneal_moves(X, adj, nb_ptr, nb_idx, lo, hi, two_sen, d_safe, d_comm, weight, target, team_distance, robots,
                 temps, steps, noise, jump_dir, pick_nb, pick, use_anchor, anchor, anchor_weight):
    """The moves of :func:`base_station.formation_search.anneal`, applied to ``X`` (n, 3) in place.

    Move ``s`` takes robot ``robots[s]``, candidates ``x`` (kept), ``x + steps[s] noise[s]``
    and, if it has neighbours (CSR ``nb_ptr``, ``nb_idx``), ``X_j + d_mc jump_dir[s]`` in the
    last slot with ``j`` its neighbour at ``floor(pick_nb[s] deg)``; it moves to candidate ``c``,
    the first whose cumulative heat-bath weight ``exp(-(U_c - min U) / temps[s])`` reaches
    ``pick[s]`` times their sum. ``anchor`` (n, 3) pulls with ``anchor_weight`` if ``use_anchor``.
    """
    n = X.shape[0]
    moves = robots.shape[0]
    k = noise.shape[1]
    cand = np.empty((k + 1, 3))
    e = np.empty(k + 1)
    mask = np.ones(n, dtype=np.bool_)
    edge = np.empty(n, dtype=np.bool_)
    x_old = np.empty(3)
    centroid = np.zeros(2)
    for r in range(n):
        centroid[0] += X[r, 0]
        centroid[1] += X[r, 1]
    centroid[0] /= n
    centroid[1] /= n
    for s in range(moves):
        i = robots[s]
        for a in range(3):
            x_old[a] = X[i, a]
            cand[0, a] = x_old[a]
        for m in range(k):
            for a in range(3):
                cand[m + 1, a] = x_old[a] + steps[s] * noise[s, m, a]
        deg = nb_ptr[i + 1] - nb_ptr[i]
        if deg > 0:
            j = nb_idx[nb_ptr[i] + int(pick_nb[s] * deg)]
            for a in range(3):
                cand[k, a] = X[j, a] + d_comm * jump_dir[s, a]
        mask[i] = False
        for r in range(n):
            edge[r] = adj[i, r] and mask[r]
        for c in range(k + 1):
            e[c] = _energy(cand[c, 0], cand[c, 1], cand[c, 2], X, mask, edge, lo, hi, two_sen, d_safe, d_comm,
                           weight, True, centroid, x_old, target, team_distance, use_anchor, anchor[i],
                           anchor_weight)
        mask[i] = True
        e_min = e[0]
        for c in range(1, k + 1):
            if e[c] < e_min:
                e_min = e[c]
        total = 0.0
        for c in range(k + 1):
            e[c] = np.exp(-(e[c] - e_min) / temps[s])  # e now holds the weights
            total += e[c]
        level = pick[s] * total
        chosen = k
        cum = 0.0
        for c in range(k + 1):
            cum += e[c]
            if cum >= level:
                chosen = c
                break
        if chosen:
            for a in range(3):
                X[i, a] = cand[chosen, a]
            centroid[0] += (cand[chosen, 0] - x_old[0]) / n
            centroid[1] += (cand[chosen, 1] - x_old[1]) / n


def _compile_all() -> None:
    """Compile every public kernel for its signature, or load it from the cache, then freeze it."""
    with _scipy_linalg_hidden():
        for dispatcher, signature in _SIGNATURES:
            dispatcher.compile(signature)
            dispatcher.disable_compile()


_compile_all()


__all__ = ['move_energies', 'anneal_moves']
