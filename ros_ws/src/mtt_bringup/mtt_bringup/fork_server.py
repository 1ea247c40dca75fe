"""A fork server for the trackers of a process-per-node run.

Thirty Python interpreters that each import rclpy and numpy cost about 20 s of CPU on two
cores before the first DDS participant exists. The orchestrator instead starts this server
once: it imports the tracker node's modules (and nothing the tracker does not need: no scipy,
no cvxpy), then forks one process per tracker on request. A forked child is an ordinary
process of its own: its own pid, its own DDS participant (``rclpy.init`` runs after the fork),
its log file on stdout and stderr, stopped by SIGINT like any other node.

The server never starts a thread or a DDS participant, so forking it is safe. Protocol, one
JSON object per line:

* orchestrator -> server (stdin): ``{"name": ..., "module": ..., "args": [...], "log": path,
  "env": {...}}`` (``env`` is added to the child's environment);
* server -> orchestrator (stdout): ``{"name": ..., "pid": p}`` once forked, and
  ``{"pid": p, "code": c}`` when a child has exited (``c`` as ``Popen.returncode``: negative
  for a signal).

On end of input (the orchestrator closed the pipe or died) the server sends SIGINT to the
children still running, waits for them, SIGKILLs what is left after ``STOP_GRACE_S`` and
exits. SIGINT and SIGTERM to the server itself are ignored: a Ctrl-C in a terminal reaches the
whole process group, and the orchestrator stops the nodes in order.

Run as ``python -m mtt_bringup.fork_server --run-dir DIR --preload MODULE ...``; ``--run-dir``
only labels the command line (every child shares it, so ``ps`` shows which run a node belongs
to).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import select
import signal
import sys
import time
from typing import Optional

#: Seconds the server gives its children after SIGINT on end of input, before SIGKILL.
STOP_GRACE_S = 20.0


def _set_process_name(name: str) -> None:
    """Name the process for ``top`` and ``ps -o comm`` (Linux keeps 15 bytes)."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(15, name.encode()[:15], 0, 0, 0)   # PR_SET_NAME
    except (OSError, AttributeError):
        pass


