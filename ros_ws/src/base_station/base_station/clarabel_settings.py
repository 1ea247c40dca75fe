"""Clarabel's settings for every SDP of the base station, through its Python API or through cvxpy."""

from __future__ import annotations

from typing import Optional

import clarabel

#: Clarabel's merge of the chordal decomposition's cliques. Its default, ``'clique_graph'``, never
#: returns on some 30-robot graphs (Clarabel 0.11.1), before its first iteration and holding the
#: GIL, so no time limit or thread can stop it; ``'none'`` keeps the decomposition unmerged.
CHORDAL_MERGE_METHOD = 'none'

_DEFAULTS = clarabel.DefaultSettings()
#: The names of Clarabel's settings (the attributes of ``clarabel.DefaultSettings``).
SETTING_NAMES = tuple(a for a in dir(_DEFAULTS) if not a.startswith('_') and not callable(getattr(_DEFAULTS, a)))


def solver_settings() -> 'clarabel.DefaultSettings':
    """Clarabel's settings of every fixed-graph SDP: its defaults, quiet, cliques not merged (:data:`CHORDAL_MERGE_METHOD`)."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.chordal_decomposition_merge_method = CHORDAL_MERGE_METHOD
    return settings


def with_overrides(settings: 'clarabel.DefaultSettings', overrides: dict) -> 'clarabel.DefaultSettings':
    """A copy of ``settings`` with the settings named in ``overrides`` replaced (``settings`` is unchanged).

    Raises
    ------
    ValueError
        If ``overrides`` names a setting Clarabel does not have.
    """
    unknown = sorted(set(overrides) - set(SETTING_NAMES))
    if unknown:
        raise ValueError(f'overrides: unknown Clarabel settings {unknown}')
    copy = clarabel.DefaultSettings()
    for name in SETTING_NAMES:
        setattr(copy, name, getattr(settings, name))
    for name, value in overrides.items():
        setattr(copy, name, value)
    return copy


def cvxpy_options(time_limit_s: Optional[float] = None, tol: Optional[float] = None) -> dict:
    """Keyword arguments of ``cvxpy.Problem.solve(solver=cvxpy.CLARABEL, ...)`` with the same clique merge.

    Parameters
    ----------
    time_limit_s : float, optional
        Clarabel's time limit [s] (at least 1 ms).
    tol : float, optional
        Clarabel's gap and feasibility tolerances (default its own, 1e-8).
    """
    opts = {'chordal_decomposition_merge_method': CHORDAL_MERGE_METHOD}
    if time_limit_s is not None:
        opts['time_limit'] = max(float(time_limit_s), 1e-3)
    if tol is not None:
        opts.update(tol_gap_abs=float(tol), tol_gap_rel=float(tol), tol_feas=float(tol))
    return opts


__all__ = ['CHORDAL_MERGE_METHOD', 'SETTING_NAMES', 'cvxpy_options', 'solver_settings', 'with_overrides']
