"""Probability that a 2-D isotropic Gaussian lies in a disc (the FOV coverage of a component).

For ``x ~ N(m, sigma^2 I_2)`` and a disc of radius ``r`` around ``c``, ``||x - c|| / sigma`` is
Rice distributed with ``nu = ||m - c|| / sigma``, so

.. math::
    P(||x - c|| \\le r) = \\int_0^r \\frac{t}{\\sigma^2}
        \\exp\\Big(-\\frac{(t - \\rho)^2}{2\\sigma^2}\\Big)\\, I_0^{e}\\Big(\\frac{t\\rho}{\\sigma^2}\\Big)\\,dt,
    \\qquad \\rho = ||m - c||,

the non-central chi-square CDF with 2 degrees of freedom, ``1 - Q_1(rho / sigma, r / sigma)``
(Marcum Q), with ``I_0^e(z) = e^{-z} I_0(z)`` the exponentially scaled Bessel function. The
integrand is a bump of width ``sigma`` around ``t = rho``, so the integral is taken by
48-point Gauss-Legendre quadrature over ``[rho - 8 sigma, rho + 8 sigma]`` clipped to ``[0, r]`` (the
Rice density outside that window holds less than ``e^{-32}`` of the mass).

numpy only: ``scipy.special.chndtr`` gives the same values, but a tracker process does not load
scipy (its memory is paid once per robot). The compiled GM-PHD update evaluates the same
quadrature (:func:`tracker_node.kernels.disc_coverage`).
"""

from __future__ import annotations

import numpy as np

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(48)
#: Half-width of the integration window [standard deviations].
_WINDOW = 8.0
#: Below this argument ``I_0^e`` is summed as a power series, above it as the asymptotic series.
_SERIES_MAX = 20.0
_SERIES_TERMS = 36
_ASYMPTOTIC_TERMS = 25
_SERIES_K2 = np.arange(1, _SERIES_TERMS, dtype=float) ** 2
_K = np.arange(1, _ASYMPTOTIC_TERMS, dtype=float)
_ASYMPTOTIC_RATIO = (2.0 * _K - 1.0) ** 2 / (8.0 * _K)


def i0e(z: np.ndarray) -> np.ndarray:
    """Exponentially scaled modified Bessel function of order 0, ``e^{-z} I_0(z)``, for ``z >= 0``.

    ``z <= 20``: the power series ``I_0(z) = sum_k (z^2 / 4)^k / (k!)^2`` (all terms positive,
    36 terms reach machine precision at z = 20); ``z > 20``: the asymptotic expansion
    ``I_0^e(z) = (2 pi z)^{-1/2} sum_k a_k z^{-k}``, ``a_k = ((2k - 1)!!)^2 / (k! 8^k)``, whose
    first omitted term at z = 20 is below 1e-16 relative.

    Parameters
    ----------
    z : ndarray
        Arguments, ``>= 0``.

    Returns
    -------
    ndarray
        ``e^{-z} I_0(z)``, same shape as ``z``.
    """
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    small = z <= _SERIES_MAX
    zs = z[small]
    if zs.size:
        # term_k / term_{k-1} = (z^2 / 4) / k^2: all terms at once by a cumulative product
        ratios = (0.25 * zs * zs)[..., None] / _SERIES_K2
        out[small] = (1.0 + np.cumprod(ratios, axis=-1).sum(axis=-1)) * np.exp(-zs)
    zl = z[~small]
    if zl.size:
        # a_k / a_{k-1} = (2k - 1)^2 / (8k), times 1 / z
        ratios = _ASYMPTOTIC_RATIO / zl[..., None]
        out[~small] = (1.0 + np.cumprod(ratios, axis=-1).sum(axis=-1)) / np.sqrt(2.0 * np.pi * zl)
    return out


def disc_coverage(dist: np.ndarray, var: np.ndarray, radius: float) -> np.ndarray:
    """``P(||x - c|| <= radius)`` for ``x ~ N(m, var I_2)`` with ``||m - c|| = dist`` (see module).

    Parameters
    ----------
    dist : ndarray, shape (k,)
        Distances of the means from the disc centre (``>= 0``).
    var : ndarray, shape (k,)
        Isotropic variances (``> 0``).
    radius : float
        Disc radius (``> 0``).

    Returns
    -------
    ndarray, shape (k,)
        Probabilities in ``[0, 1]``.
    """
    dist = np.asarray(dist, dtype=float)
    sd = np.sqrt(np.asarray(var, dtype=float))
    lo = np.clip(dist - _WINDOW * sd, 0.0, radius)
    hi = np.clip(dist + _WINDOW * sd, 0.0, radius)
    half = 0.5 * (hi - lo)
    t = (lo + half)[:, None] + half[:, None] * _NODES[None, :]          # (k, nodes)
    s2 = (sd * sd)[:, None]
    rho = dist[:, None]
    density = t / s2 * np.exp(-0.5 * (t - rho) ** 2 / s2) * i0e(t * rho / s2)
    return np.clip(half * (density @ _WEIGHTS), 0.0, 1.0)


__all__ = ['i0e', 'disc_coverage']
