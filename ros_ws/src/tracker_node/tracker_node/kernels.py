"""Compiled kernels (numba) of the tracker's hot path: GM-PHD update, prune/merge/cap, fusion rounds.

Each kernel computes what its numpy reference computes (:func:`tracker_node.gmphd.update`,
:func:`~tracker_node.gmphd.merge`, :func:`~tracker_node.gmphd.cap`,
:func:`~tracker_node.assignment.min_cost_assignment`, :func:`~tracker_node.coverage.disc_coverage`,
:func:`~tracker_node.association.gated_assignment` and the fusion rules' ``fuse``),
with the same component order and tie-breaking, as plain loops over components: the numpy
versions spend most of their time in the per-call overhead of numpy on arrays of a few dozen
4x4 matrices. ``FilterParams.kernel`` selects between the two; the tests hold every kernel to
its reference within 1e-9. A tracker's consensus round is one call, :func:`fusion_round` (the
rule's fusion, the reduction, the rescaling and the rank rule), so the Python around it is a
few array conversions; :func:`team_round` runs the same body for a block of a team's robots
at once (:mod:`tracker_node.team_rounds`).

Numerical conventions
---------------------
* Small solves, inverses and log-determinants are written as loops: numba's own
  ``np.linalg`` calls scipy's LAPACK, which a tracker process does not load. The local update
  uses an LU factorisation with partial pivoting (:func:`_lu_factor`), the factorisation
  LAPACK's ``gesv``/``getrf`` behind ``numpy.linalg`` uses; the fusion rounds, whose matrices
  are covariances and information matrices, use Cholesky (:func:`_spd_inverse`,
  :func:`_spd_quadratic`), with LU where a matrix is not numerically positive definite.
* No ``fastmath``: the kernels keep IEEE semantics, so comparisons with thresholds decide as
  the reference does except where two roundings straddle the threshold.
* Hot loops read and write stacks in place (``P[g, i, j]``) and pass few arrays to helpers:
  building a view, or passing an array argument, costs about as much as a 4 x 4 entry's
  arithmetic.
* Every kernel has one explicit signature (float64 C-contiguous arrays, writable), compiled
  when this module is imported and cached on disk (``cache=True``, next to this file in
  ``__pycache__``): a process that imports it after ``make setup`` loads machine code instead
  of compiling. The wrappers in the numpy modules convert their inputs to that layout.
* All compiled code lives in this one module: numba invalidates a cached kernel when the file
  that defines it changes, not when a helper in another file does.
"""

from __future__ import annotations

import contextlib
import sys
from typing import Callable, Iterator, List, Tuple

import numpy as np


@contextlib.contextmanager
def _scipy_hidden() -> Iterator[None]:
    """Make ``import scipy`` fail inside the block, unless scipy is loaded already.

    numba imports scipy to check its version (``numba/__init__``) and scipy.linalg's BLAS the
    first time its CPU target loads (``numba.np.arraymath``), and takes both as optional; in a
    tracker process that would load scipy for nothing (a test checks that a tracker does not
    import it). A ``None`` entry in ``sys.modules`` makes the import raise ImportError; the
    entry is removed afterwards, so a later ``import scipy`` in the same process works.
    """
    if 'scipy' in sys.modules:
        yield
        return
    sys.modules['scipy'] = None
    try:
        yield
    finally:
        if sys.modules.get('scipy', 0) is None:
            del sys.modules['scipy']


with _scipy_hidden():
    import numba
# numba's typeof of an ndarray reads numpy.ma, which numpy imports on first use (about 0.1 s):
# imported with the kernels, so that it is not paid inside a node's first step
import numpy.ma  # noqa: E402,F401

_OPTIONS = dict(cache=True, nogil=True, error_model='numpy')
_jit = numba.njit(**_OPTIONS)
#: The public kernels and their one signature each, compiled (or loaded) at the end of the module.
_SIGNATURES: List[Tuple[object, str]] = []


def _kernel(signature: str) -> Callable:
    """Declare a public kernel with its signature (compiled by :func:`_compile_all`)."""
    def wrap(func: Callable) -> object:
        dispatcher = numba.njit(**_OPTIONS)(func)
        _SIGNATURES.append((dispatcher, signature))
        return dispatcher
    return wrap


_LOG_2PI = float(np.log(2.0 * np.pi))
#: Coverage probabilities below this count as 0 (as :data:`tracker_node.gmphd._P_IN_MIN`).
_P_IN_MIN = 1e-9
#: Half-width of the coverage integration window [standard deviations] (as coverage._WINDOW).
_WINDOW = 8.0
#: Beyond this many standard deviations from the FOV edge the coverage is 0 or 1 (gmphd).
_EDGE_SD = 8.0
_SERIES_MAX = 20.0
_SERIES_TERMS = 36
_ASYMPTOTIC_TERMS = 25
#: The series' factors 1 / k^2 and the asymptotic expansion's (2k - 1)^2 / (8k), k = 1, 2, ...:
#: products instead of divisions in the coverage integral's innermost loop.
_SERIES_INV_K2 = 1.0 / np.arange(1, _SERIES_TERMS, dtype=np.float64) ** 2
_ASYMPTOTIC_C = np.array([(2.0 * k - 1.0) ** 2 / (8.0 * k) for k in range(1, _ASYMPTOTIC_TERMS)])
#: Relative and absolute slack of the merge's candidate bound (as gmphd.merge).
_BOUND_REL = 1e-9
_BOUND_ABS = 1e-12
#: Relative slack of the gated assignment's trace bound (far pairs skip the solve only beyond it).
_GATE_SLACK = 1.0 + 1e-9

_F1 = 'float64[::1]'
_F2 = 'float64[:, ::1]'
_F3 = 'float64[:, :, ::1]'
_F4 = 'float64[:, :, :, ::1]'
_MIXTURE = f'Tuple(({_F1}, {_F2}, {_F3}))'


# -- small dense linear algebra ------------------------------------------------------------------

@_jit
def _lu_factor(a, lu, piv):
    """LU factorisation with partial pivoting, ``P A = L U``, of the n x n matrix ``a`` into ``lu``.

    ``lu`` holds ``L`` (unit diagonal, below) and ``U`` (on and above the diagonal); ``piv[k]``
    is the row swapped with row ``k`` at step ``k`` (LAPACK's ``getf2``). Returns the sign of
    the permutation (+1.0 or -1.0); a zero pivot leaves a zero on ``U``'s diagonal.
    """
    n = a.shape[0]
    for r in range(n):
        for c in range(n):
            lu[r, c] = a[r, c]
    sign = 1.0
    for k in range(n):
        p = k
        big = abs(lu[k, k])
        for r in range(k + 1, n):
            v = abs(lu[r, k])
            if v > big:
                big = v
                p = r
        piv[k] = p
        if p != k:
            sign = -sign
            for c in range(n):
                t = lu[k, c]
                lu[k, c] = lu[p, c]
                lu[p, c] = t
        pivot = lu[k, k]
        if pivot != 0.0:
            for r in range(k + 1, n):
                lu[r, k] /= pivot
                f = lu[r, k]
                if f != 0.0:
                    for c in range(k + 1, n):
                        lu[r, c] -= f * lu[k, c]
    return sign


@_jit
def _lu_solve(lu, piv, b, x):
    """Solve ``A x = b`` from :func:`_lu_factor`'s output (vectors of length n)."""
    n = lu.shape[0]
    for r in range(n):
        x[r] = b[r]
    for k in range(n):
        p = piv[k]
        if p != k:
            t = x[k]
            x[k] = x[p]
            x[p] = t
    for r in range(n):
        s = x[r]
        for c in range(r):
            s -= lu[r, c] * x[c]
        x[r] = s
    for r in range(n - 1, -1, -1):
        s = x[r]
        for c in range(r + 1, n):
            s -= lu[r, c] * x[c]
        x[r] = s / lu[r, r]


@_jit
def _lu_logabsdet(lu):
    """``ln |det A|`` from the LU factors (``-inf`` for a singular matrix)."""
    s = 0.0
    for k in range(lu.shape[0]):
        s += np.log(abs(lu[k, k]))
    return s


@_jit
def _sym_inverse(a, lu, piv, col, e, out):
    """``out = (A^{-1} + A^{-T}) / 2`` for the n x n matrix ``a`` (column by column solves).

    Leaves the LU factors of ``a`` in ``lu`` and ``piv``.
    """
    n = a.shape[0]
    _lu_factor(a, lu, piv)
    for c in range(n):
        for r in range(n):
            e[r] = 0.0
        e[c] = 1.0
        _lu_solve(lu, piv, e, col)
        for r in range(n):
            out[r, c] = col[r]
    for r in range(n):
        for c in range(r + 1, n):
            v = 0.5 * (out[r, c] + out[c, r])
            out[r, c] = v
            out[c, r] = v


@_jit
def _cholesky(a, L):
    """Lower Cholesky factor of the symmetric n x n matrix ``a`` into ``L`` (its lower triangle).

    Returns False, leaving ``L`` partial, when a pivot is not positive (``a`` not numerically
    positive definite).
    """
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        ljj = np.sqrt(s)
        L[j, j] = ljj
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / ljj
    return True


@_jit
def _chol4(a00, a10, a11, a20, a21, a22, a30, a31, a32, a33):
    """The lower Cholesky factor of a symmetric 4 x 4 matrix (its lower triangle as scalars), as
    ten scalars, the reciprocals of its diagonal, and whether it exists.

    :func:`_cholesky`'s operations written out for the paper's 4-dimensional states (the general
    loops over a run-time size do not unroll), with each division by a pivot a product with its
    reciprocal: a division's latency is several products', and the factor's entries depend on
    one another in a chain. Returns ``ok, l00, l10, l20, l30, l11, l21, l31, l22, l32, l33, r0,
    r1, r2, r3`` with ``r_j = 1 / l_jj``.
    """
    l00 = l10 = l20 = l30 = l11 = l21 = l31 = l22 = l32 = l33 = 0.0
    r0 = r1 = r2 = r3 = 0.0
    ok = False
    t = a00
    if t > 0.0:
        l00 = np.sqrt(t)
        r0 = 1.0 / l00
        l10 = a10 * r0
        l20 = a20 * r0
        l30 = a30 * r0
        t = a11 - l10 * l10
        if t > 0.0:
            l11 = np.sqrt(t)
            r1 = 1.0 / l11
            l21 = (a21 - l20 * l10) * r1
            l31 = (a31 - l30 * l10) * r1
            t = a22 - l20 * l20 - l21 * l21
            if t > 0.0:
                l22 = np.sqrt(t)
                r2 = 1.0 / l22
                l32 = (a32 - l30 * l20 - l31 * l21) * r2
                t = a33 - l30 * l30 - l31 * l31 - l32 * l32
                if t > 0.0:
                    l33 = np.sqrt(t)
                    r3 = 1.0 / l33
                    ok = True
    return ok, l00, l10, l20, l30, l11, l21, l31, l22, l32, l33, r0, r1, r2, r3


