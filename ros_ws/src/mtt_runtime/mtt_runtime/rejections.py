"""The messages a node's decoders rejected: counted per subscription, dropped, reported.

Every node counts what it rejected in a :class:`RejectionCounter` (its ``rejections``), which
the run summary reports as ``rejected_messages``: read directly from the nodes in-process, or
from the file each node process writes at its exit (:func:`write_rejections`).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping
from typing import Callable, Dict, Iterator

from mtt_msgs_py.errors import DecodeError

#: Environment variable naming the folder where each node process writes its rejected messages.
REJECTIONS_DIR_ENV = 'MTT_REJECTIONS_DIR'


class RejectionCounter(Mapping):
    """``{subscription key: messages its decoder rejected}``, read-only but for :meth:`add`.

    Keys appear at their first rejection: a key absent is a subscription that rejected nothing.
    """

    def __init__(self) -> None:
        self._counts: Dict[str, int] = {}

    def add(self, key: str) -> None:
        """Count one more rejected message on ``key``."""
        self._counts[key] = self._counts.get(key, 0) + 1

    def __getitem__(self, key: str) -> int:
        return self._counts[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._counts)

    def __len__(self) -> int:
        return len(self._counts)

    def __repr__(self) -> str:
        return f'RejectionCounter({self._counts!r})'


def decode_or_drop(node, key: str, what: str, decoder: Callable, *args, **kwargs):
    """``decoder(*args, **kwargs)``, or ``None`` after a throttled warning on a DecodeError.

    The one way every node handles a bad message: count it, log it naming the field, drop it,
    go on. ``node`` must have ``rejections`` (:class:`RejectionCounter`), ``throttle``
    (:class:`~mtt_runtime.log_throttle.Throttle`) and a logger.
    """
    try:
        return decoder(*args, **kwargs)
    except DecodeError as exc:
        node.rejections.add(key)
        node.throttle(node.get_logger().warn, key, f'dropped {what}: {exc}')
        return None


def write_rejections(node) -> None:
    """Write ``node.rejections`` to ``$MTT_REJECTIONS_DIR/<node name>.json`` (if both exist).

    The orchestrator of a process-per-node run reads these files into the summary's
    ``rejected_messages``; a node without a counter, or a process without the variable, writes
    nothing.
    """
    folder = os.environ.get(REJECTIONS_DIR_ENV)
    counter = getattr(node, 'rejections', None)
    if not folder or counter is None:
        return
    name = node.get_fully_qualified_name().strip('/').replace('/', '_')
    try:
        os.makedirs(folder, exist_ok=True)
        with open(os.path.join(folder, f'{name}.json'), 'w', encoding='utf-8') as fh:
            json.dump({'node': node.get_fully_qualified_name(), 'rejections': dict(counter)}, fh)
    except OSError as exc:
        print(f'{name}: cannot write its rejected-message counts to {folder!r}: {exc}', file=sys.stderr)


__all__ = ['REJECTIONS_DIR_ENV', 'RejectionCounter', 'decode_or_drop', 'write_rejections']
