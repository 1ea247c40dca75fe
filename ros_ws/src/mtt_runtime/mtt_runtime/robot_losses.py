"""The schedule of robot losses every node is given: the ``losses`` parameter.

A robot the scenario's ``failures`` schedule loses at step ``k`` takes no part in the team from
step ``k`` on. Every node gets the whole schedule as one string parameter, so none waits for a
robot that is gone and a lost robot's own node takes no scan of step ``k``; the orchestrator
writes it (:func:`losses_parameter`) and the nodes read it (:func:`losses_from_parameter`).
"""

from __future__ import annotations

import json
from typing import Dict, Sequence, Tuple


def losses_parameter(losses: Sequence[Tuple[int, int]]) -> str:
    """The nodes' ``losses`` parameter: JSON ``[[step, robot], ...]`` (``'[]'`` for none)."""
    return json.dumps([[int(k), int(r)] for k, r in losses])


def losses_from_parameter(text: str, n: int) -> Dict[int, int]:
    """``{robot: step}`` from a ``losses`` parameter: robot ``robot`` takes no part from ``step`` on.

    Raises
    ------
    ValueError
        Naming ``losses`` and the value: not JSON ``[[step, robot], ...]`` of integers, a step
        below 1, a robot outside ``0 .. n-1`` or lost twice.
    """
    try:
        data = json.loads(text or '[]')
    except ValueError:
        data = None
    ok = isinstance(data, list) and all(
        isinstance(e, list) and len(e) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in e)
        for e in data)
    if not ok:
        raise ValueError(f'losses: expected JSON [[step, robot], ...] of integers, got {text!r}')
    out: Dict[int, int] = {}
    for step, robot in data:
        if step < 1 or not 0 <= robot < n or robot in out:
            raise ValueError(f'losses: [{step}, {robot}] needs step >= 1 and a robot of 0..{n - 1} lost once, '
                             f'got {text!r}')
        out[robot] = step
    return out


__all__ = ['losses_parameter', 'losses_from_parameter']
