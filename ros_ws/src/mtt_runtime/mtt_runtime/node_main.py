"""The ``main()`` of a team node: signals turned into a stop request, init, spin, ordered shutdown."""

from __future__ import annotations

import signal
import time
from typing import Callable, Optional

from mtt_runtime.rejections import write_rejections
from mtt_runtime.spinning import SliceSpinner, make_executor


class StopSignal:
    """Turn SIGINT and SIGTERM into a stop request; a SIGTERM after that raises KeyboardInterrupt.

    rclpy's own handler shuts the context down and then raises ``KeyboardInterrupt`` wherever
    the main thread happens to be; inside a callback that the EventsExecutor runs from C++ this
    is logged as a FATAL "Exception in 'timers' callback" although the node only stops as told.
    Nodes therefore init rclpy without its signal handlers and install this one: the spin loop
    checks :attr:`requested` between slices and the node shuts down in order. Repeated SIGINTs
    only repeat the request: a Ctrl-C in a terminal reaches every node of a process-per-node run
    and the orchestrator then sends its own SIGINT, which must not interrupt the recorder while
    it finishes the MCAP. A node stuck in a long callback (a solve) yields to a SIGTERM that
    comes at least :data:`ESCALATE_AFTER_S` after the request (the orchestrator sends it after
    its grace period); an earlier one only repeats the request. Once :meth:`hold` is called (the
    node's teardown has begun) every signal is ignored: raised inside rclpy's teardown, a
    ``KeyboardInterrupt`` aborts the process (``std::terminate``), and a teardown that hangs ends
    itself after :data:`TEARDOWN_LIMIT_S` (:func:`shut_down_node`).
    :meth:`restore` puts the previous handlers back. Outside the main thread (where Python
    allows no signal handlers) it installs nothing and never requests a stop.

    :data:`STACK_DUMP_SIGNAL` makes the process write every thread's Python stack to its stderr
    (the node's log) and go on: a C-level handler, so it answers while the main thread is stuck
    inside the middleware and Python handlers cannot run (the orchestrator sends it to a node
    that ignored its stop request before it escalates).
    """

    def __init__(self) -> None:
        import threading
        self.requested = False
        #: The signal that requested the stop (None before).
        self.signum: Optional[int] = None
        self.requested_at: Optional[float] = None
        self.holding = False
        self._previous: dict = {}
        self._dumps = False
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._handle) for sig in (signal.SIGINT, signal.SIGTERM)}
            self._dumps = register_stack_dump()

    def _handle(self, signum: int, frame: object) -> None:
        if self.holding:
            return
        if self.requested and signum == signal.SIGTERM and time.monotonic() - self.requested_at >= ESCALATE_AFTER_S:
            import faulthandler
            import sys
            # the node did not stop after the first request: say where it was stuck
            print('stop requested earlier and the node is still running; its threads:', file=sys.stderr)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
            raise KeyboardInterrupt(signum)
        if not self.requested:
            self.requested, self.signum, self.requested_at = True, signum, time.monotonic()

    def hold(self) -> None:
        """Ignore every later SIGINT and SIGTERM (the node is shutting down).

        They are ignored by the kernel (``SIG_IGN``), not by a Python handler: a handler would
        run inside rclpy's teardown, and in the interpreter's finalization Python puts its
        handled signals back to their default action, which ends the process (exit -2 or -15).
        :meth:`restore` undoes it.
        """
        self.holding = True
        if self._previous:
            for sig in self._previous:
                signal.signal(sig, signal.SIG_IGN)

    def restore(self) -> None:
        """Reinstall the handlers that were in place before (idempotent)."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}
        if self._dumps:
            import faulthandler
            faulthandler.unregister(STACK_DUMP_SIGNAL)
            self._dumps = False


#: A SIGTERM this long after the stop request interrupts a node that has not stopped [s].
ESCALATE_AFTER_S = 1.0

#: The signal on which a node writes all its threads' Python stacks to stderr and goes on.
STACK_DUMP_SIGNAL = signal.SIGUSR1


def register_stack_dump() -> bool:
    """Make :data:`STACK_DUMP_SIGNAL` dump every thread's stack to the process's stderr (fd 2).

    Returns False, registering nothing, when the process has no usable stderr.
    """
    import faulthandler
    return _with_stderr(lambda err: faulthandler.register(STACK_DUMP_SIGNAL, file=err, all_threads=True,
                                                          chain=False))


def _with_stderr(arm: Callable[[object], object]) -> bool:
    """``arm(the process's stderr)`` for a faulthandler call; False, doing nothing, without one."""
    import sys
    err = sys.__stderr__
    if err is None:
        return False
    try:
        arm(err)
    except (OSError, ValueError, RuntimeError):   # a stderr without a file descriptor
        return False
    return True


def init_without_signal_handlers(args=None) -> StopSignal:
    """``rclpy.init`` for a node process, with :class:`StopSignal` instead of rclpy's handlers.

    The handlers go in first: a signal during ``rclpy.init`` is then a stop request the node
    answers once it is built, not a ``KeyboardInterrupt`` out of a half-initialised context.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    stop = StopSignal()
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except BaseException:
        stop.restore()
        raise
    return stop


#: Seconds a node process may take to end after its ``close()`` before it dumps its threads'
#: stacks into its log and exits with status 1 (:func:`shut_down_node`).
TEARDOWN_LIMIT_S = 5.0


def shut_down_node(node, executor, spinner: Optional[SliceSpinner] = None,
                   limit_s: Optional[float] = None) -> None:
    """Tear a node down before its context: ``close()`` if it has one, the executor, the node.

    The EventsExecutor holds every entity it serves in use. A node destroyed while its executor
    still holds them only marks them, and they are destroyed when the executor lets go, when it
    is garbage collected after ``rclpy.shutdown``. Shutting the executor down first makes
    ``destroy_node`` destroy them at once, while the context is alive.

    With ``limit_s``, the process dumps every thread's stack to stderr and exits with status 1
    if the teardown after ``close()`` (the node's last work, e.g. finishing a recording) has not
    ended the process within ``limit_s``: deleting a Fast DDS 2.14 reader while remote
    participants leave can deadlock for good, and the watchdog is faulthandler's C thread, which
    fires even while the main thread holds the GIL. It stays armed until the process ends, so
    pass it only in a node's own process. Any argument may be None (a node that failed to build).
    """
    if spinner is not None:
        spinner.close()
    if node is not None:
        close = getattr(node, 'close', None)
        if callable(close):
            close()
    if limit_s is not None:
        import faulthandler
        _with_stderr(lambda err: faulthandler.dump_traceback_later(limit_s, exit=True, file=err))
    if executor is not None:
        executor.shutdown()
    if node is not None:
        node.destroy_node()


def run_node(factory: Callable[[], object], name: str, args=None,
             finished: Optional[Callable[[object], bool]] = None, linger_s: float = 0.0) -> int:
    """The ``main()`` of every team node: init, build, spin, always shut down.

    Spins the node built by ``factory`` on :func:`make_executor` until SIGINT / SIGTERM /
    shutdown or, if given, until ``finished(node)`` holds (then for ``linger_s`` more so the last
    messages go out). Signals are handled by :class:`StopSignal`. A ``ValueError`` while building
    (a bad parameter) is printed naming the node and ends with exit code 2, no traceback. Returns
    the process exit code: 0, or 130 when a node that has a ``finished`` condition is stopped by a
    signal before it holds.
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException

    stop = init_without_signal_handlers(args)
    node, executor, spinner, code = None, None, None, 0
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        spinner = SliceSpinner(executor, node, 0.1)
        spinner.spin_until(lambda: stop.requested or not rclpy.ok() or (finished is not None and finished(node)))
        if stop.requested:
            code = 130 if finished is not None and not finished(node) else 0
        else:
            end = time.monotonic() + linger_s
            spinner.spin_until(lambda: stop.requested or not rclpy.ok() or time.monotonic() >= end)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130 if finished is not None else 0
    except ValueError as exc:
        print(f'{name}: bad parameter: {exc}', file=sys.stderr)
        code = 2
    finally:
        stop.hold()   # signals stay ignored (not restored): the process ends here
        if node is not None:
            write_rejections(node)
        shut_down_node(node, executor, spinner, limit_s=TEARDOWN_LIMIT_S)
        rclpy.try_shutdown()
    return code
