"""A seeded mutator of valid messages: the garbage that the decoders of :mod:`mtt_msgs_py.convert` must reject.

:class:`Mutator` turns a valid message into a malformed one: truncations, bit flips, spliced and
appended bytes, edge values (NaN, inf, huge, subnormal, non-integer) in the payload and the
preamble, wrong layouts and labels, asymmetric or indefinite covariances, another payload kind,
random bytes, big-endian CDR, and in ROS message objects any field set to an edge value of its
type. Used by the decoder fuzz test and by the live fuzzer node
(:mod:`mtt_bringup.fuzzer_ros`), which also needs :func:`rejected_by_all`: only what every
decoder of a topic rejects is sent, so a message that happens to be valid never changes a run.
"""

from __future__ import annotations

import array
import math
import struct
from dataclasses import dataclass
from typing import Callable, List, Optional, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, String

from base_station.graphs import line_graph, metropolis_hastings
from mtt_msgs_py import cdr, topics
from mtt_msgs_py import convert as cv
from mtt_msgs_py.errors import DecodeError
from mtt_msgs_py.types import (Configuration, Estimate, GaussianMixture, Measurements, SensorQuality, TGCPacket,
                               Waypoints)

def special_floats(n: int, min_epoch: int, rounds: int) -> tuple:
    """Float values at the edges of what the decoders accept (non-finite, huge, subnormal, signed
    zeros, beyond 2^53, and the team size, epoch and round limits)."""
    return (math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308, 1e200, -1e200, 5e-324, -5e-324,
            0.0, -0.0, -1.0, 0.5, 1.5, 2.0 ** 53, 2.0 ** 53 + 2, 2.0 ** 63, 2.0 ** 64, 1e20, -2.0 ** 31,
            float(n), float(n - 1), float(min_epoch - 1), float(rounds), 4.0 - 1e-12)


SPECIAL_U32 = (0, 1, 2, 3, 4, 5, 7, 8, 21, 255, 2 ** 16, 2 ** 31 - 1, 2 ** 31, 2 ** 32 - 2, 2 ** 32 - 1)
SPECIAL_STRINGS = ('', 'x', ' ', 'robot_0', 'robot_4', 'robot_5', 'robot_99', 'robot_-1', 'robot_01', 'robot_',
                   'robot_\u0663', 'base_station', 'world', 'map', 'odom', 'map;epoch=', 'map;epoch=1',
                   'map;epoch=0', 'map;epoch=-1', 'map;epoch=01', 'map;epoch=' + '9' * 40, 'map;epoch=1;x',
                   'robot_2;missed=3', 'robot_2;missed=-1', 'robot_2;epoch=1;epoch=2', 'robot_2;lost=1',
                   'base_station;epoch=' + '9' * 30, 'robot_0/sensor_quality', 'robot_9/sensor_quality',
                   'robot_x/sensor_quality', 'robot_1/sensor', 'nan', 'inf', '-inf', '1e999', '-3', '0', '00',
                   '1.5', '\u0663', '+1', ' 1', '1 ', '0x10', 'trace_R', 'robot', 'step', '{', '}', '{}', '[]',
                   'null', '"x"', '{"a":NaN}', '{"a":Infinity}', '{"a":1e999}', '[' * 4000, '{"a":' * 4000,
                   '\x00', '\u00e9\u4e2d', 'a' * 5000)
INT_RANGES = {'int8': (-2 ** 7, 2 ** 7 - 1), 'uint8': (0, 2 ** 8 - 1), 'int16': (-2 ** 15, 2 ** 15 - 1),
              'uint16': (0, 2 ** 16 - 1), 'int32': (-2 ** 31, 2 ** 31 - 1), 'uint32': (0, 2 ** 32 - 1),
              'int64': (-2 ** 63, 2 ** 63 - 1), 'uint64': (0, 2 ** 64 - 1)}