@_jit
def _cholesky4(a):
    """:func:`_chol4` of the 4 x 4 matrix ``a``."""
    return _chol4(a[0, 0], a[1, 0], a[1, 1], a[2, 0], a[2, 1], a[2, 2], a[3, 0], a[3, 1], a[3, 2], a[3, 3])


@_jit
def _cholesky4_at(A, g):
    """:func:`_chol4` of ``A[g]``, read in place (a view per call costs more than the factorisation)."""
    return _chol4(A[g, 0, 0], A[g, 1, 0], A[g, 1, 1], A[g, 2, 0], A[g, 2, 1], A[g, 2, 2], A[g, 3, 0], A[g, 3, 1],
                  A[g, 3, 2], A[g, 3, 3])


@_jit
def _inverse4(l10, l20, l30, l21, l31, l32, i00, i11, i22, i33):
    """The ten distinct entries ``o00, o01, o02, o03, o11, o12, o13, o22, o23, o33`` of
    ``L^{-T} L^{-1}`` from :func:`_chol4`'s factor (``i_jj = 1 / l_jj``)."""
    # L^{-1}, lower triangular, column by column
    i10 = -(l10 * i00) * i11
    i20 = (-(l20 * i00) - l21 * i10) * i22
    i30 = ((-(l30 * i00) - l31 * i10) - l32 * i20) * i33
    i21 = -(l21 * i11) * i22
    i31 = (-(l31 * i11) - l32 * i21) * i33
    i32 = -(l32 * i22) * i33
    return (i00 * i00 + i10 * i10 + i20 * i20 + i30 * i30, i10 * i11 + i20 * i21 + i30 * i31, i20 * i22 + i30 * i32,
            i30 * i33, i11 * i11 + i21 * i21 + i31 * i31, i21 * i22 + i31 * i32, i31 * i33, i22 * i22 + i32 * i32,
            i32 * i33, i33 * i33)


@_jit
def _log_diag4(l00, l11, l22, l33):
    """``ln(l00 l11 l22 l33)``: one logarithm of the product unless it leaves the normal range."""
    prod = l00 * l11 * l22 * l33
    if 1e-280 < prod < 1e280:
        return np.log(prod)
    return np.log(l00) + np.log(l11) + np.log(l22) + np.log(l33)


@_jit
def _spd_inverse(a, L, Li, out, lu, piv, col, e):
    """``out = A^{-1}`` (exactly symmetric) for the SPD matrix ``a``; returns ``ln |A|``.

    Cholesky ``A = L L^T``, ``A^{-1} = L^{-T} L^{-1}``: half the work of the LU route and
    symmetric by construction. A matrix that is not numerically positive definite goes the LU
    route of :func:`_sym_inverse`, as ``numpy.linalg.inv`` would.
    """
    n = a.shape[0]
    if n == 4:
        ok, l00, l10, l20, l30, l11, l21, l31, l22, l32, l33, r0, r1, r2, r3 = _cholesky4(a)
        if ok:
            o00, o01, o02, o03, o11, o12, o13, o22, o23, o33 = _inverse4(l10, l20, l30, l21, l31, l32, r0, r1, r2, r3)
            out[0, 0] = o00
            out[0, 1] = out[1, 0] = o01
            out[0, 2] = out[2, 0] = o02
            out[0, 3] = out[3, 0] = o03
            out[1, 1] = o11
            out[1, 2] = out[2, 1] = o12
            out[1, 3] = out[3, 1] = o13
            out[2, 2] = o22
            out[2, 3] = out[3, 2] = o23
            out[3, 3] = o33
            return 2.0 * _log_diag4(l00, l11, l22, l33)
    if not _cholesky(a, L):
        _sym_inverse(a, lu, piv, col, e, out)
        return _lu_logabsdet(lu)
    logdet = 0.0
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        logdet += np.log(L[j, j])
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    for r in range(n):
        for c in range(r, n):
            s = 0.0
            for k in range(c, n):
                s += Li[k, r] * Li[k, c]
            out[r, c] = s
            out[c, r] = s
    return 2.0 * logdet


@_jit
def _spd_inverse_at(A, g, out, h):
    """``out[h] = A[g]^{-1}`` (:func:`_spd_inverse`) for stacks, reading and writing in place; returns ``ln |A[g]|``.

    Two array arguments only: every array a call passes costs about as much as a 4 x 4 entry's
    arithmetic, so the work arrays of the general route are made only when it is taken.
    """
    d = A.shape[1]
    if d == 4:
        ok, l00, l10, l20, l30, l11, l21, l31, l22, l32, l33, r0, r1, r2, r3 = _cholesky4_at(A, g)
        if ok:
            o00, o01, o02, o03, o11, o12, o13, o22, o23, o33 = _inverse4(l10, l20, l30, l21, l31, l32, r0, r1, r2, r3)
            out[h, 0, 0] = o00
            out[h, 0, 1] = out[h, 1, 0] = o01
            out[h, 0, 2] = out[h, 2, 0] = o02
            out[h, 0, 3] = out[h, 3, 0] = o03
            out[h, 1, 1] = o11
            out[h, 1, 2] = out[h, 2, 1] = o12
            out[h, 1, 3] = out[h, 3, 1] = o13
            out[h, 2, 2] = o22
            out[h, 2, 3] = out[h, 3, 2] = o23
            out[h, 3, 3] = o33
            return 2.0 * _log_diag4(l00, l11, l22, l33)
    return _spd_inverse(A[g], np.empty((d, d)), np.empty((d, d)), out[h], np.empty((d, d)), np.empty(d, dtype=np.intp),
                        np.empty(d), np.empty(d))


@_jit
def _spd_logdet(a, L, lu, piv):
    """``ln |A|`` of the symmetric ``a`` by Cholesky (LU if not numerically positive definite)."""
    n = a.shape[0]
    if n == 4:
        ok, l00, l10, l20, l30, l11, l21, l31, l22, l32, l33, r0, r1, r2, r3 = _cholesky4(a)
        if ok:
            return 2.0 * _log_diag4(l00, l11, l22, l33)
    if _cholesky(a, L):
        logdet = 0.0
        for k in range(n):
            logdet += 2.0 * np.log(L[k, k])
        return logdet
    _lu_factor(a, lu, piv)
    return _lu_logabsdet(lu)


@_jit
def _spd_quadratic(S, x, L, y, lu, piv):
    """``(x^T S^{-1} x, ln |S|)`` for the SPD matrix ``S`` by Cholesky (LU if not positive definite)."""
    n = S.shape[0]
    if n == 4:
        ok, l00, l10, l20, l30, l11, l21, l31, l22, l32, l33, r0, r1, r2, r3 = _cholesky4(S)
        if ok:
            y0 = x[0] * r0
            y1 = (x[1] - l10 * y0) * r1
            y2 = (x[2] - l20 * y0 - l21 * y1) * r2
            y3 = (x[3] - l30 * y0 - l31 * y1 - l32 * y2) * r3
            return y0 * y0 + y1 * y1 + y2 * y2 + y3 * y3, 2.0 * _log_diag4(l00, l11, l22, l33)
    if _cholesky(S, L):
        q = 0.0
        logdet = 0.0
        for i in range(n):
            t = x[i]
            for k in range(i):
                t -= L[i, k] * y[k]
            y[i] = t / L[i, i]
            q += y[i] * y[i]
            logdet += np.log(L[i, i])
        return q, 2.0 * logdet
    _lu_factor(S, lu, piv)
    _lu_solve(lu, piv, x, y)
    q = 0.0
    for i in range(n):
        q += x[i] * y[i]
    return q, _lu_logabsdet(lu)


@_jit
def _quad4_pair(A, a, B, b, x0, x1, x2, x3):
    """``(ok, x^T S^{-1} x, ln |S|)`` for ``S = A[a] + B[b]`` (4 x 4, read in place) by :func:`_chol4`;
    ``ok`` False when ``S`` is not numerically positive definite (the caller takes the general route)."""
    ok, l00, l10, l20, l30, l11, l21, l31, l22, l32, l33, r0, r1, r2, r3 = _chol4(
        A[a, 0, 0] + B[b, 0, 0], A[a, 1, 0] + B[b, 1, 0], A[a, 1, 1] + B[b, 1, 1], A[a, 2, 0] + B[b, 2, 0],
        A[a, 2, 1] + B[b, 2, 1], A[a, 2, 2] + B[b, 2, 2], A[a, 3, 0] + B[b, 3, 0], A[a, 3, 1] + B[b, 3, 1],
        A[a, 3, 2] + B[b, 3, 2], A[a, 3, 3] + B[b, 3, 3])
    if not ok:
        return False, 0.0, 0.0
    y0 = x0 * r0
    y1 = (x1 - l10 * y0) * r1
    y2 = (x2 - l20 * y0 - l21 * y1) * r2
    y3 = (x3 - l30 * y0 - l31 * y1 - l32 * y2) * r3
    return True, y0 * y0 + y1 * y1 + y2 * y2 + y3 * y3, 2.0 * _log_diag4(l00, l11, l22, l33)


# -- FOV coverage (tracker_node.coverage) ---------------------------------------------------------

@_jit
def _i0e(z):
    """``e^{-z} I_0(z)`` for ``z >= 0`` (the series of :func:`tracker_node.coverage.i0e`)."""
    if z <= _SERIES_MAX:
        q = 0.25 * z * z
        term = 1.0
        s = 0.0
        for k in range(_SERIES_TERMS - 1):
            term *= q * _SERIES_INV_K2[k]
            s += term
            # past k > z each term is under a quarter of the one before: the tail is below term / 3
            if term < 1e-18 * (1.0 + s) and (k + 1) * (k + 1) > 4.0 * q:
                break
        return (1.0 + s) * np.exp(-z)
    inv_z = 1.0 / z
    term = 1.0
    s = 0.0
    for k in range(_ASYMPTOTIC_TERMS - 1):
        term *= _ASYMPTOTIC_C[k] * inv_z
        s += term
    return (1.0 + s) / np.sqrt(2.0 * np.pi * z)


