"""How the team's nodes are spun: the executor, slices of it, and the housekeeping clock."""

from __future__ import annotations

import os
import threading
import time
import weakref
from typing import Callable, Optional


def steady_clock():
    """A steady (wall) clock for the nodes' housekeeping timers.

    The nodes run on sim time (``use_sim_time``, driven by the world's ``/clock``), but the ready
    barrier, deadlines and re-announcements must tick before the clock starts and while a
    lockstep step waits, so their timers use this clock instead of the node's.
    """
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


def make_executor(context: Optional[object] = None):
    """The executor the team uses: rclpy's EventsExecutor (low overhead for many nodes).

    Drive it with :class:`SliceSpinner` (or a ``spin_once`` loop): in rclpy 7.1.6 its ``spin()``
    busy-waits and ``spin_until_future_complete`` ignores its timeout while events keep coming.
    """
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


class SliceSpinner:
    """Spin an EventsExecutor in slices of about ``slice_s`` seconds.

    Inside ``spin_until_future_complete`` the EventsExecutor runs its event loop in C++, which
    costs less per event than a Python loop around ``spin_once``. But rclpy 7.1.6 checks that
    call's timeout only when no event is pending, so a busy executor would never return. Here a
    helper thread completes the slice's future ``slice_s`` after the slice started, which stops
    the event loop after the callback running at that moment: :meth:`spin_slice` returns after
    about ``slice_s`` however long the executor's queue is (and after ``2 slice_s`` at most when
    idle), and the caller can check its own conditions (run finished, deadlines, progress)
    between slices.

    The helper is one thread per spinner, started with the first slice and parked between
    slices: starting a thread per slice costs the caller a wait for the new thread to be
    scheduled, which thirty busy processes on two cores make long and frequent.

    The slice is not ended by a ROS timer: the EventsExecutor queues a timer's callback behind
    every pending event, and a timer that is reset while that queue is longer than its period
    is dispatched once more per reset, so a reset-per-slice timer floods the queue (the slice
    count doubles on every pass) and starves the subscriptions.

    Parameters
    ----------
    executor : rclpy EventsExecutor
        The executor to spin.
    node : rclpy.node.Node
        A node spun by ``executor`` (the executor this spinner drives must own it, so that a
        caller cannot spin an executor that processes nothing of the node it waits on).
    slice_s : float
        Slice length [s], ``> 0``.

    Raises
    ------
    ValueError
        If ``slice_s`` is not positive or ``node`` is not spun by ``executor``.
    """

    def __init__(self, executor, node, slice_s: float = 0.05) -> None:
        if not slice_s > 0.0:
            raise ValueError(f'slice_s: must be > 0, got {slice_s!r}')
        if node not in executor.get_nodes():
            raise ValueError(f'node: {node.get_name()!r} is not spun by this executor')
        self.executor = executor
        self.slice_s = float(slice_s)
        self._node = node
        #: Number of slices spun so far (for diagnostics and tests).
        self.slices = 0
        self._ender: Optional[_SliceEnder] = None

    def spin_slice(self) -> None:
        """Process events for about one slice."""
        from rclpy.task import Future
        if self._ender is None or not self._ender.alive():
            self._ender = _SliceEnder()
            # a spinner dropped without close() must not leave its thread parked for ever
            weakref.finalize(self, self._ender.stop, False)
        future = Future()
        self._ender.arm(future, time.monotonic() + self.slice_s)
        try:
            self.executor.spin_until_future_complete(future, timeout_sec=2.0 * self.slice_s)
        finally:
            self._ender.disarm()
        self.slices += 1

    def spin_until(self, done: Callable[[], bool], timeout_s: Optional[float] = None) -> bool:
        """Spin until ``done()`` is true (True) or ``timeout_s`` passes (False)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not done():
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self.spin_slice()
        return True

    def close(self) -> None:
        """Stop the helper thread (a later slice starts a new one); the spinner holds no ROS entity."""
        if self._ender is not None:
            self._ender.stop()
            self._ender = None


class _SliceEnder:
    """A parked daemon thread that completes the armed future at its deadline.

    :meth:`arm` replaces any armed future, :meth:`disarm` drops it; a future completed after
    its slice ended is harmless (nothing waits on it any more).
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._armed: Optional[tuple] = None  # (deadline, future)
        self._stopped = False
        self._pid = os.getpid()
        self._thread = threading.Thread(target=self._run, name='slice-ender', daemon=True)
        self._thread.start()

    def alive(self) -> bool:
        """Whether the thread runs in this process (a forked child has no copy of it)."""
        return self._pid == os.getpid() and self._thread.is_alive()

    def arm(self, future, deadline: float) -> None:
        """Complete ``future`` at ``deadline`` (``time.monotonic()`` seconds)."""
        with self._cond:
            self._armed = (deadline, future)
            self._cond.notify()

    def disarm(self) -> None:
        """Forget the armed future, if it is still pending."""
        with self._cond:
            self._armed = None

    def stop(self, join: bool = True) -> None:
        """End the thread; ``join`` waits for it (at most 1 s)."""
        with self._cond:
            self._stopped = True
            self._armed = None
            self._cond.notify()
        if join and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._stopped:
                    if self._armed is None:
                        self._cond.wait()
                        continue
                    left = self._armed[0] - time.monotonic()
                    if left <= 0.0:
                        break
                    self._cond.wait(left)
                if self._stopped:
                    return
                future, self._armed = self._armed[1], None
            # outside the lock: the future's done callbacks wake the executor
            future.set_result(True)