def _child(request: dict, fds: list) -> None:
    """In the forked child: become the node and never return."""
    code = 1
    try:
        signal.set_wakeup_fd(-1)
        for fd in fds:
            os.close(fd)
        log = os.open(request['log'], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        os.close(devnull)
        sys.stdin = open(0, closefd=False)
        sys.stdout = open(1, 'w', buffering=1, closefd=False)
        sys.stderr = open(2, 'w', buffering=1, closefd=False)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        os.environ.update(request.get('env') or {})
        _set_process_name(request['name'].replace('/tracker', ''))
        module = importlib.import_module(request['module'])
        sys.argv = [request['module'], *request['args']]
        code = int(module.main(list(sys.argv)) or 0)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:                      # the node's own errors are in its log
        import traceback
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _returncode(status: int) -> int:
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


def serve(preload: list, stdin: int = 0, stdout: int = 1) -> int:
    """Import ``preload``, then fork a child per request line until end of input."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    for name in preload:
        importlib.import_module(name)
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)   # delivered through the wakeup fd
    out = os.fdopen(stdout, 'w', buffering=1)
    out.write(json.dumps({'ready': os.getpid()}) + '\n')
    children: dict = {}
    buffer = b''
    open_input = True

    def reap() -> None:
        while children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            if children.pop(pid, None) is not None:
                out.write(json.dumps({'pid': pid, 'code': _returncode(status)}) + '\n')

    while open_input:
        try:
            ready, _, _ = select.select([stdin, wake_r], [], [], 1.0)
        except InterruptedError:
            ready = []
        if wake_r in ready:
            os.read(wake_r, 4096)
        reap()
        if stdin not in ready:
            continue
        data = os.read(stdin, 65536)
        if not data:
            open_input = False
            break
        buffer += data
        while b'\n' in buffer:
            line, buffer = buffer.split(b'\n', 1)
            if not line.strip():
                continue
            request = json.loads(line)
            pid = os.fork()
            if pid == 0:
                _child(request, [wake_r, wake_w])   # 0 and 1 are replaced by the log
            children[pid] = request['name']
            out.write(json.dumps({'name': request['name'], 'pid': pid}) + '\n')
    _stop(children, reap)
    return 0


def _stop(children: dict, reap) -> None:
    for sig, wait in ((signal.SIGINT, STOP_GRACE_S), (signal.SIGKILL, 3.0)):
        for pid in list(children):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + wait
        while children and time.monotonic() < end:
            reap()
            time.sleep(0.05)
        if not children:
            return


class ForkedProcess:
    """A child of the fork server, with the part of ``subprocess.Popen``'s interface the
    orchestrator uses: ``pid``, ``poll()``, ``returncode``, ``send_signal()``."""

    def __init__(self, server: 'ForkServer', name: str, pid: int) -> None:
        self.server, self.name, self.pid = server, name, pid

    @property
    def returncode(self) -> Optional[int]:
        return self.server.exit_codes.get(self.pid)

    def poll(self) -> Optional[int]:
        """The exit code once the child has exited (the server reports it), else None.

        After the server itself has gone, a child that no longer exists counts as exited
        with code -1 (nobody is left to report its code).
        """
        code = self.returncode
        if code is None and not self.server.alive:
            try:
                os.kill(self.pid, 0)
            except ProcessLookupError:
                self.server.exit_codes.setdefault(self.pid, -1)
                return -1
            except PermissionError:
                pass
        return code

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            os.kill(self.pid, sig)


class ForkServer:
    """The orchestrator's side: start the server, fork nodes, learn their exit codes.

    Parameters
    ----------
    env : dict
        Environment of the server, inherited by every child (the run's ROS variables).
    run_dir : str
        The run folder, put on the command line.
    preload : list of str
        Modules the server imports before forking.
    timeout_s : float
        Longest wait for the server to start and for each fork [s].
    cpu_policy : str, optional
        CPU scheduling policy of the server, which its children inherit
        (:data:`mtt_bringup.cpu_policy.POLICIES`; None: the caller's).

    Raises
    ------
    RuntimeError
        If the server does not start or does not answer a request in time.
    """

    def __init__(self, env: dict, run_dir: str, preload: list, timeout_s: float = 60.0,
                 cpu_policy: Optional[str] = None) -> None:
        import subprocess
        import threading

        from mtt_bringup.cpu_policy import spawning_under
        self.timeout_s = float(timeout_s)
        self.exit_codes: dict = {}
        self._forked: dict = {}
        self._cond = threading.Condition()
        self._ready: Optional[int] = None
        self._lost = False
        with spawning_under(cpu_policy):
            self.proc = subprocess.Popen([sys.executable, '-m', 'mtt_bringup.fork_server', '--run-dir',
                                          str(run_dir), '--preload', *preload], env=env, stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=None, start_new_session=False)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        with self._cond:
            started = self._cond.wait_for(lambda: self._ready is not None or self._lost, self.timeout_s)
        if not started:
            self._kill()          # it ignores SIGINT and SIGTERM; a server that never started owns no child
            raise RuntimeError(f'the fork server did not start within {self.timeout_s} s')
        if self._ready is None:
            raise RuntimeError(f'the fork server exited with code {self.proc.wait()} while starting')

    def _kill(self) -> None:
        self.proc.kill()
        self.proc.wait()
        self._reader.join(timeout=5.0)

    def _read(self) -> None:
        for line in self.proc.stdout:
            msg = json.loads(line)
            with self._cond:
                if 'ready' in msg:
                    self._ready = int(msg['ready'])
                elif 'code' in msg:
                    self.exit_codes[int(msg['pid'])] = int(msg['code'])
                else:
                    self._forked[msg['name']] = int(msg['pid'])
                self._cond.notify_all()
        with self._cond:
            self._lost = True
            self._cond.notify_all()

    def spawn(self, name: str, module: str, args: list, log: str, env: Optional[dict] = None) -> ForkedProcess:
        """Fork ``python -m module args`` as ``name``, output to ``log``, with ``env`` added to
        the server's environment."""
        request = {'name': name, 'module': module, 'args': [str(a) for a in args], 'log': str(log),
                   'env': {str(k): str(v) for k, v in (env or {}).items()}}
        self.proc.stdin.write((json.dumps(request) + '\n').encode())
        self.proc.stdin.flush()
        with self._cond:
            if not self._cond.wait_for(lambda: name in self._forked or self._lost, self.timeout_s):
                raise RuntimeError(f'the fork server did not fork {name} within {self.timeout_s} s')
            if name not in self._forked:
                raise RuntimeError(f'the fork server exited with code {self.proc.poll()}')
            return ForkedProcess(self, name, self._forked.pop(name))

    @property
    def alive(self) -> bool:
        """Whether the server still runs (children it has not reported may be running)."""
        return self.proc.poll() is None

    def close(self, timeout_s: float = STOP_GRACE_S + 10.0) -> None:
        """End the input: the server stops its remaining children and exits (idempotent)."""
        import subprocess
        if self.proc.stdin and not self.proc.stdin.closed:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._kill()
            return
        self._reader.join(timeout=5.0)


def main(argv: Optional[list] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--run-dir', required=True, help='the run folder (labels the command line)')
    parser.add_argument('--preload', nargs='*', default=[], help='modules to import before forking')
    args = parser.parse_args(argv)
    return serve(args.preload)


if __name__ == '__main__':
    sys.exit(main())
