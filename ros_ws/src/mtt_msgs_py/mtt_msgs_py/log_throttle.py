"""Throttled node logging and the one way a node drops a bad message."""

from __future__ import annotations

import time
from typing import Callable


class Throttle:
    """Log at most once per ``period_s`` per key (high-rate callbacks must not flood the log).

    ``counts[key]`` is the number of events of ``key`` so far, logged or suppressed;
    ``rejections[key]`` counts only the messages a decoder rejected (:func:`decode_or_drop`),
    which the run summary reports as ``rejected_messages``.
    """

    def __init__(self, period_s: float = 2.0) -> None:
        self.period_s = period_s
        self._last: dict = {}
        self.suppressed: dict = {}
        self.counts: dict = {}
        self.rejections: dict = {}

    def __call__(self, log: Callable[[str], None], key: str, text: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.monotonic()
        last = self._last.get(key)
        if last is None or now - last >= self.period_s:
            skipped = self.suppressed.pop(key, 0)
            suffix = f' ({skipped} similar messages suppressed)' if skipped else ''
            log(text + suffix)
            self._last[key] = now
        else:
            self.suppressed[key] = self.suppressed.get(key, 0) + 1


def decode_or_drop(node, key: str, what: str, decoder: Callable, *args, **kwargs):
    """``decoder(*args, **kwargs)``, or ``None`` after a throttled warning on a DecodeError.

    The one way every node handles a bad message: log it naming the field, drop it, go on.
    ``node`` must have a ``throttle`` (:class:`Throttle`) and a logger.
    """
    from mtt_msgs_py.errors import DecodeError
    try:
        return decoder(*args, **kwargs)
    except DecodeError as exc:
        node.throttle.rejections[key] = node.throttle.rejections.get(key, 0) + 1
        node.throttle(node.get_logger().warn, key, f'dropped {what}: {exc}')
        return None
