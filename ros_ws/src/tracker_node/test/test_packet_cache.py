"""PacketCache: one decode per bytes and arguments, the codec's result, bounded, no rejection kept."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from mtt_msgs_py import convert as cv
from mtt_msgs_py.errors import DecodeError
from mtt_msgs_py.types import GaussianMixture, TGCPacket
from tracker_node.packet_cache import PacketCache

N = 5


def _raw(seed: int = 40) -> bytes:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 4, 4))
    covs = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(4)
    gm = GaussianMixture(rng.random(3), rng.normal(scale=30.0, size=(3, 4)), 0.5 * (covs + np.swapaxes(covs, 1, 2)))
    return cv.tgc_packet_to_cdr(TGCPacket(sender=2, step=8, round=1, epoch=1, cardinality=1.0, tgcs=gm))


def test_receivers_share_one_packet_equal_to_the_codecs():
    cache, raw = PacketCache(), _raw()
    first = cache.decode(bytes(bytearray(raw)), N, max_round=3)
    assert cache.decode(bytes(bytearray(raw)), N, max_round=3) is first   # equal bytes, another object
    want = cv.tgc_packet_from_msg(raw, N, max_round=3)
    assert (first.sender, first.step, first.round, first.epoch, first.cardinality) == \
        (want.sender, want.step, want.round, want.epoch, want.cardinality)
    for name in ('weights', 'means', 'covs'):
        assert np.array_equal(getattr(first.tgcs, name), getattr(want.tgcs, name))
        assert not getattr(first.tgcs, name).flags.writeable
    assert cache.decode(raw, N, max_round=4) is not first          # other arguments: decoded anew


def test_rejections_and_message_objects_are_not_remembered():
    cache, raw = PacketCache(), _raw()
    for _ in range(3):
        with pytest.raises(DecodeError, match='epoch'):
            cache.decode(raw, N, min_epoch=2)
    assert len(cache) == 0
    msg = deserialize_message(raw, Float64MultiArray)
    assert cache.decode(msg, N) is not cache.decode(msg, N) and len(cache) == 0


def test_the_cache_keeps_at_most_its_size():
    cache, raw = PacketCache(size=4), _raw()
    packets = [cache.decode(raw, N, max_round=10 + i) for i in range(6)]
    assert len(cache) == 4
    assert cache.decode(raw, N, max_round=15) is packets[5]          # the newest kept
    assert cache.decode(raw, N, max_round=10) is not packets[0]      # the oldest gone


@pytest.mark.parametrize('size', [0, -1, 2.5, True])
def test_a_bad_size_names_the_field(size):
    with pytest.raises(ValueError, match=f'size: expected an integer >= 1, got {size!r}'):
        PacketCache(size)
