"""The single error type raised by every decoder in :mod:`mtt_msgs_py.convert`."""

from __future__ import annotations


class DecodeError(ValueError):
    """A received message is malformed, inconsistent or stale.

    Nodes catch this one type, log it (throttled), drop the message and go on.

    Attributes
    ----------
    field : str
        Dotted path of the offending field, e.g. ``'preamble.sender'`` or ``'tgcs.covs[2]'``.
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f'{field}: {message}')
        self.field = field


__all__ = ['DecodeError']
