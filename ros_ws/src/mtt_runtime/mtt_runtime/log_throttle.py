"""Throttled node logging: high-rate callbacks must not flood the log."""

from __future__ import annotations

import time
from typing import Callable


class Throttle:
    """Log at most once per ``period_s`` per key.

    ``counts[key]`` is the number of events of ``key`` so far, logged or suppressed.
    """

    def __init__(self, period_s: float = 2.0) -> None:
        self.period_s = period_s
        self._last: dict = {}
        self.suppressed: dict = {}
        self.counts: dict = {}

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


__all__ = ['Throttle']
