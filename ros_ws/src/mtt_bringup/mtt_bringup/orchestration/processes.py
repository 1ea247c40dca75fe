"""The node processes of a process-per-node run: start one, say how it ended, stop them all.

Children inherit the run's environment and write stdout and stderr to one log file each. They
are stopped with SIGINT, so that Fast DDS releases its shared memory, and only a child that
does not stop is sent SIGTERM, then SIGKILL.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, List, Optional, Union

from mtt_runtime.node_main import STACK_DUMP_SIGNAL
from mtt_bringup.cpu_policy import spawning_under
from mtt_bringup.orchestration.proc_probes import catches_signal, thread_states

if TYPE_CHECKING:
    from mtt_bringup.fork_server import ForkedProcess

#: Time a straggler is given to write its stacks to its log before it is sent SIGTERM [s].
STACK_DUMP_WAIT_S = 0.5


@dataclass
class Child:
    """One running node process.

    Attributes
    ----------
    name : str
        The node's label (``robot_0/tracker``; :attr:`TeamNode.label`).
    proc : subprocess.Popen or ForkedProcess
        Its process: started by :func:`spawn_child`, or forked by the fork server.
    log : Path
        The file its stdout and stderr go to.
    """

    name: str
    proc: Union[subprocess.Popen, ForkedProcess]
    log: Path


def spawn_child(name: str, module: str, params: Path, env: dict, log_dir: Path, extra: tuple = (),
                log_level: str = 'info', log_name: Optional[str] = None, cpu_policy: Optional[str] = None) -> Child:
    """Start ``python -m <module> --ros-args --params-file <params> --log-level <log_level> <extra>``.

    Parameters
    ----------
    name : str
        The child's name (:attr:`Child.name`).
    module : str
        The node's module, with a ``main`` (:data:`NODE_MODULES`).
    params : Path
        The run's parameters file.
    env : dict
        The child's whole environment.
    log_dir : Path
        Folder of its log, ``<log_name or name>.log`` with slashes as underscores.
    extra : tuple of str
        More ROS arguments (a namespace remap, a parameter).
    log_level : str
        Severity threshold of its ROS log.
    log_name : str, optional
        The log file's name when it is not the child's (a restarted node).
    cpu_policy : str, optional
        Its CPU scheduling policy (:func:`mtt_bringup.cpu_policy.spawning_under`); None: the caller's.
    """
    log = log_dir / f'{(log_name or name).strip("/").replace("/", "_")}.log'
    fh = open(log, 'w', encoding='utf-8')
    cmd = [sys.executable, '-m', module, '--ros-args', '--params-file', str(params), '--log-level', log_level,
           *extra]
    with spawning_under(cpu_policy):
        proc = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    fh.close()
    return Child(name, proc, log)


def how_it_ended(code: int) -> str:
    """``'exited with code 2'``, or ``'was killed by SIGKILL'`` for a child ended by a signal."""
    if code < 0:
        try:
            return f'was killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'was killed by signal {-code}'
    return f'exited with code {code}'


def log_tail(path: Path, lines: int = 15) -> str:
    """The last ``lines`` lines of the log at ``path``, or ``'(no log)'``."""
    try:
        return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])
    except OSError:
        return '(no log)'


def stop_children(children: List[Child], grace_s: float = 30.0) -> None:
    """SIGINT every live child, wait ``grace_s``, then SIGTERM, then SIGKILL the stragglers.

    SIGINT is repeated every second of the grace: a node that is still starting (a forked
    tracker before its handler is installed, its SIGINT ignored like the fork server's) loses the
    first one, and a node that is already stopping ignores the repeats. A child that needs more
    than SIGINT is named on stderr with its threads' kernel states (:func:`thread_states`), and
    told to write its Python stacks to its log (:data:`STACK_DUMP_SIGNAL`, if it handles it)
    before it is sent SIGTERM: that is where it hung.
    """
    def send(live: list, sig: int) -> None:
        for c in live:
            try:
                c.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        live = [c for c in children if c.proc.poll() is None]
        if not live:
            return
        if sig == signal.SIGTERM:
            for c in live:
                print(f'team: {c.name} (pid {c.proc.pid}) did not stop on SIGINT; its threads: '
                      f"{'; '.join(thread_states(c.proc.pid)) or 'unknown'}", file=sys.stderr)
            dumping = [c for c in live if catches_signal(c.proc.pid, STACK_DUMP_SIGNAL)]
            send(dumping, STACK_DUMP_SIGNAL)
            if dumping:
                time.sleep(STACK_DUMP_WAIT_S)
        if sig != signal.SIGINT:
            print(f"team: {', '.join(c.name for c in live)} still running; sending {signal.Signals(sig).name}",
                  file=sys.stderr)
        send(live, sig)
        end = time.monotonic() + wait
        again = time.monotonic() + 1.0
        while time.monotonic() < end and any(c.proc.poll() is None for c in live):
            time.sleep(0.05)
            if sig == signal.SIGINT and time.monotonic() >= again:
                send([c for c in live if c.proc.poll() is None], sig)
                again += 1.0



def wait_rcl_init(children: List[Child], log_dir: Path, timeout_s: float) -> bool:
    """Wait until every child has initialised rcl or exited (True), or ``timeout_s`` passes (False).

    rcl creates the process's log file ``<executable>_<pid>_<time>.log`` in ``ROS_LOG_DIR`` in
    ``rclpy.init``, after the middleware has created the process's DDS participant. Without
    those files (logging to files disabled) this returns False after ``timeout_s``.
    """
    end = time.monotonic() + timeout_s
    while True:
        names = [p.name for p in log_dir.glob('*_*_*.log')]
        if all(c.proc.poll() is not None or any(f'_{c.proc.pid}_' in name for name in names) for c in children):
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.01)