def encode_cdr(order: str, labels, sizes, strides, data_offset: int, data: np.ndarray) -> bytes:
    """A Float64MultiArray in classic CDR of either byte order, written from the wire format
    (independently of :mod:`mtt_msgs_py.cdr`)."""
    out = bytearray(b'\x00\x01\x00\x00' if order == '<' else b'\x00\x00\x00\x00')

    def align(k: int) -> None:
        out.extend(b'\x00' * (-(len(out) - 4) % k))

    out += struct.pack(order + 'I', len(labels))
    for label, size, stride in zip(labels, sizes, strides):
        text = label.encode('utf-8') + b'\x00'
        out += struct.pack(order + 'I', len(text)) + text
        align(4)
        out += struct.pack(order + 'II', size, stride)
    out += struct.pack(order + 'II', data_offset, len(data))
    align(8)
    out += np.asarray(data, dtype=order + 'f8').tobytes()
    return bytes(out)


class Mutator:
    """Seeded mutations of valid messages; ``last`` names the mutation that produced the last one.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness (the same seed, the same mutations).
    others : sequence of Float64MultiArray
        Valid payloads of every kind, swapped in by :meth:`other_kind`.
    n, min_epoch, rounds : int
        Team size, lowest epoch and consensus rounds the decoders are given: edge values of the
        preamble's integers are drawn around them.
    """

    def __init__(self, rng: np.random.Generator, others: Sequence[Float64MultiArray], n: int = 5,
                 min_epoch: int = 1, rounds: int = 3) -> None:
        self.rng = rng
        self.last = ''
        self.n, self.min_epoch, self.rounds = int(n), int(min_epoch), int(rounds)
        self.special_floats = special_floats(self.n, self.min_epoch, self.rounds)
        self._undo: list = []
        self._fields: dict = {}
        self._leaf_cache: dict = {}
        #: Valid payloads of every kind (first label, CDR bytes): what :meth:`other_kind` swaps in.
        self.others = [(s.layout.dim[0].label, serialize_message(s)) for s in others]

    def choice(self, seq):
        return seq[int(self.rng.integers(len(seq)))]

    # ---- Float64MultiArray payloads (bytes, as raw subscriptions deliver them)

    def f64(self, raw: bytes) -> object:
        ops = [self.truncate, self.bitflip, self.word, self.splice, self.append, self.value, self.value,
               self.value, self.integer, self.integer, self.layout, self.layout, self.matrix, self.other_kind,
               self.random_bytes, self.big_endian]
        op = self.choice(ops)
        names = [op.__name__]
        out = op(raw)
        # a second or third mutation on top, some of the time
        while isinstance(out, bytes) and self.rng.random() < 0.25 and op not in (self.truncate, self.big_endian):
            op = self.choice([o for o in ops[1:-1] if o != self.other_kind])
            names.append(op.__name__)
            out = op(out)
        if isinstance(out, bytes) and self.rng.random() < 0.15:
            try:                 # the same garbage as a message object (the non-raw path)
                out = deserialize_message(out, Float64MultiArray)
                names.append('as_message')
            except Exception:    # noqa: BLE001 - bytes rclpy cannot deserialise stay bytes
                pass
        self.last = '+'.join(names)
        return out

    def truncate(self, raw: bytes) -> bytes:
        return raw[:int(self.rng.integers(len(raw)))]

    def bitflip(self, raw: bytes) -> bytes:
        b = bytearray(raw)
        for _ in range(int(self.rng.integers(1, 6))):
            b[int(self.rng.integers(len(b)))] ^= 1 << int(self.rng.integers(8))
        return bytes(b)

    def word(self, raw: bytes) -> bytes:
        """An aligned uint32 of the layout (ndims, lengths, sizes, strides, offset, count)."""
        b = bytearray(raw)
        head = min(len(b) - 4, 120)
        pos = 4 + 4 * int(self.rng.integers(max(1, head // 4)))
        b[pos:pos + 4] = struct.pack('<I', self.choice(SPECIAL_U32) if self.rng.random() < 0.8
                                     else int(self.rng.integers(2 ** 32)))
        return bytes(b)

    def splice(self, raw: bytes) -> bytes:
        pos = int(self.rng.integers(len(raw)))
        if self.rng.random() < 0.5:
            return raw[:pos] + raw[pos + int(self.rng.integers(1, 9)):]
        return raw[:pos] + bytes(self.rng.integers(0, 256, int(self.rng.integers(1, 9)), dtype=np.uint8)) + raw[pos:]

    def append(self, raw: bytes) -> bytes:
        return raw + bytes(self.rng.integers(0, 256, int(self.rng.integers(1, 40)), dtype=np.uint8))

    def _parts(self, raw: bytes):
        layout, data = cdr.decode(raw)
        return list(layout.labels), list(layout.sizes), list(layout.strides), layout.data_offset, data.copy()

    def _reencode(self, labels, sizes, strides, off, data) -> bytes:
        u32 = 2 ** 32 - 1
        return encode_cdr('<', labels, [v & u32 for v in sizes], [v & u32 for v in strides], off & u32, data)

    def value(self, raw: bytes) -> bytes:
        try:
            labels, sizes, strides, off, data = self._parts(raw)
        except DecodeError:
            return raw
        if data.size:
            for _ in range(int(self.rng.integers(1, 3))):
                data[int(self.rng.integers(data.size))] = self.choice(self.special_floats)
        return self._reencode(labels, sizes, strides, off, data)

    def integer(self, raw: bytes) -> bytes:
        """A preamble entry (sender, step, round, epoch, ...) set to an edge of its range."""
        try:
            labels, sizes, strides, off, data = self._parts(raw)
        except DecodeError:
            return raw
        if off and data.size >= off:
            k = int(self.rng.integers(off))
            data[k] = self.choice((-1.0, float(self.n), float(self.n) - 0.5, float(self.min_epoch - 1), float(self.rounds),
                                   data[k] + 0.5, data[k] + 1, 2.0 ** 53 + 2, 1e300, -0.0, 0.0, 7.0))
        return self._reencode(labels, sizes, strides, off, data)

    def layout(self, raw: bytes) -> bytes:
        try:
            labels, sizes, strides, off, data = self._parts(raw)
        except DecodeError:
            return raw
        what = int(self.rng.integers(8))
        if what == 0 and labels:
            i = int(self.rng.integers(len(labels)))
            labels[i] = self.choice(('', 'x', labels[i] + ' ', labels[i].upper(), 'tgc_component', 'row',
                                     'estimate_component', 'measurement', 'target', '\u00e9'))
        elif what == 1 and sizes:
            i = int(self.rng.integers(len(sizes)))
            sizes[i] = self.choice(SPECIAL_U32)
        elif what == 2 and sizes:             # sizes and strides consistent, data not
            i = 0
            sizes[i] = self.choice(SPECIAL_U32)
            strides[i] = min(2 ** 32 - 1, math.prod(sizes))
        elif what == 3 and strides:
            i = int(self.rng.integers(len(strides)))
            strides[i] = self.choice(SPECIAL_U32)
        elif what == 4:
            off = self.choice(SPECIAL_U32)
        elif what == 5:                       # one dimension more or fewer
            if labels and self.rng.random() < 0.5:
                labels, sizes, strides = labels[:-1], sizes[:-1], strides[:-1]
            else:
                labels, sizes, strides = labels + ['extra'], sizes + [1], strides + [1]
        elif what == 6:                       # data shorter or longer than the layout says
            data = data[:int(self.rng.integers(data.size + 1))] if self.rng.random() < 0.5 \
                else np.concatenate([data, self.rng.normal(size=int(self.rng.integers(1, 30)))])
        else:                                 # one more row, consistent layout, random values
            if len(sizes) >= 2 and math.prod(sizes[1:]) <= 64:
                row = math.prod(sizes[1:])
                sizes[0] += 1
                strides[0] = math.prod(sizes)
                data = np.concatenate([data, self.rng.normal(size=row) * self.choice((1.0, 1e3, 1e200))])
        return self._reencode(labels, sizes, strides, off, data)

    def matrix(self, raw: bytes) -> bytes:
        """A covariance (or R, or the weights) made asymmetric, indefinite or huge."""
        try:
            labels, sizes, strides, off, data = self._parts(raw)
        except DecodeError:
            return raw
        body = data[off:]
        if len(sizes) == 2 and sizes[1] == cv.GM_COLUMNS and sizes[0] and body.size == sizes[0] * cv.GM_COLUMNS:
            rows = body.reshape(sizes[0], cv.GM_COLUMNS)
            r = int(self.rng.integers(sizes[0]))
            cov = rows[r, 5:].reshape(4, 4)
            i, j = self.rng.integers(4, size=2)
        elif labels[:1] == ['measurement'] and data.size >= 18:
            cov = data[14:18].reshape(2, 2)
            i, j = self.rng.integers(2, size=2)
        elif len(sizes) == 3 and sizes[1] == sizes[2] and body.size == math.prod(sizes) and body.size:
            cov = body.reshape(sizes)[int(self.rng.integers(sizes[0]))]
            i, j = self.rng.integers(sizes[1], size=2)
        else:
            return raw
        how = int(self.rng.integers(5))
        if how == 0:
            cov[i, j] += self.choice((1e-3, 1.0, -5.0, 1e-12))
        elif how == 1:
            cov[i, i] = self.choice((0.0, -1.0, -1e-300, 1e-300))
        elif how == 2:
            cov *= self.choice((-1.0, 0.0, 1e200, 1e300, 1e-320))
        elif how == 3:
            cov[i, j] = cov[j, i] = self.choice((1e200, -1e200, 1e154, 1e308))
        else:
            cov[:] = self.choice((math.nan, 1e308))
        return self._reencode(labels, sizes, strides, off, data)

    def other_kind(self, raw: bytes) -> bytes:
        try:
            first = cdr.decode(raw)[0].labels[:1]
        except DecodeError:
            first = ()
        return self.choice([b for label, b in self.others if (label,) != first])

    def random_bytes(self, raw: bytes) -> bytes:
        head = self.choice((b'\x00\x01\x00\x00', b'\x00\x00\x00\x00', b'\x00\x03\x00\x00', b''))
        return head + bytes(self.rng.integers(0, 256, int(self.rng.integers(0, 200)), dtype=np.uint8))

    def big_endian(self, raw: bytes) -> bytes:
        return encode_cdr('>', *self._parts(raw))

    # ---- ROS message objects (mutated in place, then put back by restore(): no copies)

    def ros(self, msg: object, raw: bytes) -> object:
        """A mutation of ``msg`` (whose serialization is ``raw``); call :meth:`restore` after use."""
        r = self.rng.random()
        if r < 0.04:
            self.last = 'wrong_type'
            return self.choice((None, 3.0, 'x', b'', b'\x00\x01\x00\x00', Header(), String(data='{}'), Clock(),
                                PoseArray(), Float64MultiArray(), DiagnosticArray(), JointState(), PoseStamped()))
        if r < 0.25:
            self.last = 'wire_bytes'
            bad = self.choice((self.truncate, self.bitflip, self.splice, self.append, self.word))(raw)
            try:
                return deserialize_message(bad, type(msg))
            except Exception:  # noqa: BLE001 - rclpy refuses it before any callback would see it
                pass
        leaves = self._leaf_cache.get(id(msg))
        if leaves is None:  # the structure is the sample's own: mutations are undone
            leaves = self._leaf_cache[id(msg)] = self._leaves(msg)
        names = [self._field(*self.choice(leaves)) for _ in range(int(self.rng.integers(1, 4)))]
        self.last = '+'.join(names)
        return msg

    def restore(self) -> None:
        """Undo the in-place mutations of the last :meth:`ros`, latest first."""
        while self._undo:
            owner, name, old = self._undo.pop()
            setattr(owner, name, old)

    def _leaves(self, msg: object, prefix: str = '') -> list:
        cls = type(msg)
        fields = self._fields.get(cls)
        if fields is None:
            fields = self._fields[cls] = list(cls.get_fields_and_field_types().items())
        out = []
        for name, kind in fields:
            path = f'{prefix}{name}'
            if kind.startswith('sequence<'):
                out.append((msg, name, kind, path))
                if '/' in kind:
                    for i, item in enumerate(getattr(msg, name)):
                        out += self._leaves(item, f'{path}[{i}].')
            elif '/' in kind:
                out += self._leaves(getattr(msg, name), path + '.')
            else:
                out.append((msg, name, kind, path))
        return out

    def _set(self, owner: object, name: str, value: object) -> None:
        self._undo.append((owner, name, getattr(owner, name)))
        setattr(owner, name, value)

    def _field(self, owner: object, name: str, kind: str, path: str) -> str:
        value = getattr(owner, name)
        if kind.startswith('sequence<'):
            items = list(value)
            inner = kind[len('sequence<'):-1]
            how = int(self.rng.integers(5))
            if how == 0:
                items = items[:int(self.rng.integers(len(items) + 1))]
            elif how == 1 and items:
                items.insert(int(self.rng.integers(len(items) + 1)), items[int(self.rng.integers(len(items)))])
            elif how == 2:
                items = items[::-1]
            elif how == 3 and items and inner in ('double', 'string'):
                items[int(self.rng.integers(len(items)))] = self._scalar(inner)
            else:
                items = items * int(self.rng.integers(2, 4))
            self._set(owner, name, array.array('d', [float(v) for v in items]) if inner == 'double' else items)
            return f'{path}:seq{how}'
        self._set(owner, name, self._scalar(kind, value))
        return path

    def _scalar(self, kind: str, old: object = None) -> object:
        if kind in ('double', 'float64', 'float', 'float32'):
            return float(self.choice(self.special_floats)) if kind in ('double', 'float64') else float(
                self.choice((math.nan, math.inf, -1.0, 0.0, 1e30)))
        if kind == 'string':
            if isinstance(old, str) and old and self.rng.random() < 0.3:
                i = int(self.rng.integers(len(old)))
                return old[:i] + self.choice(('', '0', '9', ';', '=', '/', '_', '\u0663', 'x')) + old[i + 1:]
            return self.choice(SPECIAL_STRINGS)
        if kind == 'octet':
            return bytes([int(self.rng.integers(256))])
        if kind == 'boolean':
            return bool(self.rng.random() < 0.5)
        lo, hi = INT_RANGES[kind]
        return int(self.choice((lo, hi, 0, 1, -1 if lo < 0 else 2, 999_999_999, 10 ** 9, lo // 2,
                                int(self.rng.integers(lo, hi, dtype=np.int64)) if hi < 2 ** 63 else 7)))


def rejected_by_all(msg: object, decoders: Sequence[Callable[[object], object]]) -> bool:
    """Whether every decoder in ``decoders`` raises :class:`DecodeError` on ``msg``.

    Any other exception is let through: a decoder that raises one is the bug the fuzz exists
    to find.
    """
    for decode in decoders:
        try:
            decode(msg)
        except DecodeError:
            continue
        return False
    return True




# ------------------------------------------------------------------ garbage for a live team


@dataclass(frozen=True)
class FuzzTarget:
    """A topic the team subscribes to, and what its subscribers do with a message.

    Attributes
    ----------
    topic : str
        Absolute topic name.
    msg_type : type
        Its message class.
    samples : tuple
        Valid messages of ``msg_type`` that the mutations start from.
    decoders : tuple of callables
        Every subscriber's decoder call, in its loosest form (the lowest epoch a node may
        expect): a message all of them reject is rejected by every subscriber in any state.
    raw_only : bool
        Every subscriber takes the CDR bytes (``raw=True``); else some take a message object,
        which rclpy deserializes first (bytes it cannot deserialize are dropped by rclpy and never
        reach a decoder, so they are not sent).
    """

    topic: str
    msg_type: type
    samples: tuple
    decoders: tuple
    raw_only: bool = False


def _mixture(rng: np.random.Generator, m: int) -> GaussianMixture:
    a = rng.normal(size=(m, 4, 4))
    covs = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(4)
    return GaussianMixture(rng.random(m) + 0.1, rng.normal(scale=30.0, size=(m, 4)),
                           0.5 * (covs + np.swapaxes(covs, 1, 2)))


def _line(n: int) -> Configuration:
    """The line graph with Metropolis-Hastings weights."""
    adj = line_graph(n)
    return Configuration(epoch=1, start_step=3, adjacency=adj, weights=metropolis_hastings(adj))


def team_targets(n: int, rounds: int, period_ns: int, rng: np.random.Generator) -> List[FuzzTarget]:
    """Every topic a team of ``n`` subscribes to with a decoder, with valid samples and the
    subscribers' decoder calls (those of the tracker, base station and world nodes).

    ``/clock`` (read by rclpy's time source) and ``/team/ready`` (the ready barrier) have no
    decoder to reject a message with and are left out.

    Parameters
    ----------
    n : int
        Team size (>= 1).
    rounds : int
        Consensus rounds ``L`` (the trackers' ``max_round``).
    period_ns : int
        The run's step period [ns], with which the world decodes the done markers and the base
        station the poses (the base station decodes the reports, and the world the waypoints,
        with the default period :data:`mtt_msgs_py.convert.STEP_PERIOD_NS`, as their nodes do).
    rng : numpy.random.Generator
        Draws the samples' values.
    """
    if int(n) != n or n < 1:
        raise ValueError(f'n: must be a positive integer, got {n!r}')
    if int(rounds) != rounds or rounds < 1:
        raise ValueError(f'rounds: must be a positive integer, got {rounds!r}')
    if int(period_ns) != period_ns or period_ns < 1:
        raise ValueError(f'period_ns: must be a positive integer, got {period_ns!r}')
    n, rounds, period_ns = int(n), int(rounds), int(period_ns)
    default = cv.STEP_PERIOD_NS
    out = []
    for i in range(n):
        packets = [TGCPacket(i, 4 + k, k % rounds, 1, float(rng.random() * 3), _mixture(rng, m))
                   for k, m in enumerate((0, 1, 3))]
        out.append(FuzzTarget(topics.tgc_topic(i), Float64MultiArray, tuple(cv.tgc_packet_to_msg(p) for p in packets),
                              (lambda m: cv.tgc_packet_from_msg(m, n, max_round=rounds),), raw_only=True))
        scans = [Measurements(robot=i, step=5 + q, z=rng.normal(scale=20.0, size=(q, 2)), H=np.eye(2, 4),
                              R=np.eye(2) * (1.0 + rng.random()), position=rng.normal(size=3) * 10.0,
                              fov_radius=20.0) for q in (0, 2, 5)]
        out.append(FuzzTarget(topics.measurements_topic(i), Float64MultiArray,
                              tuple(cv.measurements_to_msg(s, epoch=1) for s in scans),
                              (lambda m: cv.measurements_with_epoch_from_msg(m, n),), raw_only=True))
        estimates = [Estimate(i, 6 + k, 1, float(rng.random() * 3), _mixture(rng, m)) for k, m in enumerate((0, 2))]
        out.append(FuzzTarget(topics.estimate_topic(i), Float64MultiArray, tuple(cv.estimate_to_msg(e) for e in estimates),
                              (lambda m: cv.estimate_from_msg(m, n),)))
        out.append(FuzzTarget(topics.done_topic(i), Header, (cv.done_to_msg(topics.robot_ns(i), 7, period_ns, missed=0),),
                              (lambda m: cv.done_from_msg(m, n, period_ns),)))
    out.append(FuzzTarget(topics.BASE_STATION_DONE, Header,
                          (cv.done_to_msg(topics.BASE_STATION_NAME, 7, period_ns, epoch=1),),
                          (lambda m: cv.done_from_msg(m, n, period_ns),)))
    out.append(FuzzTarget(topics.CONFIGURATION, Float64MultiArray, (cv.configuration_to_msg(_line(n)),),
                          (lambda m: cv.configuration_from_msg(m, n),)))
    qualities = [SensorQuality(j, 8, 1.0 + j) for j in range(n)]
    out.append(FuzzTarget(topics.DIAGNOSTICS, DiagnosticArray,
                          (cv.sensor_quality_to_msg(qualities, default, degraded=[0]),),
                          (lambda m: cv.sensor_quality_from_msg(m, n, default),)))
    positions = rng.normal(size=(n, 3)) * 20.0
    out.append(FuzzTarget(topics.ROBOT_POSES, PoseArray, (cv.robot_poses_to_msg(8, positions, period_ns),),
                          (lambda m: cv.robot_poses_from_msg(m, n, period_ns),)))
    out.append(FuzzTarget(topics.WAYPOINTS, PoseArray, (cv.waypoints_to_msg(Waypoints(1, positions), 8, default),),
                          (lambda m: cv.waypoints_from_msg(m, n, period_ns=default),)))
    out.append(FuzzTarget(topics.DECISION, String,
                          (cv.decision_to_msg({'step': 8, 'robot': 0, 'edges': [[0, 1]], 'objective': 1.5,
                                               'status': 'optimal'}),), (cv.decision_from_msg,)))
    # the world's latched losses, read by every tracker and the base station
    losses = ([], [{'step': 9, 'robot': n - 1, 'detected': cv.LOSS_DETECTIONS[0]}])
    out.append(FuzzTarget(topics.LOSSES, String, tuple(cv.losses_to_msg(e) for e in losses),
                          (lambda m: cv.losses_from_msg(m, n),)))
    return out


class Garbage:
    """Malformed messages for :class:`FuzzTarget` s, drawn by :class:`Mutator` from their samples.

    :meth:`draw` returns the CDR bytes of a mutation that every decoder of the target rejects
    (:func:`rejected_by_all`), on the bytes for raw subscribers and on the message rclpy
    deserializes from them for the others; mutations that some decoder accepts, that rclpy
    cannot serialize, or (for a target that is not raw-only) that rclpy cannot deserialize are
    drawn again.

    The draws are seeded, up to the CDR padding bytes of the messages rclpy serializes (it
    leaves them uninitialised; no decoder reads them).

    Parameters
    ----------
    targets : sequence of FuzzTarget
        What may be asked for.
    rng : numpy.random.Generator
        The only source of randomness.
    n, rounds : int
        Team size and consensus rounds (edge values of the mutations).
    """

    #: Mutations tried per message before :meth:`draw` gives up.
    MAX_TRIES = 1000

    def __init__(self, targets: Sequence[FuzzTarget], rng: np.random.Generator, n: int, rounds: int) -> None:
        others = [s for t in targets if t.msg_type is Float64MultiArray for s in t.samples]
        self.mutator = Mutator(rng, others, n=n, min_epoch=0, rounds=rounds)
        self.rng = rng
        self._raw = {id(s): serialize_message(s) for t in targets for s in t.samples}
        #: Mutations drawn and found valid by some decoder (so not sent), per topic.
        self.accepted: dict = {}

    def _candidate(self, target: FuzzTarget) -> Optional[bytes]:
        sample = target.samples[int(self.rng.integers(len(target.samples)))]
        raw = self._raw[id(sample)]
        m = self.mutator
        if target.msg_type is Float64MultiArray:
            bad = m.f64(raw)
            if isinstance(bad, bytes):
                return bad
            try:
                return serialize_message(bad)
            except Exception:  # noqa: BLE001 - rclpy refuses to serialize it: nothing to send
                return None
        try:
            bad = m.ros(sample, raw)
            if not isinstance(bad, target.msg_type):
                return None             # another type: a typed publisher cannot send it
            return serialize_message(bad)
        except Exception:  # noqa: BLE001 - a field value rclpy cannot serialize
            return None
        finally:
            m.restore()

    def draw(self, target: FuzzTarget) -> bytes:
        """CDR bytes of a ``target.msg_type`` message that every decoder of ``target`` rejects.

        Raises
        ------
        RuntimeError
            If :attr:`MAX_TRIES` mutations in a row were all accepted or unsendable.
        """
        for _ in range(self.MAX_TRIES):
            data = self._candidate(target)
            if data is None:
                continue
            if target.msg_type is Float64MultiArray:
                if not rejected_by_all(data, target.decoders):
                    self.accepted[target.topic] = self.accepted.get(target.topic, 0) + 1
                    continue
                try:
                    cdr.decode(data)
                except DecodeError:     # not a well-formed Float64MultiArray: rclpy could not take it
                    if target.raw_only:
                        return data
                    continue
            try:
                msg = deserialize_message(data, target.msg_type)
            except Exception:  # noqa: BLE001 - bytes rclpy drops before any decoder
                if target.raw_only:
                    return data
                continue
            if rejected_by_all(msg, target.decoders):
                return data
            self.accepted[target.topic] = self.accepted.get(target.topic, 0) + 1
        raise RuntimeError(f'{target.topic}: no rejected mutation in {self.MAX_TRIES} tries')


__all__ = ['SPECIAL_U32', 'SPECIAL_STRINGS', 'INT_RANGES', 'special_floats', 'encode_cdr', 'Mutator',
           'rejected_by_all', 'FuzzTarget', 'team_targets', 'Garbage']
