"""Fast DDS shared-memory clean-up: the ports and segments in /dev/shm of participants that are gone.

A process-per-node run cleans before its nodes start and after they have stopped (a node that
had to be killed leaves its files behind).
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path
from typing import List, Optional

from mtt_bringup.orchestration.proc_probes import mapped_shm_files


def clean_stale_shared_memory() -> Optional[str]:
    """Remove the Fast DDS shared-memory files that no live process holds (``fastdds shm clean``).

    A process killed with SIGKILL leaves its ports and segments in /dev/shm; a new participant
    that picks the same port then fails with ``open_and_lock_file failed`` and can stay
    unmatched. Fast DDS's own tool only removes files whose lock no process holds, so other
    runs on the machine are untouched. Returns the tool's output, or None if the tool is not
    installed or failed (then nothing is cleaned).
    """
    tool = Path(sys.prefix) / 'tools' / 'fastdds' / 'fastdds.py'
    if not tool.is_file():
        return None
    try:
        res = subprocess.run([sys.executable, str(tool), 'shm', 'clean'], capture_output=True, text=True,
                             timeout=30, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired):
        return None
    remove_unmapped_ports()
    return res.stdout if res.returncode == 0 else None


#: A port mutex without its port is removed only once it is this old [s]: a participant opening
#: a port takes the mutex first and creates the port file right after.
ORPHAN_MUTEX_AGE_S = 60.0


def remove_unmapped_ports(shm: Path = Path('/dev/shm'), mutex_age_s: float = ORPHAN_MUTEX_AGE_S) -> List[str]:
    """Remove the Fast DDS port files that no process maps, and the mutexes of ports that are gone.

    A port's owner maps it (``fastrtps_port<N>``) for as long as it listens, so a port no process
    maps belongs to a participant that is gone. ``fastdds shm clean`` judges by the port's lock
    file and leaves the ports of a participant that died without one; a new participant given
    that port number then fails to open it.

    A port's mutex (``sem.fastrtps_port<N>_mutex``) is opened only around each access, so a live
    port's mutex is not mapped either: it is removed when neither its port nor the port's lock
    file (``_el``, ``_sl``) exists, no process maps it, and it is ``mutex_age_s`` old. Fast DDS
    itself and the tool leave such mutexes behind, one file per port number ever used.
    Returns the names removed.
    """
    mapped = mapped_shm_files()
    if mapped is None:
        return []
    port = re.compile(r'^fastrtps_port\d+$')
    mutex = re.compile(r'^sem\.(fastrtps_port\d+)_mutex$')
    removed = []
    for path in shm.glob('*fastrtps_port*'):
        if port.match(path.name) and path.name not in mapped:
            try:
                path.unlink()
                removed.append(path.name)
            except OSError:
                continue
    now = time.time()
    for path in shm.glob('sem.fastrtps_port*_mutex'):
        hit = mutex.match(path.name)
        if hit is None or path.name in mapped:
            continue
        owner = hit.group(1)
        if any((shm / f'{owner}{suffix}').exists() for suffix in ('', '_el', '_sl')):
            continue
        try:
            if now - path.stat().st_mtime < mutex_age_s:
                continue
            path.unlink()
            removed.append(path.name)
        except OSError:
            continue
    return sorted(removed)

