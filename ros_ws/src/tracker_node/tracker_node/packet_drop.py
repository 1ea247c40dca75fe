"""The seeded packet-drop rule: which T-GC packets a sender drops (``faults.drop_rate``).

A packet is dropped at the sender, for every receiver at once (a lost broadcast), by a decision
keyed by ``(seed, step, round, sender)`` alone: the rule needs no shared random stream, so the
headless engine, every tracker node and the world node each evaluate it on their own and agree.
A receiver therefore knows which packets will never come and does not wait for them; a dropped
packet is not a lost one (a lost packet is one the rule says was sent and that did not arrive).

The decision hashes the key with SplitMix64 (Steele, Lea and Flood, "Fast splittable
pseudorandom number generators", OOPSLA 2014), chained over the key's fields, and drops the
packet when the hash's top 53 bits, read as a number ``u`` in ``[0, 1)``, satisfy ``u < rate``.
Pure integer arithmetic: the same on every platform and numpy version.

Scheduled robot losses reach the nodes the same way, as a rule every node knows
(:mod:`mtt_runtime.robot_losses`).
"""

from __future__ import annotations

from typing import Iterable, List

_MASK = (1 << 64) - 1
#: First word of every key: keeps the rule's hashes apart from any other use of SplitMix64.
_TAG = 0x5443_5F44_524F_5031  # 'TC_DROP1' in ASCII


def splitmix64(z: int) -> int:
    """One SplitMix64 output for the state ``z`` (the state is advanced by the golden gamma first).

    ``splitmix64(0) == 0xE220A8397B1DCDAF``, the generator's first output from seed 0.
    """
    z = (z + 0x9E37_79B9_7F4A_7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58_476D_1CE4_E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D0_49BB_1331_11EB) & _MASK
    return z ^ (z >> 31)


def check_rate(rate: float, name: str = 'drop_rate') -> float:
    """``rate`` as a float in ``[0, 1]``; a ValueError naming ``name`` and the value otherwise."""
    if isinstance(rate, bool):
        raise ValueError(f'{name}: expected a probability in [0, 1], got {rate!r}')
    try:
        value = float(rate)
    except (TypeError, ValueError):
        raise ValueError(f'{name}: expected a probability in [0, 1], got {rate!r}') from None
    if not 0.0 <= value <= 1.0:   # also refuses NaN
        raise ValueError(f'{name}: expected a probability in [0, 1], got {rate!r}')
    return value


def drop_draw(seed: int, step: int, round_: int, sender: int) -> float:
    """The uniform number ``u`` in ``[0, 1)`` of the key ``(seed, step, round, sender)``.

    ``h_0 = TAG``, ``h_{i+1} = splitmix64(h_i XOR field_i)`` over the four fields, then
    ``u = (h_4 >> 11) 2^{-53}``.
    """
    h = _TAG
    for value in (seed, step, round_, sender):
        if value < 0:
            raise ValueError(f'drop key: fields must be >= 0, got {(seed, step, round_, sender)!r}')
        h = splitmix64(h ^ (int(value) & _MASK))
    return (h >> 11) * (1.0 / (1 << 53))


def packet_dropped(seed: int, step: int, round_: int, sender: int, rate: float) -> bool:
    """Whether ``sender`` drops its T-GC packet of ``(step, round_)``: ``drop_draw(...) < rate``."""
    if rate <= 0.0:
        return False
    return drop_draw(seed, step, round_, sender) < rate


def dropped_senders(seed: int, step: int, round_: int, senders: Iterable[int], rate: float) -> List[int]:
    """The robots among ``senders`` that drop their packet of ``(step, round_)``, ascending."""
    if rate <= 0.0:
        return []
    return sorted(int(j) for j in senders if packet_dropped(seed, step, round_, int(j), rate))


def count_dropped(seed: int, steps: int, rounds: int, senders: Iterable[int], rate: float) -> int:
    """Packets ``senders`` drop over steps ``0 .. steps-1`` and rounds ``0 .. rounds-1``."""
    senders = list(senders)
    if rate <= 0.0:
        return 0
    return sum(len(dropped_senders(seed, k, r, senders, rate)) for k in range(steps) for r in range(rounds))


__all__ = ['splitmix64', 'check_rate', 'drop_draw', 'packet_dropped', 'dropped_senders', 'count_dropped']
