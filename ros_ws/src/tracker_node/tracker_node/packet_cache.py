"""Decoded T-GC packets shared by the trackers of one process.

In the in-process layout one packet's bytes reach every neighbour of its sender in the same
process (2-3 trackers on a line, more on denser graphs); a :class:`PacketCache` handed to those
trackers validates the bytes once and gives each the same packet object, as the headless engine
hands one packet object to every neighbour. A tracker process of its own decodes without one.
"""

from __future__ import annotations

from typing import Dict, Optional

from mtt_msgs_py import convert
from mtt_msgs_py.convert import F64Array
from mtt_msgs_py.types import TGCPacket

#: Entries a :class:`PacketCache` keeps by default: a few steps' packets of a team of 30.
CACHE_SIZE = 256


class PacketCache:
    """:func:`mtt_msgs_py.convert.tgc_packet_from_msg`, memoised by the bytes and the decoder's arguments.

    Only CDR bytes (a ``raw=True`` subscription) are remembered, in insertion order and at most
    ``size`` of them; a message object is decoded every time, and a rejection (DecodeError) is
    never remembered. The packet's arrays are read-only, so its receivers can share it.

    Parameters
    ----------
    size : int
        Entries kept (the oldest goes first), ``>= 1``.
    """

    def __init__(self, size: int = CACHE_SIZE) -> None:
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f'size: expected an integer >= 1, got {size!r}')
        self.size = size
        self._packets: Dict[tuple, TGCPacket] = {}

    def __len__(self) -> int:
        return len(self._packets)

    def decode(self, msg: F64Array, n: int, min_epoch: int = 0, step: Optional[int] = None,
               max_round: Optional[int] = None) -> TGCPacket:
        """The packet of ``msg`` (arguments as :func:`~mtt_msgs_py.convert.tgc_packet_from_msg`)."""
        if type(msg) is not bytes:
            return convert.tgc_packet_from_msg(msg, n, min_epoch, step, max_round)
        key = (msg, n, min_epoch, step, max_round)
        hit = self._packets.get(key)
        if hit is not None:
            return hit
        packet = convert.tgc_packet_from_msg(msg, n, min_epoch, step, max_round)
        if len(self._packets) >= self.size:
            try:
                del self._packets[next(iter(self._packets))]
            except (KeyError, RuntimeError, StopIteration):  # another thread evicted first
                pass
        self._packets[key] = packet
        return packet


__all__ = ['PacketCache', 'CACHE_SIZE']
