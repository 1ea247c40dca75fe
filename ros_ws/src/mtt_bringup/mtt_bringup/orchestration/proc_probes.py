"""What ``/proc`` tells about other processes: their threads' states, their signal handlers, their maps.

Every probe returns an empty or negative answer, never raises, for a process that is gone or
whose files this user may not read.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import List, Optional, Set


def thread_states(pid: int) -> List[str]:
    """``'<thread name> <state> <kernel wait channel>'`` of every thread of ``pid`` (from /proc).

    Empty if the process is gone or /proc is not readable. The state is the kernel's letter
    (R running, S sleeping, D uninterruptible, T stopped); the wait channel names the kernel
    function a sleeping thread waits in (``futex_wait_queue``: a lock or condition variable).
    """
    out = []
    try:
        tids = sorted(os.listdir(f'/proc/{pid}/task'), key=int)
    except OSError:
        return out
    for tid in tids:
        base = f'/proc/{pid}/task/{tid}'
        try:
            stat = Path(f'{base}/stat').read_text()
            comm = stat[stat.index('(') + 1:stat.rindex(')')]
            state = stat[stat.rindex(')') + 2:].split(' ', 1)[0]
            wchan = Path(f'{base}/wchan').read_text().strip() or '-'
        except (OSError, ValueError):
            continue
        out.append(f'{comm} {state} {wchan if wchan != "0" else "-"}')
    return out


def catches_signal(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` (``SigCgt`` of /proc/<pid>/status)."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('SigCgt:'):
                return bool(int(line.split()[1], 16) >> (int(signum) - 1) & 1)
    except (OSError, ValueError, IndexError):
        pass
    return False


def mapped_shm_files() -> Optional[Set[str]]:
    """Names of the /dev/shm files some process maps; None without /proc.

    A process whose map this user may not read (a sandbox's init, another user's daemon) was
    not started by a run of this user, so it cannot be a participant of ours, and is skipped.
    """
    if not Path('/proc/self/maps').exists():
        return None
    mapped = set()
    for maps in Path('/proc').glob('[0-9]*/maps'):
        try:
            text = maps.read_text(errors='replace')
        except (FileNotFoundError, ProcessLookupError, PermissionError):   # gone, or not ours
            continue
        for line in text.splitlines():
            at = line.find('/dev/shm/')
            if at >= 0:
                mapped.add(line[at + len('/dev/shm/'):].split(' ')[0])
    return mapped