@_kernel(f'float64[::1]({_F1})')
def i0e(z):
    """:func:`tracker_node.coverage.i0e` on a vector."""
    out = np.empty(z.shape[0])
    for k in range(z.shape[0]):
        out[k] = _i0e(z[k])
    return out


@_jit
def _coverage(dist, var, radius, nodes, weights):
    """``P(||x - c|| <= radius)`` for ``x ~ N(m, var I_2)``, ``||m - c|| = dist`` (coverage module)."""
    sd = np.sqrt(var)
    lo = min(max(dist - _WINDOW * sd, 0.0), radius)
    hi = min(max(dist + _WINDOW * sd, 0.0), radius)
    half = 0.5 * (hi - lo)
    mid = lo + half
    s2 = sd * sd
    acc = 0.0
    for k in range(nodes.shape[0]):
        t = mid + half * nodes[k]
        density = t / s2 * np.exp(-0.5 * (t - dist) ** 2 / s2) * _i0e(t * dist / s2)
        acc += density * weights[k]
    return min(max(half * acc, 0.0), 1.0)


@_kernel(f'float64[::1]({_F1}, {_F1}, float64, {_F1}, {_F1})')
def disc_coverage(dist, var, radius, nodes, weights):
    """:func:`tracker_node.coverage.disc_coverage` with its quadrature ``nodes`` and ``weights``."""
    out = np.empty(dist.shape[0])
    for k in range(dist.shape[0]):
        out[k] = _coverage(dist[k], var[k], radius, nodes, weights)
    return out


@_jit
def _detection_probability(means, covs, position, fov_radius, p_detect, nodes, weights):
    """:func:`tracker_node.gmphd.detection_probability` with ``covs`` (the coverage average)."""
    m = means.shape[0]
    pd = np.empty(m)
    for i in range(m):
        dx = means[i, 0] - position[0]
        dy = means[i, 1] - position[1]
        dist = np.sqrt(dx * dx + dy * dy)
        var = 0.5 * (covs[i, 0, 0] + covs[i, 1, 1])
        sd = np.sqrt(var)
        if dist + _EDGE_SD * sd <= fov_radius:
            p = 1.0
        elif dist - _EDGE_SD * sd < fov_radius:
            p = _coverage(dist, var, fov_radius, nodes, weights)
        else:
            p = 0.0
        pd[i] = p_detect * (p if p >= _P_IN_MIN else 0.0)
    return pd


@_kernel(f'float64[::1]({_F2}, {_F3}, {_F1}, float64, float64, {_F1}, {_F1})')
def detection_probability(means, covs, position, fov_radius, p_detect, nodes, weights):
    """:func:`tracker_node.gmphd.detection_probability` (with ``covs``) for the tests."""
    return _detection_probability(means, covs, position, fov_radius, p_detect, nodes, weights)


# -- GM-PHD update (tracker_node.gmphd.update) ----------------------------------------------------

@_kernel(f'{_MIXTURE}({_F1}, {_F2}, {_F3}, {_F2}, {_F2}, {_F2}, {_F1}, float64, float64, float64, '
         f'{_F1}, {_F1})')
def gmphd_update(w, mu, P, z, H, R, position, fov_radius, p_detect, clutter_rate, nodes, weights):
    r"""GM-PHD update (``eqn: GM-PHD innovation`` .. ``eqn: Kalman gain``): :func:`tracker_node.gmphd.update`.

    ``S_i = H P_i H^T + R``, ``K_i = P_i H^T S_i^{-1}``, ``P_i^+ = (I - K_i H) P_i``; weights
    ``p_D w_i N(z; H m_i, S_i) / (kappa + sum_j p_D w_j N(z; H m_j, S_j))``. Returns the
    missed-detection copies of all components, then per measurement the updated copies of the
    components with ``p_D > 0``, in order.
    """
    return _gmphd_update(w, mu, P, z, H, R, position, fov_radius, p_detect, clutter_rate, nodes, weights)


@_jit
def _gmphd_update(w, mu, P, z, H, R, position, fov_radius, p_detect, clutter_rate, nodes, weights):
    """:func:`gmphd_update` (the body, callable from other kernels)."""
    m, d = mu.shape
    q, nz = z.shape
    pd = _detection_probability(mu, P, position, fov_radius, p_detect, nodes, weights)
    det = np.empty(m, dtype=np.intp)
    ndet = 0
    for i in range(m):
        if pd[i] > 0.0:
            det[ndet] = i
            ndet += 1
    if q == 0:
        ndet = 0
    total = m + q * ndet
    out_w = np.empty(total)
    out_mu = np.empty((total, d))
    out_P = np.empty((total, d, d))
    for i in range(m):
        out_w[i] = (1.0 - pd[i]) * w[i]
        for a in range(d):
            out_mu[i, a] = mu[i, a]
            for b in range(d):
                out_P[i, a, b] = P[i, a, b]
    if ndet == 0:
        return out_w, out_mu, out_P
    PHt = np.empty((d, nz))
    S = np.empty((nz, nz))
    S_inv = np.empty((nz, nz))
    lu = np.empty((nz, nz))
    piv = np.empty(nz, dtype=np.intp)
    col = np.empty(nz)
    e = np.empty(nz)
    K = np.empty((d, nz))
    Pu = np.empty((d, d))
    hmu = np.empty(nz)
    nu = np.empty(nz)
    num = np.empty((ndet, q))
    log_norm = nz * _LOG_2PI
    for k in range(ndet):
        i = det[k]
        # S = H P H^T + R
        for a in range(d):
            for b in range(nz):
                s = 0.0
                for c in range(d):
                    s += P[i, a, c] * H[b, c]
                PHt[a, b] = s
        for a in range(nz):
            for b in range(nz):
                s = 0.0
                for c in range(d):
                    s += H[a, c] * PHt[c, b]
                S[a, b] = s + R[a, b]
        for a in range(nz):
            for b in range(a + 1, nz):
                v = 0.5 * (S[a, b] + S[b, a])
                S[a, b] = v
                S[b, a] = v
        _sym_inverse(S, lu, piv, col, e, S_inv)
        logdet = _lu_logabsdet(lu)                     # ln |S| from the factors of S
        # K = P H^T S^-1 ; P+ = (I - K H) P = P - K (P H^T)^T
        for a in range(d):
            for b in range(nz):
                s = 0.0
                for c in range(nz):
                    s += PHt[a, c] * S_inv[c, b]
                K[a, b] = s
        for a in range(d):
            for b in range(d):
                s = 0.0
                for c in range(nz):
                    s += K[a, c] * PHt[b, c]
                Pu[a, b] = P[i, a, b] - s
        for a in range(d):
            for b in range(a + 1, d):
                v = 0.5 * (Pu[a, b] + Pu[b, a])
                Pu[a, b] = v
                Pu[b, a] = v
        for a in range(nz):
            s = 0.0
            for c in range(d):
                s += mu[i, c] * H[a, c]
            hmu[a] = s
        scale = pd[i] * w[i]
        for j in range(q):
            for a in range(nz):
                nu[a] = z[j, a] - hmu[a]
            d2 = 0.0
            for a in range(nz):
                s = 0.0
                for b in range(nz):
                    s += S_inv[a, b] * nu[b]
                d2 += nu[a] * s
            num[k, j] = scale * np.exp(-0.5 * (d2 + logdet + log_norm))
            row = m + j * ndet + k
            for a in range(d):
                s = 0.0
                for b in range(nz):
                    s += K[a, b] * nu[b]
                out_mu[row, a] = mu[i, a] + s
                for b in range(d):
                    out_P[row, a, b] = Pu[a, b]
    kappa = clutter_rate / (np.pi * fov_radius ** 2)
    for j in range(q):
        den = kappa
        for k in range(ndet):
            den += num[k, j]
        for k in range(ndet):
            out_w[m + j * ndet + k] = num[k, j] / den if den > 0.0 else 0.0
    return out_w, out_mu, out_P


# -- prune, merge, cap (tracker_node.gmphd.prune / merge / cap) -----------------------------------

@_jit
def _take(w, mu, P, index):
    """The components ``index`` (in that order), copies."""
    n = index.shape[0]
    d = mu.shape[1]
    w2 = np.empty(n)
    mu2 = np.empty((n, d))
    P2 = np.empty((n, d, d))
    for k in range(n):
        i = index[k]
        w2[k] = w[i]
        for a in range(d):
            mu2[k, a] = mu[i, a]
            for b in range(d):
                P2[k, a, b] = P[i, a, b]
    return w2, mu2, P2


@numba.njit(inline='always', **_OPTIONS)
def _put(w, mu, P, i, w2, mu2, P2, k):
    """Component ``i`` of ``(w, mu, P)`` into slot ``k`` of ``(w2, mu2, P2)``, entry by entry (no
    views: building one costs more than copying a component)."""
    d = mu.shape[1]
    w2[k] = w[i]
    for a in range(d):
        mu2[k, a] = mu[i, a]
        for b in range(d):
            P2[k, a, b] = P[i, a, b]


@_jit
def _prune(w, mu, P, threshold):
    """The components with weight ``> threshold``, in order (copies)."""
    keep = np.empty(w.shape[0], dtype=np.intp)
    n = 0
    for i in range(w.shape[0]):
        if w[i] > threshold:
            keep[n] = i
            n += 1
    return _take(w, mu, P, keep[:n])


@_jit
def _argsort(key):
    """Indices that sort ``key`` ascending, ties by index (numba's merge sort: stable)."""
    return np.argsort(key, kind='mergesort')


@_jit
def _heaviest_first(w):
    """Indices by decreasing weight, ties by index."""
    neg = np.empty(w.shape[0])
    for i in range(w.shape[0]):
        neg[i] = -w[i]
    return _argsort(neg)


@_jit
def _traces(P):
    """``tr P_i`` of every matrix of the stack ``P`` (the bound of its largest eigenvalue)."""
    out = np.empty(P.shape[0])
    for i in range(P.shape[0]):
        t = 0.0
        for r in range(P.shape[1]):
            t += P[i, r, r]
        out[i] = t
    return out


