"""The CPU scheduling policy the orchestrator starts a process-per-node team under.

A process-per-node team is 33 Python processes and a few hundred Fast DDS threads that wake each
other for every packet. Under Linux's default policy (``SCHED_OTHER``) a thread that wakes up
preempts the one running, so every delivery to a neighbour is a context switch, and the
publisher's cache is cold when it runs again. Under ``SCHED_BATCH`` the scheduler does not
preempt on wake-up: the woken thread waits for the running one to block or use up its slice.
Nice values, priorities and CPU shares stay as they are; a lockstep team loses nothing, since
every step waits for the slowest node anyway.

Linux keeps the policy per thread, copies the calling thread's into a child at ``fork``, and
every thread a process starts inherits it, so a node started under :func:`spawning_under`
runs its interpreter and its DDS threads under the policy (the fork server's trackers too).
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from typing import Iterator, Optional

#: Names a run accepts (``TeamRun.cpu_policy``, ``--cpu-policy``): ``batch`` (no wake-up
#: preemption) or ``normal`` (the system's default policy).
POLICIES = ('batch', 'normal')


def check_policy(name: str) -> str:
    """``name`` if it is one of :data:`POLICIES`.

    Raises
    ------
    ValueError
        Naming ``cpu_policy`` and the value otherwise.
    """
    if name not in POLICIES:
        raise ValueError(f'cpu_policy: expected one of {POLICIES}, got {name!r}')
    return name


def policy_value(name: str) -> Optional[int]:
    """The ``os.SCHED_*`` constant of ``name``; None where the platform has no such policy."""
    check_policy(name)
    return getattr(os, 'SCHED_BATCH' if name == 'batch' else 'SCHED_OTHER', None)


def policy_name(pid: int = 0) -> Optional[str]:
    """The :data:`POLICIES` name of the policy of thread or process ``pid`` (0: the calling thread);
    None for another policy, a process that is gone, or a platform without policies."""
    if not hasattr(os, 'sched_getscheduler'):
        return None
    try:
        value = os.sched_getscheduler(pid)
    except OSError:
        return None
    return next((n for n in POLICIES if policy_value(n) == value), None)


@contextmanager
def spawning_under(name: Optional[str]) -> Iterator[bool]:
    """Run the block with the calling thread under policy ``name``, then restore its own.

    Processes the block starts from this thread inherit the policy (module docstring). Yields
    whether the policy is in force: False for ``name`` None (the caller's policy is left alone),
    on a platform without the policy, or when the system refuses the change (a warning names
    the policy on stderr); the processes then start under the caller's policy, and the run goes
    on.

    Raises
    ------
    ValueError
        If ``name`` is neither None nor one of :data:`POLICIES`.
    """
    value = None if name is None else policy_value(name)
    if value is None or not hasattr(os, 'sched_setscheduler'):
        yield False
        return
    previous = os.sched_getscheduler(0)
    previous_param = os.sched_getparam(0)
    if previous == value:
        yield True
        return
    try:
        os.sched_setscheduler(0, value, os.sched_param(0))
    except OSError as exc:
        print(f'team: cpu_policy {name!r}: the system refused it ({exc.strerror or exc}); the nodes start '
              'under the current policy', file=sys.stderr)
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, previous, previous_param)