@_jit
def _merge(w, mu, P, threshold):
    """Vo & Ma Table II with the symmetric criterion: :func:`tracker_node.gmphd.merge`.

    Candidate pairs come from a sweep along the first coordinate (a component's partners lie
    within ``sqrt(U (P_a,00 + max_b P_b,00))`` of it), its marginal distance, and the
    bound ``|m_a - m_b|^2 <= U (tr P_a + tr P_b)`` (the trace bounds the largest eigenvalue), all
    lower bounds of the exact distance; the exact
    ``(m_a - m_b)^T (P_a + P_b)^{-1} (m_a - m_b) <= U`` (Cholesky) decides. The greedy pass takes
    leaders heaviest first (ties by index); groups are moment matched in component order;
    singletons and groups of total weight 0 keep their leader bit for bit. Output in leader order.
    """
    m, d = mu.shape
    if m <= 1:
        return w.copy(), mu.copy(), P.copy()
    order = _heaviest_first(w)
    lam = _traces(P)
    p00_max = 0.0
    for i in range(m):
        if P[i, 0, 0] > p00_max:
            p00_max = P[i, 0, 0]
    by_x = _argsort(mu[:, 0].copy())
    # close pairs, both directions, grown by doubling
    room = 4 * m
    pa = np.empty(room, dtype=np.intp)
    pb = np.empty(room, dtype=np.intp)
    npairs = 0
    diff = np.empty(d)
    Ssum = np.empty((d, d))
    lu = np.empty((d, d))
    L = np.empty((d, d))
    piv = np.empty(d, dtype=np.intp)
    sol = np.empty(d)
    for s in range(m):
        a = by_x[s]
        # beyond this x-distance the first coordinate's bound (below) rejects every partner
        radius = np.sqrt(threshold * (P[a, 0, 0] + p00_max) * (1.0 + _BOUND_REL) + _BOUND_ABS) * (1.0 + _BOUND_REL)
        for t in range(s + 1, m):
            b = by_x[t]
            if mu[b, 0] - mu[a, 0] > radius:
                break
            # the marginal distance of the first coordinate is a lower bound of d^2 (checked first:
            # one subtraction), and so is that of the first two (the position block of the paper's states)
            dx = mu[a, 0] - mu[b, 0]
            if dx * dx > threshold * (P[a, 0, 0] + P[b, 0, 0]) * (1.0 + _BOUND_REL) + _BOUND_ABS:
                continue
            n2 = 0.0
            for c in range(d):
                diff[c] = mu[a, c] - mu[b, c]
                n2 += diff[c] * diff[c]
            if n2 > threshold * (lam[a] + lam[b]) * (1.0 + _BOUND_REL) + _BOUND_ABS:
                continue
            if d >= 2:
                s00 = P[a, 0, 0] + P[b, 0, 0]
                s11 = P[a, 1, 1] + P[b, 1, 1]
                s01 = P[a, 0, 1] + P[b, 0, 1]
                det2 = s00 * s11 - s01 * s01
                if det2 > 0.0 and (s11 * diff[0] * diff[0] - 2.0 * s01 * diff[0] * diff[1] + s00 * diff[1] * diff[1]
                                   > (threshold * (1.0 + _BOUND_REL) + _BOUND_ABS) * det2):
                    continue
            ok = False
            d2 = 0.0
            if d == 4:
                ok, d2, _ = _quad4_pair(P, a, P, b, diff[0], diff[1], diff[2], diff[3])
            if not ok:
                for r in range(d):
                    for c in range(d):
                        Ssum[r, c] = P[a, r, c] + P[b, r, c]
                d2 = _spd_quadratic(Ssum, diff, L, sol, lu, piv)[0]
            if d2 <= threshold:
                if npairs + 2 > room:
                    room *= 2
                    pa2 = np.empty(room, dtype=np.intp)
                    pb2 = np.empty(room, dtype=np.intp)
                    pa2[:npairs] = pa[:npairs]
                    pb2[:npairs] = pb[:npairs]
                    pa, pb = pa2, pb2
                pa[npairs] = a
                pb[npairs] = b
                pa[npairs + 1] = b
                pb[npairs + 1] = a
                npairs += 2
    # partners of each component (compressed rows)
    start = np.zeros(m + 1, dtype=np.intp)
    for k in range(npairs):
        start[pa[k] + 1] += 1
    for i in range(m):
        start[i + 1] += start[i]
    fill = start[:m].copy()
    partners = np.empty(npairs, dtype=np.intp)
    for k in range(npairs):
        partners[fill[pa[k]]] = pb[k]
        fill[pa[k]] += 1
    # greedy pass: the heaviest remaining leader takes every unassigned partner
    owner = np.full(m, -1, dtype=np.intp)
    group = np.empty(m, dtype=np.intp)
    leaders = np.empty(m, dtype=np.intp)
    G = 0
    for s in range(m):
        j = order[s]
        if owner[j] >= 0:
            continue
        owner[j] = j
        group[j] = G
        leaders[G] = j
        for k in range(start[j], start[j + 1]):
            i = partners[k]
            if owner[i] < 0:
                owner[i] = j
                group[i] = G
        G += 1
    tot = np.zeros(G)
    cnt = np.zeros(G, dtype=np.intp)
    mean = np.zeros((G, d))
    cov = np.zeros((G, d, d))
    for i in range(m):
        g = group[i]
        tot[g] += w[i]
        cnt[g] += 1
        for a in range(d):
            mean[g, a] += w[i] * mu[i, a]
    for g in range(G):
        safe = tot[g] if tot[g] > 0.0 else 1.0
        for a in range(d):
            mean[g, a] /= safe
    dm = np.empty(d)
    for i in range(m):
        g = group[i]
        for a in range(d):
            dm[a] = mu[i, a] - mean[g, a]
        for a in range(d):
            for b in range(d):
                cov[g, a, b] += w[i] * (P[i, a, b] + dm[a] * dm[b])
    for g in range(G):
        j = leaders[g]
        if cnt[g] == 1 or tot[g] <= 0.0:
            for a in range(d):
                mean[g, a] = mu[j, a]
                for b in range(d):
                    cov[g, a, b] = P[j, a, b]
            continue
        safe = tot[g]
        for a in range(d):
            for b in range(d):
                cov[g, a, b] /= safe
        for a in range(d):
            for b in range(a + 1, d):
                v = 0.5 * (cov[g, a, b] + cov[g, b, a])
                cov[g, a, b] = v
                cov[g, b, a] = v
    return tot, mean, cov


@_kernel(f'{_MIXTURE}({_F1}, {_F2}, {_F3}, float64)')
def merge(w, mu, P, threshold):
    """:func:`tracker_node.gmphd.merge` (see :func:`_merge`)."""
    return _merge(w, mu, P, threshold)


@_jit
def _cap_order(w, max_components):
    """The ``max_components`` heaviest indices, heaviest first, and the factor that keeps the mass."""
    order = _heaviest_first(w)[:max_components]
    total = 0.0
    for i in range(w.shape[0]):
        total += w[i]
    kept = 0.0
    for k in range(order.shape[0]):
        kept += w[order[k]]
    return order, (total / kept if kept > 0.0 else 1.0)


@_kernel(f'{_MIXTURE}({_F1}, {_F2}, {_F3}, intp)')
def cap(w, mu, P, max_components):
    """:func:`tracker_node.gmphd.cap`: the heaviest ``max_components``, total weight kept."""
    if w.shape[0] <= max_components:
        return w.copy(), mu.copy(), P.copy()
    order, scale = _cap_order(w, max_components)
    w2, mu2, P2 = _take(w, mu, P, order)
    for k in range(w2.shape[0]):
        w2[k] *= scale
    return w2, mu2, P2


@_kernel(f'Tuple(({_F1}, {_F2}, {_F3}, boolean[::1]))({_F1}, {_F2}, {_F3}, {_F1}, {_F2}, {_F3}, '
         f'float64, float64, intp, boolean)')
def reduce_parts(wd, md, Pd, wu, mu_u, Pu, prune_threshold, merge_threshold, max_components,
                 reduce_undetected):
    """:func:`tracker_node.gmphd.reduce_parts` on the two parts' arrays.

    Prune and merge each part (the undetected one only if ``reduce_undetected``), concatenate
    detected first, cap the whole (total weight kept). Returns weights, means, covariances and
    the detected flags of the result.
    """
    return _reduce_parts(wd, md, Pd, wu, mu_u, Pu, prune_threshold, merge_threshold, max_components,
                         reduce_undetected)


@_jit
def _reduce_parts(wd, md, Pd, wu, mu_u, Pu, prune_threshold, merge_threshold, max_components,
                  reduce_undetected):
    """:func:`reduce_parts` (the body, callable from other kernels)."""
    w1, m1, P1 = _prune(wd, md, Pd, prune_threshold)
    w1, m1, P1 = _merge(w1, m1, P1, merge_threshold)
    if reduce_undetected:
        w2, m2, P2 = _prune(wu, mu_u, Pu, prune_threshold)
        w2, m2, P2 = _merge(w2, m2, P2, merge_threshold)
    else:
        w2, m2, P2 = wu, mu_u, Pu
    n1, n2 = w1.shape[0], w2.shape[0]
    d = md.shape[1]
    w = np.empty(n1 + n2)
    mean = np.empty((n1 + n2, d))
    cov = np.empty((n1 + n2, d, d))
    w[:n1] = w1
    w[n1:] = w2
    mean[:n1] = m1
    mean[n1:] = m2
    cov[:n1] = P1
    cov[n1:] = P2
    flags = np.zeros(n1 + n2, dtype=np.bool_)
    flags[:n1] = True
    if n1 + n2 <= max_components:
        return w, mean, cov, flags
    order, scale = _cap_order(w, max_components)
    w3, mean3, cov3 = _take(w, mean, cov, order)
    flags3 = np.empty(order.shape[0], dtype=np.bool_)
    for k in range(order.shape[0]):
        w3[k] *= scale
        flags3[k] = flags[order[k]]
    return w3, mean3, cov3, flags3


@_kernel(f'Tuple(({_F1}, {_F2}, {_F3}, boolean[::1]))({_F1}, {_F2}, {_F3}, boolean[::1], {_F2}, {_F2}, '
         f'{_F2}, {_F1}, float64, float64, float64, {_F1}, {_F1}, float64, float64, intp, boolean)')
def update_reduce(w, mu, P, detected, z, H, R, position, fov_radius, p_detect, clutter_rate, nodes, weights,
                  prune_threshold, merge_threshold, max_components, reduce_undetected):
    """:func:`tracker_node.gmphd.update_reduce_partitioned`: :func:`gmphd_update`, the flags of
    :func:`tracker_node.gmphd.update_partitioned`, then :func:`reduce_parts` of the two parts.

    ``detected`` flags the input components; the missed-detection copies keep them and every
    measurement-updated component is detected. Returns what :func:`reduce_parts` returns.
    """
    uw, umu, uP = _gmphd_update(w, mu, P, z, H, R, position, fov_radius, p_detect, clutter_rate, nodes, weights)
    m = w.shape[0]
    total = uw.shape[0]
    nd = total - m
    for i in range(m):
        if detected[i]:
            nd += 1
    d = mu.shape[1]
    dw = np.empty(nd)
    dmu = np.empty((nd, d))
    dP = np.empty((nd, d, d))
    uw2 = np.empty(total - nd)
    umu2 = np.empty((total - nd, d))
    uP2 = np.empty((total - nd, d, d))
    a = 0
    b = 0
    for i in range(total):
        if i >= m or detected[i]:
            _put(uw, umu, uP, i, dw, dmu, dP, a)
            a += 1
        else:
            _put(uw, umu, uP, i, uw2, umu2, uP2, b)
            b += 1
    return _reduce_parts(dw, dmu, dP, uw2, umu2, uP2, prune_threshold, merge_threshold, max_components,
                         reduce_undetected)


# -- assignment (tracker_node.assignment) ---------------------------------------------------------

@_kernel('intp[::1](float64[:, ::1])')
def augment_all_rows(cost):
    """Column of each row (r <= c) by shortest augmenting paths: ``assignment._augment_all_rows``.

    The same operations in the same order and the same tie-breaking (among equally short
    columns the first unassigned one, else the first), so the same matching.
    """
    nr, nc = cost.shape
    if nr > nc:
        raise ValueError('cost: expected no more rows than columns')
    return _augment(cost)


@_jit
def _augment(cost):
    """:func:`augment_all_rows` without the shape check (``r <= c``)."""
    nr, nc = cost.shape
    col4row = np.empty(nr, dtype=np.intp)
    _augment_into(cost, nr, nc, np.empty(nr), np.empty(nc), col4row, np.empty(nc, dtype=np.intp),
                  np.empty(nc), np.empty(nc, dtype=np.intp), np.empty(nc, dtype=np.bool_),
                  np.empty(nr + 1, dtype=np.intp))
    return col4row


@_jit
def _augment_into(cost, nr, nc, u, v, col4row, row4col, shortest, path, col_done, rows_seen):
    """:func:`_augment` on the block ``cost[:nr, :nc]``, in caller-owned work arrays.

    ``col4row[:nr]`` receives the column of each row; the other arrays are scratch of at least
    ``nr`` (``u``), ``nc`` (``v``, ``row4col``, ``shortest``, ``path``, ``col_done``) and
    ``nr + 1`` (``rows_seen``) entries, so a caller solving many small blocks allocates once.
    """
    u[:nr] = 0.0
    v[:nc] = 0.0
    col4row[:nr] = -1
    row4col[:nc] = -1
    for start in range(nr):
        shortest[:nc] = np.inf
        path[:nc] = -1
        col_done[:nc] = False
        rows_seen[0] = start
        n_seen = 1
        i = start
        dist = 0.0
        sink = -1
        while sink < 0:
            ui = u[i]
            best = np.inf
            j = -1
            for c in range(nc):
                if col_done[c]:
                    continue
                reduced = dist + cost[i, c] - ui - v[c]
                if reduced < shortest[c]:
                    shortest[c] = reduced
                    path[c] = i
                s_c = shortest[c]
                if j < 0 or s_c < best or (s_c == best and row4col[j] >= 0 and row4col[c] < 0):
                    best = s_c
                    j = c
            dist = shortest[j]
            col_done[j] = True
            if row4col[j] < 0:
                sink = j
            else:
                i = row4col[j]
                rows_seen[n_seen] = i
                n_seen += 1
        u[start] += dist
        for k in range(1, n_seen):
            r = rows_seen[k]
            u[r] += dist - shortest[col4row[r]]
        for c in range(nc):
            if col_done[c]:
                v[c] -= dist - shortest[c]
        j = sink
        while True:
            r = path[j]
            row4col[j] = r
            nxt = col4row[r]
            col4row[r] = j
            j = nxt
            if r == start:
                break
    return col4row


# -- fusion rounds (tracker_node.association, tracker_node.gmf, tracker_node.amf) -----------------

@_jit
def _gate_distances(mean_a, cov_a, na, mean_b, cov_b, limit, d2, logdet, S, L, sol, lu, piv, diff):
    """``d2[a, b]`` and ``logdet[a, b]`` of :func:`_gated_pairs` for any state dimension; ``inf``
    where a lower bound of ``d^2`` already exceeds ``limit``.

    Lower bounds first, so that far pairs need no factorisation: any coordinate block's marginal
    distance ``x_B^T S_BB^{-1} x_B`` (a Schur-complement argument), the first coordinate's alone
    first (one subtraction), and ``|x|^2 / tr(S) <= |x|^2 / lambda_max(S)``.
    """
    nb = mean_b.shape[0]
    d = mean_b.shape[1]
    trace_a = _traces(cov_a)
    trace_b = _traces(cov_b)
    for a in range(na):
        for b in range(nb):
            dx = mean_a[a, 0] - mean_b[b, 0]
            if dx * dx > limit * (cov_a[a, 0, 0] + cov_b[b, 0, 0]):
                d2[a, b] = np.inf
                continue
            norm2 = 0.0
            for r in range(d):
                diff[r] = mean_a[a, r] - mean_b[b, r]
                norm2 += diff[r] * diff[r]
            if norm2 > limit * (trace_a[a] + trace_b[b]):
                d2[a, b] = np.inf
                continue
            far = False
            if d >= 2:
                s00 = cov_a[a, 0, 0] + cov_b[b, 0, 0]
                s11 = cov_a[a, 1, 1] + cov_b[b, 1, 1]
                s01 = cov_a[a, 0, 1] + cov_b[b, 0, 1]
                det = s00 * s11 - s01 * s01
                if det > 0.0:
                    far = (s11 * diff[0] * diff[0] - 2.0 * s01 * diff[0] * diff[1]
                           + s00 * diff[1] * diff[1]) > limit * det
            for r in range(2, d):
                if diff[r] * diff[r] > limit * (cov_a[a, r, r] + cov_b[b, r, r]):
                    far = True
            if far:
                d2[a, b] = np.inf
                continue
            for r in range(d):
                for c in range(d):
                    S[r, c] = cov_a[a, r, c] + cov_b[b, r, c]
            d2[a, b], logdet[a, b] = _spd_quadratic(S, diff, L, sol, lu, piv)


@_jit
def _gate_distances4(mean_a, cov_a, na, mean_b, cov_b, limit, d2, logdet, S, L, sol, lu, piv, diff):
    """:func:`_gate_distances` for 4-dimensional states, with the bounds on scalars: the first
    coordinate's, the position block's, then each velocity's (the loops over a run-time
    dimension do not unroll)."""
    nb = mean_b.shape[0]
    for a in range(na):
        xa0 = mean_a[a, 0]
        xa1 = mean_a[a, 1]
        xa2 = mean_a[a, 2]
        xa3 = mean_a[a, 3]
        pa00 = cov_a[a, 0, 0]
        for b in range(nb):
            d0 = xa0 - mean_b[b, 0]
            s00 = pa00 + cov_b[b, 0, 0]
            if d0 * d0 > limit * s00:
                d2[a, b] = np.inf
                continue
            d1 = xa1 - mean_b[b, 1]
            s11 = cov_a[a, 1, 1] + cov_b[b, 1, 1]
            s01 = cov_a[a, 0, 1] + cov_b[b, 0, 1]
            det = s00 * s11 - s01 * s01
            if det > 0.0 and (s11 * d0 * d0 - 2.0 * s01 * d0 * d1 + s00 * d1 * d1) > limit * det:
                d2[a, b] = np.inf
                continue
            e2 = xa2 - mean_b[b, 2]
            e3 = xa3 - mean_b[b, 3]
            if (e2 * e2 > limit * (cov_a[a, 2, 2] + cov_b[b, 2, 2])
                    or e3 * e3 > limit * (cov_a[a, 3, 3] + cov_b[b, 3, 3])):
                d2[a, b] = np.inf
                continue
            ok, q, ld = _quad4_pair(cov_a, a, cov_b, b, d0, d1, e2, e3)
            if ok:
                d2[a, b] = q
                logdet[a, b] = ld
                continue
            for r in range(4):
                for c in range(4):
                    S[r, c] = cov_a[a, r, c] + cov_b[b, r, c]
            diff[0] = d0
            diff[1] = d1
            diff[2] = e2
            diff[3] = e3
            d2[a, b], logdet[a, b] = _spd_quadratic(S, diff, L, sol, lu, piv)


@_jit
def _root(parent, x):
    """Root of ``x`` in the union-find forest ``parent`` (halving the path on the way)."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@_jit
def _gated_pairs(mean_a, cov_a, na, mean_b, cov_b, gate, ia, ib):
    """:func:`tracker_node.association.gated_assignment` of rows ``[:na]`` of ``a`` against ``b``.

    Writes the matched indices into ``ia`` and ``ib`` (ordered by ``ia``) and returns their
    number. The same decisions as the reference: a pair is admissible when
    ``d^2 = (m_a - m_b)^T (P_a + P_b)^{-1} (m_a - m_b) <= gate``; admissible pairs that already
    form a matching are the answer; otherwise the contested block is solved by the shortest
    augmenting path on ``d^2 + ln |P_a + P_b|``, shifted to be >= 0 on admissible pairs, with the
    pairs outside the gate at a cost no sum of admissible costs reaches, one connected component
    of the admissible pairs at a time (rows and columns ascending in each, as the reference's
    block). The components come from the list of admissible pairs (tens, against hundreds of
    pairs in the block), by union-find.
    """
    nb = mean_b.shape[0]
    if na == 0 or nb == 0:
        return 0
    d = mean_b.shape[1]
    d2 = np.empty((na, nb))
    logdet = np.empty((na, nb))
    S = np.empty((d, d))
    lu = np.empty((d, d))
    piv = np.empty(d, dtype=np.intp)
    diff = np.empty(d)
    sol = np.empty(d)
    L = np.empty((d, d))
    limit = _GATE_SLACK * gate
    if d == 4:
        _gate_distances4(mean_a, cov_a, na, mean_b, cov_b, limit, d2, logdet, S, L, sol, lu, piv, diff)
    else:
        _gate_distances(mean_a, cov_a, na, mean_b, cov_b, limit, d2, logdet, S, L, sol, lu, piv, diff)
    # the admissible pairs, row-major
    n_edge = 0
    for a in range(na):
        for b in range(nb):
            if d2[a, b] <= gate:
                n_edge += 1
    ea = np.empty(n_edge, dtype=np.intp)
    eb = np.empty(n_edge, dtype=np.intp)
    per_row = np.zeros(na, dtype=np.intp)
    per_col = np.zeros(nb, dtype=np.intp)
    k = 0
    for a in range(na):
        for b in range(nb):
            if d2[a, b] <= gate:
                ea[k] = a
                eb[k] = b
                per_row[a] += 1
                per_col[b] += 1
                k += 1
    contested = False
    for a in range(na):
        if per_row[a] > 1:
            contested = True
    for b in range(nb):
        if per_col[b] > 1:
            contested = True
    if not contested:
        for k in range(n_edge):
            ia[k] = ea[k]
            ib[k] = eb[k]
        return n_edge
    # rows and columns with an admissible pair, numbered 0..nr-1 and 0..nc-1 in ascending order
    row_of = np.full(na, -1, dtype=np.intp)
    col_of_b = np.full(nb, -1, dtype=np.intp)
    nr = 0
    for a in range(na):
        if per_row[a] > 0:
            row_of[a] = nr
            nr += 1
    nc = 0
    for b in range(nb):
        if per_col[b] > 0:
            col_of_b[b] = nc
            nc += 1
    lo = np.inf
    for k in range(n_edge):
        v = d2[ea[k], eb[k]] + logdet[ea[k], eb[k]]
        if v < lo:
            lo = v
    hi = -np.inf
    cost = np.empty(n_edge)
    for k in range(n_edge):
        cost[k] = (d2[ea[k], eb[k]] + logdet[ea[k], eb[k]]) - lo
        if cost[k] > hi:
            hi = cost[k]
    big = (hi + 1.0) * (min(nr, nc) + 1.0)
    # the assignment separates over the connected components of the admissible pairs (the most
    # admissible pairs, then the least cost, are sums over components): each is solved alone.
    # Nodes: rows 0..nr-1, then columns nr..nr+nc-1.
    parent = np.arange(nr + nc)
    for k in range(n_edge):
        x = _root(parent, row_of[ea[k]])
        y = _root(parent, nr + col_of_b[eb[k]])
        if x < y:
            parent[y] = x
        elif y < x:
            parent[x] = y
    label = np.full(nr + nc, -1, dtype=np.intp)
    n_comp = 0
    for v in range(nr + nc):
        top = _root(parent, v)
        if label[top] < 0:
            label[top] = n_comp
            n_comp += 1
        label[v] = label[top]
    # each component's rows, columns and pairs, ascending (stable counting sorts); pos: a
    # row's or column's index inside its component
    r_start = np.zeros(n_comp + 1, dtype=np.intp)
    c_start = np.zeros(n_comp + 1, dtype=np.intp)
    e_start = np.zeros(n_comp + 1, dtype=np.intp)
    for r in range(nr):
        r_start[label[r] + 1] += 1
    for c in range(nc):
        c_start[label[nr + c] + 1] += 1
    for k in range(n_edge):
        e_start[label[row_of[ea[k]]] + 1] += 1
    for q in range(n_comp):
        r_start[q + 1] += r_start[q]
        c_start[q + 1] += c_start[q]
        e_start[q + 1] += e_start[q]
    rr = np.empty(nr, dtype=np.intp)
    cc = np.empty(nc, dtype=np.intp)
    ee = np.empty(n_edge, dtype=np.intp)
    pos = np.empty(nr + nc, dtype=np.intp)
    fill = r_start[:n_comp].copy()
    for r in range(nr):
        q = label[r]
        pos[r] = fill[q] - r_start[q]
        rr[fill[q]] = r
        fill[q] += 1
    fill = c_start[:n_comp].copy()
    for c in range(nc):
        q = label[nr + c]
        pos[nr + c] = fill[q] - c_start[q]
        cc[fill[q]] = c
        fill[q] += 1
    fill = e_start[:n_comp].copy()
    for k in range(n_edge):
        q = label[row_of[ea[k]]]
        ee[fill[q]] = k
        fill[q] += 1
    rows = np.flatnonzero(per_row)
    cols = np.flatnonzero(per_col)
    col_of = np.full(nr, -1, dtype=np.intp)
    # one workspace for every component's assignment (a block is at most max(nr, nc) square)
    big_n = max(nr, nc)
    sub = np.empty((big_n, big_n))
    w_u = np.empty(big_n)
    w_v = np.empty(big_n)
    w_c4r = np.empty(big_n, dtype=np.intp)
    w_r4c = np.empty(big_n, dtype=np.intp)
    w_short = np.empty(big_n)
    w_path = np.empty(big_n, dtype=np.intp)
    w_done = np.empty(big_n, dtype=np.bool_)
    w_seen = np.empty(big_n + 1, dtype=np.intp)
    for q in range(n_comp):
        kr = r_start[q + 1] - r_start[q]
        kc = c_start[q + 1] - c_start[q]
        r0 = r_start[q]
        c0 = c_start[q]
        if kr == 1 and kc == 1:
            col_of[rr[r0]] = cc[c0]
            continue
        # rows of the block are the component's rows, or its columns when it has more rows
        transpose = kr > kc
        if transpose:
            sub[:kc, :kr] = big
        else:
            sub[:kr, :kc] = big
        for t in range(e_start[q], e_start[q + 1]):
            k = ee[t]
            i = pos[row_of[ea[k]]]
            j = pos[nr + col_of_b[eb[k]]]
            if transpose:
                sub[j, i] = cost[k]
            else:
                sub[i, j] = cost[k]
        # an entry below big is an admissible pair (those cost at most hi)
        if not transpose:
            _augment_into(sub, kr, kc, w_u, w_v, w_c4r, w_r4c, w_short, w_path, w_done, w_seen)
            for i in range(kr):
                if sub[i, w_c4r[i]] < big:
                    col_of[rr[r0 + i]] = cc[c0 + w_c4r[i]]
        else:
            _augment_into(sub, kc, kr, w_u, w_v, w_c4r, w_r4c, w_short, w_path, w_done, w_seen)
            for j in range(kc):
                if sub[j, w_c4r[j]] < big:
                    col_of[rr[r0 + w_c4r[j]]] = cc[c0 + j]
    count = 0
    for r in range(nr):
        if col_of[r] >= 0:
            ia[count] = rows[r]
            ib[count] = cols[col_of[r]]
            count += 1
    return count


@_kernel(f'Tuple((intp[::1], intp[::1]))({_F2}, {_F3}, {_F2}, {_F3}, float64)')
def gated_assignment(mean_a, cov_a, mean_b, cov_b, gate):
    """:func:`tracker_node.association.gated_assignment` (see :func:`_gated_pairs`)."""
    na = mean_a.shape[0]
    size = min(na, mean_b.shape[0])
    ia = np.empty(size, dtype=np.intp)
    ib = np.empty(size, dtype=np.intp)
    count = _gated_pairs(mean_a, cov_a, na, mean_b, cov_b, gate, ia, ib)
    return ia[:count].copy(), ib[:count].copy()


@_jit
def _active_sources(offset, weights):
    """Indices of the sources a fusion uses: a positive weight (not NaN) and at least one component."""
    keep = np.empty(weights.shape[0], dtype=np.intp)
    k = 0
    for j in range(weights.shape[0]):
        if weights[j] > 0.0 and offset[j + 2] > offset[j + 1]:
            keep[k] = j
            k += 1
    return keep[:k]


@_jit
def _unmatched(ib, count, size):
    """The indices ``0 .. size - 1`` not among ``ib[:count]``, ascending."""
    hit = np.zeros(size, dtype=np.bool_)
    for k in range(count):
        hit[ib[k]] = True
    out = np.empty(size - count, dtype=np.intp)
    k = 0
    for i in range(size):
        if not hit[i]:
            out[k] = i
            k += 1
    return out


@_jit
def _gmf_refresh(rows_end, dirty, lam, acc, ref, eta, mean, cov, inv):
    """Mean and covariance of the stale groups below ``rows_end`` (:meth:`GMFRule.current`)."""
    d = mean.shape[1]
    for g in range(rows_end):
        if not dirty[g]:
            continue
        _spd_inverse_at(lam, g, inv, 0)
        for a in range(d):
            s = 0.0
            for b in range(d):
                cov[g, a, b] = acc[g] * inv[0, a, b]
                s += inv[0, a, b] * eta[g, b]
            mean[g, a] = ref[g, a] + s
        dirty[g] = False


@_kernel(f'{_MIXTURE}({_F1}, {_F2}, {_F3}, float64, intp[::1], {_F1}, float64)')
def gmf_fusion(alpha, mu, P, own_weight, offset, weights, gate):
    r"""One GMF fusion of a robot's T-GCs with its neighbours': :meth:`tracker_node.gmf.GMFRule.fuse`.

    ``alpha``, ``mu``, ``P`` stack the own T-GCs (rows ``offset[0]:offset[1]``) and then each
    neighbour's (rows ``offset[j + 1]:offset[j + 2]``, fusion weight ``weights[j]``, ascending
    neighbour id). Sequential fusion with the GMF group sums of :class:`~tracker_node.gmf.GMFRule`:
    ``Lambda = sum_j w_j P_j^{-1}``, ``eta = sum_j w_j P_j^{-1} (mu_j - r)``,
    ``c = sum_j w_j (ln alpha_j - 1/2 ln |P_j| - 1/2 (mu_j - r)^T P_j^{-1} (mu_j - r))``, then
    ``P = acc Lambda^{-1}``, ``mu = r + Lambda^{-1} eta`` and
    ``ln alpha = c / acc - 1/2 ln |Omega| + 1/2 (mu - r)^T Omega (mu - r)`` with
    ``Omega = Lambda / acc`` (``eqn: GMF covariance rule``, ``eqn: GMF state rule``,
    ``eqn: GMF coeff rule``). Returns one component per group: own first, then new groups in order.
    """
    return _gmf_fusion(alpha, mu, P, own_weight, offset, weights, gate)


@_jit
def _gmf_fusion(alpha, mu, P, own_weight, offset, weights, gate):
    """:func:`gmf_fusion` (the body, callable from other kernels)."""
    total, d = mu.shape
    m = offset[1]
    active = _active_sources(offset, weights)
    lu = np.empty((d, d))
    piv = np.empty(d, dtype=np.intp)
    inv = np.empty((1, d, d))
    # per component: P^{-1} and its share of c per unit weight, ln alpha - 1/2 ln |P|
    src_lam = np.empty((total, d, d))
    src_base = np.empty(total)
    used = np.zeros(total, dtype=np.bool_)
    used[:m] = True
    for k in range(active.shape[0]):
        used[offset[active[k] + 1]:offset[active[k] + 2]] = True
    L = np.empty((d, d))
    for g in range(total):
        if used[g]:
            src_base[g] = np.log(alpha[g]) - 0.5 * _spd_inverse_at(P, g, src_lam, g)
    g_alpha = np.empty(total)
    g_mean = np.empty((total, d))
    g_cov = np.empty((total, d, d))
    ref = np.empty((total, d))
    acc = np.empty(total)
    count = np.ones(total, dtype=np.intp)
    lam = np.empty((total, d, d))
    eta = np.zeros((total, d))
    c = np.empty(total)
    dirty = np.zeros(total, dtype=np.bool_)
    for g in range(m):
        g_alpha[g] = alpha[g]
        acc[g] = own_weight
        c[g] = own_weight * src_base[g]
        for a in range(d):
            g_mean[g, a] = mu[g, a]
            ref[g, a] = mu[g, a]
            for b in range(d):
                g_cov[g, a, b] = P[g, a, b]
                lam[g, a, b] = src_lam[g, a, b] * own_weight
    size = m
    ia = np.empty(total, dtype=np.intp)
    ib = np.empty(total, dtype=np.intp)
    dm = np.empty(d)
    lam_dm = np.empty(d)
    for k in range(active.shape[0]):
        j = active[k]
        w = weights[j]
        lo, hi = offset[j + 1], offset[j + 2]
        _gmf_refresh(size, dirty, lam, acc, ref, eta, g_mean, g_cov, inv)
        nm = _gated_pairs(g_mean, g_cov, size, mu[lo:hi], P[lo:hi], gate, ia, ib)
        for t in range(nm):
            row = ia[t]
            g = lo + ib[t]
            for a in range(d):
                dm[a] = mu[g, a] - ref[row, a]
            quad = 0.0
            for a in range(d):
                s = 0.0
                for b in range(d):
                    s += src_lam[g, a, b] * dm[b]
                lam_dm[a] = s
                quad += dm[a] * s
            for a in range(d):
                for b in range(d):
                    lam[row, a, b] += w * src_lam[g, a, b]
                eta[row, a] += w * lam_dm[a]
            c[row] += w * (src_base[g] - 0.5 * quad)
            acc[row] += w
            count[row] += 1
            dirty[row] = True
        rest = _unmatched(ib, nm, hi - lo)
        for t in range(rest.shape[0]):
            g = lo + rest[t]
            g_alpha[size] = alpha[g]
            acc[size] = w
            c[size] = w * src_base[g]
            for a in range(d):
                g_mean[size, a] = mu[g, a]
                ref[size, a] = mu[g, a]
                for b in range(d):
                    g_cov[size, a, b] = P[g, a, b]
                    lam[size, a, b] = src_lam[g, a, b] * w
            size += 1
    _gmf_refresh(size, dirty, lam, acc, ref, eta, g_mean, g_cov, inv)
    omega = np.empty((d, d))
    for g in range(size):
        if count[g] < 2:
            continue
        for a in range(d):
            for b in range(d):
                omega[a, b] = lam[g, a, b] / acc[g]
        quad = 0.0
        for a in range(d):
            s = 0.0
            for b in range(d):
                s += omega[a, b] * (g_mean[g, b] - ref[g, b])
            quad += (g_mean[g, a] - ref[g, a]) * s
        ok = False
        ld = 0.0
        if d == 4:
            ok, l00, l10, l20, l30, l11, l21, l31, l22, l32, l33, r0, r1, r2, r3 = _cholesky4(omega)
            ld = 2.0 * _log_diag4(l00, l11, l22, l33)
        if not ok:
            ld = _spd_logdet(omega, L, lu, piv)
        g_alpha[g] = np.exp(c[g] / acc[g] - 0.5 * ld + 0.5 * quad)
    return g_alpha[:size].copy(), g_mean[:size].copy(), g_cov[:size].copy()


@_jit
def _amf_current(size, wa, wam, wm, wp, w, mean, cov):
    """Means and covariances of the groups below ``size`` (:meth:`AMFRule.current`)."""
    d = mean.shape[1]
    for g in range(size):
        for a in range(d):
            mean[g, a] = wam[g, a] / wa[g] if wa[g] > 0.0 else wm[g, a] / w[g]
            for b in range(d):
                cov[g, a, b] = wp[g, a, b] / w[g]
        for a in range(d):
            for b in range(a + 1, d):
                v = 0.5 * (cov[g, a, b] + cov[g, b, a])
                cov[g, a, b] = v
                cov[g, b, a] = v


@_kernel(f'{_MIXTURE}({_F1}, {_F2}, {_F3}, float64, intp[::1], {_F1}, float64)')
def amf_fusion(alpha, mu, P, own_weight, offset, weights, gate):
    r"""One AMF fusion of a robot's T-GCs with its neighbours': :meth:`tracker_node.amf.AMFRule.fuse`.

    The inputs as :func:`gmf_fusion`. Each group keeps ``sum w alpha``, ``sum w alpha mu``,
    ``sum w mu``, ``sum w P`` and ``sum w`` and is reduced with the rules of
    :func:`tracker_node.amf.amf_reduce` (``eqn: AMF weight rule``, ``eqn: AMF state rule``,
    ``eqn: AMF covariance rule``).
    """
    return _amf_fusion(alpha, mu, P, own_weight, offset, weights, gate)


@_jit
def _amf_fusion(alpha, mu, P, own_weight, offset, weights, gate):
    """:func:`amf_fusion` (the body, callable from other kernels)."""
    total, d = mu.shape
    m = offset[1]
    active = _active_sources(offset, weights)
    wa = np.empty(total)
    wam = np.empty((total, d))
    wm = np.empty((total, d))
    wp = np.empty((total, d, d))
    wsum = np.empty(total)
    for g in range(m):
        wa[g] = own_weight * alpha[g]
        wsum[g] = own_weight
        for a in range(d):
            wam[g, a] = own_weight * alpha[g] * mu[g, a]
            wm[g, a] = own_weight * mu[g, a]
            for b in range(d):
                wp[g, a, b] = own_weight * P[g, a, b]
    mean = np.empty((total, d))
    cov = np.empty((total, d, d))
    ia = np.empty(total, dtype=np.intp)
    ib = np.empty(total, dtype=np.intp)
    size = m
    for k in range(active.shape[0]):
        j = active[k]
        w = weights[j]
        lo, hi = offset[j + 1], offset[j + 2]
        _amf_current(size, wa, wam, wm, wp, wsum, mean, cov)
        nm = _gated_pairs(mean, cov, size, mu[lo:hi], P[lo:hi], gate, ia, ib)
        for t in range(nm):
            row = ia[t]
            g = lo + ib[t]
            wa[row] += w * alpha[g]
            wsum[row] += w
            for a in range(d):
                wam[row, a] += w * alpha[g] * mu[g, a]
                wm[row, a] += w * mu[g, a]
                for b in range(d):
                    wp[row, a, b] += w * P[g, a, b]
        rest = _unmatched(ib, nm, hi - lo)
        for t in range(rest.shape[0]):
            g = lo + rest[t]
            wa[size] = w * alpha[g]
            wsum[size] = w
            for a in range(d):
                wam[size, a] = w * alpha[g] * mu[g, a]
                wm[size, a] = w * mu[g, a]
                for b in range(d):
                    wp[size, a, b] = w * P[g, a, b]
            size += 1
    _amf_current(size, wa, wam, wm, wp, wsum, mean, cov)
    return wa[:size].copy(), mean[:size].copy(), cov[:size].copy()

@_jit
def _rank_rule(w, eligible):
    """:func:`tracker_node.tgc.select_tgc_indices`: the ``floor(W + 1/2)`` heaviest eligible
    components (``W`` their total weight), heaviest first, ties by index."""
    m = w.shape[0]
    idx = np.empty(m, dtype=np.intp)
    n = 0
    total = 0.0
    for i in range(m):
        if eligible[i]:
            idx[n] = i
            total += w[i]
            n += 1
    if not (np.isfinite(total) and total >= 0.0):
        raise ValueError('total_weight: must be finite and >= 0')
    count = min(int(np.floor(total + 0.5)), n)
    neg = np.empty(n)
    for k in range(n):
        neg[k] = -w[idx[k]]
    order = _argsort(neg)
    out = np.empty(count, dtype=np.intp)
    for k in range(count):
        out[k] = idx[order[k]]
    return out


@_kernel(f'Tuple(({_F1}, {_F2}, {_F3}, boolean[::1], intp[::1]))({_F1}, {_F2}, {_F3}, boolean[::1], '
         f'intp[::1], {_F1}, {_F2}, {_F3}, float64, float64, intp, float64)')
def fusion_reduce(w, mu, P, detected, tgc, fw, fmu, fP, prune_threshold, merge_threshold, max_components,
                  cardinality):
    """The end of a consensus round (:meth:`tracker_node.tracker.Tracker.fuse`, steps 4 and 5).

    The PHD ``(w, mu, P)`` with its detected flags and T-GC indices ``tgc`` becomes its detected
    non-T-GC components followed by the fused T-GCs ``(fw, fmu, fP)``, reduced by
    :func:`reduce_parts` (the undetected part passed through), rescaled to total weight
    ``cardinality`` (``alpha_i <- alpha_i c / sum alpha``; unchanged if the total is 0), and its
    T-GCs re-selected by the rank rule on the detected part. Returns the new weights, means,
    covariances, detected flags and T-GC indices.
    """
    return _fusion_reduce(w, mu, P, detected, tgc, fw, fmu, fP, prune_threshold, merge_threshold,
                          max_components, cardinality)


@_jit
def _fusion_reduce(w, mu, P, detected, tgc, fw, fmu, fP, prune_threshold, merge_threshold, max_components,
                   cardinality):
    """:func:`fusion_reduce` (the body, callable from other kernels)."""
    m, d = mu.shape
    is_tgc = np.zeros(m, dtype=np.bool_)
    for k in range(tgc.shape[0]):
        is_tgc[tgc[k]] = True
    n_other = 0
    n_und = 0
    for i in range(m):
        if not detected[i]:
            n_und += 1
        elif not is_tgc[i]:
            n_other += 1
    nf = fw.shape[0]
    dw = np.empty(n_other + nf)
    dmu = np.empty((n_other + nf, d))
    dP = np.empty((n_other + nf, d, d))
    uw = np.empty(n_und)
    umu = np.empty((n_und, d))
    uP = np.empty((n_und, d, d))
    ko = 0
    ku = 0
    for i in range(m):
        if not detected[i]:
            _put(w, mu, P, i, uw, umu, uP, ku)
            ku += 1
        elif not is_tgc[i]:
            _put(w, mu, P, i, dw, dmu, dP, ko)
            ko += 1
    for k in range(nf):
        _put(fw, fmu, fP, k, dw, dmu, dP, n_other + k)
    rw, rmu, rP, flags = reduce_parts(dw, dmu, dP, uw, umu, uP, prune_threshold, merge_threshold,
                                      max_components, False)
    total = 0.0
    for i in range(rw.shape[0]):
        total += rw[i]
    if total > 0.0:
        scale = cardinality / total
        for i in range(rw.shape[0]):
            rw[i] *= scale
    return rw, rmu, rP, flags, _rank_rule(rw, flags)


#: Codes of the rules :func:`fusion_round` runs, by the name of their kernel (``FusionRule.compiled_kernel``).
ROUND_RULES = {'gmf_fusion': 0, 'amf_fusion': 1}


@_kernel(f'Tuple(({_F1}, {_F2}, {_F3}, boolean[::1], intp[::1]))(intp, {_F1}, {_F2}, {_F3}, boolean[::1], '
         f'intp[::1], {_F1}, {_F2}, {_F3}, intp[::1], {_F1}, float64, float64, float64, float64, intp, float64)')
def fusion_round(rule, w, mu, P, detected, tgc, nw, nmu, nP, n_offset, weights, own_weight, gate,
                 prune_threshold, merge_threshold, max_components, cardinality):
    """Steps 2, 4 and 5 of a consensus round (:meth:`tracker_node.tracker.Tracker.fuse`) in one call.

    The own T-GCs are rows ``tgc`` of the PHD ``(w, mu, P)``; the neighbours' T-GCs are stacked
    in ``(nw, nmu, nP)``, neighbour ``j``'s in rows ``n_offset[j]:n_offset[j + 1]`` with fusion
    weight ``weights[j]`` (ascending neighbour id). They are fused by the rule of code ``rule``
    (:data:`ROUND_RULES`: :func:`gmf_fusion` or :func:`amf_fusion`), then the round ends as
    :func:`fusion_reduce`. Returns what :func:`fusion_reduce` returns.
    """
    return _fusion_round(rule, w, mu, P, detected, tgc, nw, nmu, nP, n_offset, weights, own_weight, gate,
                         prune_threshold, merge_threshold, max_components, cardinality)


@_jit
def _fusion_round(rule, w, mu, P, detected, tgc, nw, nmu, nP, n_offset, weights, own_weight, gate,
                  prune_threshold, merge_threshold, max_components, cardinality):
    """:func:`fusion_round` (the body, callable from other kernels)."""
    m_own = tgc.shape[0]
    total = m_own + nw.shape[0]
    d = mu.shape[1]
    alpha = np.empty(total)
    smu = np.empty((total, d))
    sP = np.empty((total, d, d))
    for k in range(m_own):
        _put(w, mu, P, tgc[k], alpha, smu, sP, k)
    for k in range(nw.shape[0]):
        _put(nw, nmu, nP, k, alpha, smu, sP, m_own + k)
    offset = np.empty(n_offset.shape[0] + 1, dtype=np.intp)
    offset[0] = 0
    for j in range(n_offset.shape[0]):
        offset[j + 1] = m_own + n_offset[j]
    if rule == 0:
        fw, fmu, fP = _gmf_fusion(alpha, smu, sP, own_weight, offset, weights, gate)
    elif rule == 1:
        fw, fmu, fP = _amf_fusion(alpha, smu, sP, own_weight, offset, weights, gate)
    else:
        raise ValueError('rule: unknown fusion rule code')
    return _fusion_reduce(w, mu, P, detected, tgc, fw, fmu, fP, prune_threshold, merge_threshold,
                          max_components, cardinality)


@_jit
def _rescale_select(w, detected, cardinality):
    """:func:`rescale_select` (the body, callable from other kernels)."""
    if not (np.isfinite(cardinality) and cardinality >= 0.0):
        raise ValueError('cardinality: must be finite and >= 0')
    out = w.copy()
    total = 0.0
    for i in range(w.shape[0]):
        total += w[i]
    if total > 0.0:
        scale = cardinality / total
        for i in range(out.shape[0]):
            out[i] *= scale
    return out, _rank_rule(out, detected)


@_kernel(f'Tuple(({_F1}, intp[::1]))({_F1}, boolean[::1], float64)')
def rescale_select(w, detected, cardinality):
    """A consensus round without neighbour T-GCs: the rescaling and the rank rule.

    The weights ``w`` become ``w_i c / sum w`` (``c = cardinality``; unchanged if the total is
    0), as :func:`tracker_node.consensus.rescale`, and the T-GCs are re-selected on the detected
    part, as :func:`fusion_reduce`. Returns the new weights and T-GC indices.
    """
    return _rescale_select(w, detected, cardinality)


@_kernel(f'void(intp, intp[::1], {_F2}, {_F3}, {_F4}, boolean[:, ::1], intp[::1], intp[:, ::1], intp[::1], {_F1}, '
         f'intp[::1], intp[::1], {_F1}, float64, float64, float64, intp, '
         f'{_F2}, {_F3}, {_F4}, boolean[:, ::1], intp[::1], intp[:, ::1], intp[::1], {_F1})')
def team_round(rule, robots, W, MU, P, DET, CNT, TGC, TCNT, CARD, row_ptr, row_idx, row_w,
               gate, prune_threshold, merge_threshold, max_components,
               oW, oMU, oP, oDET, oCNT, oTGC, oTCNT, oCARD):
    r"""One consensus round of the robots ``robots`` of a team, each as :func:`fusion_round`.

    The team's state is stacked by slot ``s`` (robots in ascending id): slot ``s`` holds
    ``CNT[s]`` components ``W[s, :CNT[s]]``, ``MU[s, :CNT[s]]``, ``P[s, :CNT[s]]`` with detected
    flags ``DET[s, :CNT[s]]``, T-GC indices ``TGC[s, :TCNT[s]]`` and cardinality ``CARD[s]``.
    Slot ``s``'s row of the fusion weights, restricted to itself and the neighbours heard this
    round and renormalised, is ``row_w[row_ptr[s]:row_ptr[s + 1]]`` over the slots
    ``row_idx[row_ptr[s]:row_ptr[s + 1]]`` (ascending). A slot's round reads the state before
    the round only and writes its own row of the outputs ``o*``, so blocks of slots can run on
    threads at once. Each slot's new cardinality is
    :math:`c_s = \sum_j A_{sj} c_j` (``eqn: consnss crdinlty updte``, summed in row order as
    :func:`tracker_node.consensus.local_consensus`); its neighbours' T-GCs, stacked in row
    order, go to :func:`fusion_round`, or, if there are none, the round is
    :func:`rescale_select`.
    """
    d = MU.shape[2]
    cap = oW.shape[1]
    for q in range(robots.shape[0]):
        s = robots[q]
        lo = row_ptr[s]
        hi = row_ptr[s + 1]
        card = 0.0
        own_weight = 0.0
        n_nb = 0
        n_tgc = 0
        for k in range(lo, hi):
            j = row_idx[k]
            card += row_w[k] * CARD[j]
            if j == s:
                own_weight = row_w[k]
            else:
                n_nb += 1
                n_tgc += TCNT[j]
        m = CNT[s]
        w = W[s, :m].copy()
        mu = MU[s, :m].copy()
        Ps = P[s, :m].copy()
        det = DET[s, :m].copy()
        if n_tgc == 0:
            rw, rt = _rescale_select(w, det, card)
            rmu, rP, rdet = mu, Ps, det
        else:
            if not (np.isfinite(card) and card >= 0.0):
                raise ValueError('cardinality: must be finite and >= 0')
            nw = np.empty(n_tgc)
            nmu = np.empty((n_tgc, d))
            nP = np.empty((n_tgc, d, d))
            n_offset = np.empty(n_nb + 1, dtype=np.intp)
            weights = np.empty(n_nb)
            n_offset[0] = 0
            b = 0
            r = 0
            for k in range(lo, hi):
                j = row_idx[k]
                if j == s:
                    continue
                weights[b] = row_w[k]
                for t in range(TCNT[j]):
                    c = TGC[j, t]
                    nw[r] = W[j, c]
                    for a in range(d):
                        nmu[r, a] = MU[j, c, a]
                        for e in range(d):
                            nP[r, a, e] = P[j, c, a, e]
                    r += 1
                b += 1
                n_offset[b] = r
            rw, rmu, rP, rdet, rt = _fusion_round(rule, w, mu, Ps, det, TGC[s, :TCNT[s]].copy(), nw, nmu, nP,
                                                  n_offset, weights, own_weight, gate, prune_threshold,
                                                  merge_threshold, max_components, card)
        n = rw.shape[0]
        if n > cap or rt.shape[0] > cap:
            raise ValueError('team_round: more components than the outputs hold')
        oW[s, :n] = rw
        oMU[s, :n] = rmu
        oP[s, :n] = rP
        oDET[s, :n] = rdet
        oCNT[s] = n
        oTGC[s, :rt.shape[0]] = rt
        oTCNT[s] = rt.shape[0]
        oCARD[s] = card


def _compile_all() -> None:
    """Compile every public kernel for its signature, or load it from the cache, then freeze it.

    Frozen dispatchers never compile again: a call with other types raises TypeError instead of
    compiling inside a timed run.
    """
    with _scipy_hidden():
        for dispatcher, signature in _SIGNATURES:
            dispatcher.compile(signature)
            dispatcher.disable_compile()


_compile_all()


def as_f64(x: np.ndarray) -> np.ndarray:
    """``x`` as a writable C-contiguous float64 array (the kernels' one signature); no copy if it is."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


__all__ = ['gmphd_update', 'merge', 'cap', 'reduce_parts', 'update_reduce', 'augment_all_rows', 'gated_assignment',
           'gmf_fusion', 'amf_fusion', 'fusion_reduce', 'fusion_round', 'rescale_select',
           'team_round', 'ROUND_RULES', 'disc_coverage', 'i0e',
           'detection_probability', 'as_f64']
