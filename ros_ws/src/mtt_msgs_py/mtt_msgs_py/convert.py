"""Domain types (:mod:`mtt_msgs_py.types`) <-> common_interfaces messages.

Pure functions: no ``rclpy.init`` needed, nothing logged. Encoders take validated domain
objects; decoders validate *everything* (sizes, labels, NaN/inf, symmetric positive definite
covariances, sender within the team, stale epochs) and raise only
:class:`mtt_msgs_py.errors.DecodeError`, whose ``.field`` names the offending field.

Float64 payloads travel bit-exactly: arrays are copied into ``Float64MultiArray.data`` with
``array.array('d', arr.tobytes())`` and read back with ``np.frombuffer``; floats inside strings
(diagnostic values, JSON) use ``repr``, which round-trips every float64.

The hot Float64MultiArray payloads also have ``*_to_cdr`` encoders returning the serialized
message (:mod:`mtt_msgs_py.cdr`), and every Float64MultiArray decoder takes either the message
or those bytes (what a ``raw=True`` subscription delivers), through one validating path.

Sim time: step ``k`` is stamped ``k * period_ns`` nanoseconds (``period_ns`` defaults to
:data:`STEP_PERIOD_NS`, 1 s). The package README documents every layout.
"""

from __future__ import annotations

import array
import functools
import json
import math
import struct
from dataclasses import dataclass
from typing import Callable, Iterable, Optional, Protocol, Sequence, Tuple, TypeVar, Union

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, String

from . import cdr, topics
from .errors import DecodeError
from .types import (MEAS_DIM, POSITION_DIM, STATE_DIM, Configuration, Estimate, GaussianMixture,
                    Measurements, RelayedSet, SensorQuality, TGCPacket, TruthSnapshot, Waypoints,
                    check_covariances)

#: Default sim-time length of one step [ns].
STEP_PERIOD_NS = 1_000_000_000
#: Frame of every pose, marker and waypoint.
MAP_FRAME = 'map'

#: Columns of one Gaussian-component row: weight, mean (4), covariance (4x4, row-major).
GM_COLUMNS = 1 + STATE_DIM + STATE_DIM * STATE_DIM
GM_COLUMN_LABEL = 'w,x,y,vx,vy,P00..P33'
TGC_LABELS = ('tgc_component', GM_COLUMN_LABEL)
TGC_PREAMBLE = ('sender', 'step', 'round', 'epoch', 'cardinality')
ESTIMATE_LABELS = ('estimate_component', GM_COLUMN_LABEL)
ESTIMATE_PREAMBLE = ('robot', 'step', 'epoch', 'cardinality')
MEASUREMENT_LABELS = ('measurement', 'zx,zy')
MEASUREMENT_PREAMBLE = ('robot', 'step', 'fov_radius', 'position.x', 'position.y', 'position.z',
                        'H00', 'H01', 'H02', 'H03', 'H10', 'H11', 'H12', 'H13',
                        'R00', 'R01', 'R10', 'R11', 'epoch')
TRUTH_LABELS = ('target', 'id,x,y,vx,vy')
TRUTH_PREAMBLE = ('step',)
CONFIGURATION_LABELS = ('weights|adjacency', 'row', 'col')
CONFIGURATION_PREAMBLE = ('epoch', 'start_step', 'n')

#: DiagnosticStatus naming of sensor-quality reports: ``robot_<i>/sensor_quality``.
SENSOR_QUALITY_SUFFIX = '/sensor_quality'
WAYPOINTS_FRAME_PREFIX = MAP_FRAME + ';epoch='
#: Separates the optional ``key=value`` fields of a done marker's frame_id from the sender.
DONE_FIELD_SEPARATOR = ';'
#: The fields a done marker may carry (:func:`done_to_msg`).
DONE_FIELDS = ('epoch', 'missed')

_MAX_INT = 2 ** 53  # integers travel as float64 in the preambles
_MAX_TIME_NS = 2 ** 31 * 1_000_000_000  # Time.sec is an int32
_T = TypeVar('_T')


@dataclass(frozen=True)
class DoneMarker:
    """``sender`` (``'robot_<i>'``, ``'base_station'`` or ``'world'``) finished step ``step``.

    ``robot`` is the robot index for a tracker, ``None`` otherwise; ``epoch`` the configuration
    epoch the base station announces for the next step; ``missed`` the neighbour packets a tracker
    fused without in this step (``None``: not reported).
    """

    sender: str
    step: int
    robot: Optional[int]
    epoch: Optional[int] = None
    missed: Optional[int] = None


@dataclass(frozen=True)
class RobotPoses:
    """Every robot's position (n, 3) [m] at step ``step``."""

    step: int
    positions: np.ndarray


def _decoder(fn: Callable[..., _T]) -> Callable[..., _T]:
    """Guarantee the decoder contract: whatever goes wrong surfaces as a DecodeError."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except DecodeError:
            raise
        except (ValueError, TypeError, AttributeError, IndexError, KeyError, OverflowError,
                UnicodeError, struct.error, np.linalg.LinAlgError) as exc:
            raise DecodeError('message', f'malformed ({type(exc).__name__}: {exc})') from None

    return wrapper


def _from_value_error(prefix: str, exc: ValueError) -> DecodeError:
    """Re-raise a domain constructor's ``'field: why'`` ValueError as a DecodeError."""
    text = str(exc)
    field, sep, why = text.partition(': ')
    if not sep:
        field, why = '', text
    return DecodeError(f'{prefix}.{field}' if field else prefix, why)


# ---------------------------------------------------------------------------------------------
# Sim time


def step_to_time(step: int, period_ns: int = STEP_PERIOD_NS) -> Time:
    """``builtin_interfaces/Time`` of step ``step``: ``t = step * period_ns`` [ns], exact."""
    if int(step) != step or step < 0:
        raise ValueError(f'step: must be a non-negative integer, got {step!r}')
    if int(period_ns) != period_ns or period_ns <= 0:
        raise ValueError(f'period_ns: must be a positive integer, got {period_ns!r}')
    ns = int(step) * int(period_ns)
    if ns >= _MAX_TIME_NS:
        raise ValueError(f'step: {step} * {period_ns} ns overflows builtin_interfaces/Time (int32 seconds)')
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def time_to_ns(stamp: Time) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def time_to_step(stamp: Time, period_ns: int = STEP_PERIOD_NS, field: str = 'header.stamp') -> int:
    """Inverse of :func:`step_to_time`; DecodeError unless ``stamp`` is a step boundary."""
    ns = time_to_ns(stamp)
    if ns < 0 or stamp.nanosec >= 1_000_000_000:
        raise DecodeError(field, f'invalid time {stamp.sec}.{stamp.nanosec:09d}')
    step, rem = divmod(ns, int(period_ns))
    if rem:
        raise DecodeError(field, f'{ns} ns is not a multiple of the step period {period_ns} ns')
    return step


def clock_msg(step: int, period_ns: int = STEP_PERIOD_NS) -> Clock:
    """``rosgraph_msgs/Clock`` for the start of step ``step``."""
    return Clock(clock=step_to_time(step, period_ns))


@_decoder
def clock_to_step(msg: Clock, period_ns: int = STEP_PERIOD_NS) -> int:
    """Step of a ``/clock`` tick."""
    return time_to_step(msg.clock, period_ns, 'clock')


# ---------------------------------------------------------------------------------------------
# Float64MultiArray packing


#: What a Float64MultiArray decoder accepts: the message, or its CDR bytes (``raw=True``).
F64Array = Union[Float64MultiArray, bytes]


def _shape_strides(body: np.ndarray) -> tuple:
    shape = tuple(int(d) for d in body.shape)
    return shape, tuple(math.prod(shape[i:]) for i in range(len(shape)))


def _pack(preamble: Sequence[float], body: np.ndarray, labels: Sequence[str]) -> Float64MultiArray:
    """Float64MultiArray with ``preamble`` in front (skipped by ``data_offset``) and ``body``."""
    body = np.ascontiguousarray(body, dtype=np.float64)
    shape, strides = _shape_strides(body)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=shape[i], stride=strides[i])
                      for i, label in enumerate(labels)]
    msg.layout.data_offset = len(preamble)
    head = np.asarray(preamble, dtype=np.float64)
    msg.data = array.array('d', head.tobytes() + body.tobytes())
    return msg


def _pack_cdr(preamble: Sequence[float], body: np.ndarray, labels: Sequence[str]) -> bytes:
    """The CDR bytes of :func:`_pack`'s message (as ``serialize_message`` gives them)."""
    body = np.asarray(body, dtype=np.float64)
    head = np.asarray(preamble, dtype=np.float64).reshape(-1)
    template = _template(tuple(labels), head.size, tuple(int(d) for d in body.shape[1:]))
    return template.encode(body.shape[0], np.concatenate([head, body.reshape(-1)]))


def _layout(msg: F64Array) -> tuple:
    """``(labels, sizes, strides, data_offset, data (float64 view))`` of a message or its bytes."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        layout, data = cdr.decode(msg)
        return layout.labels, layout.sizes, layout.strides, layout.data_offset, data
    if not isinstance(msg, Float64MultiArray):
        raise DecodeError('message', f'expected std_msgs/Float64MultiArray or its CDR bytes, '
                                     f'got {type(msg).__name__}')
    dims = msg.layout.dim
    data = np.frombuffer(msg.data, dtype=np.float64) if isinstance(msg.data, array.array) \
        else np.asarray(msg.data, dtype=np.float64)
    return ([d.label for d in dims], [d.size for d in dims], [d.stride for d in dims],
            msg.layout.data_offset, data)


@functools.lru_cache(maxsize=64)
def _template(labels: tuple, p: int, trailing: tuple) -> cdr.Template:
    return cdr.Template(labels, trailing, p)


def _unpack(msg: F64Array, labels: Sequence[str], preamble: Sequence[str],
            trailing: Sequence[Optional[int]], copy: bool = True, fast: bool = True) -> tuple:
    """Validate layout and finiteness; return ``(preamble (p,), body of shape from the dims)``.

    ``msg`` is a Float64MultiArray or its CDR bytes: both take this one validating path.
    ``trailing`` gives the required size of every dimension after the first (``None`` = any).
    With ``copy=False`` the body may be a read-only view on ``msg``'s buffer. Bytes of exactly
    the expected layout are recognised by a :class:`cdr.Template` (``fast``); anything else
    goes through :func:`cdr.decode` and the checks below, which name the field.
    """
    p = len(preamble)
    if fast and type(msg) is bytes and None not in trailing:
        hit = _template(tuple(labels), p, tuple(trailing)).match(msg)
        if hit is not None:
            m, data = hit
            return _split(data, p, [m, *trailing], preamble, copy)
    got_labels, sizes, strides, data_offset, data = _layout(msg)
    if len(got_labels) != len(labels):
        raise DecodeError('layout.dim', f'expected {len(labels)} dimensions, got {len(got_labels)}')
    shape = []
    for i, (got, label) in enumerate(zip(got_labels, labels)):
        if got != label:
            raise DecodeError(f'layout.dim[{i}].label', f'expected {label!r}, got {got!r}')
        if i > 0 and trailing[i - 1] is not None and sizes[i] != trailing[i - 1]:
            raise DecodeError(f'layout.dim[{i}].size', f'expected {trailing[i - 1]}, got {sizes[i]}')
        shape.append(int(sizes[i]))
    for i, stride in enumerate(strides):
        want = math.prod(shape[i:])
        if stride != want:
            raise DecodeError(f'layout.dim[{i}].stride', f'expected {want}, got {stride}')
    if data_offset != p:
        raise DecodeError('layout.data_offset', f'expected {p}, got {data_offset}')
    total = p + math.prod(shape)
    if data.shape != (total,):
        raise DecodeError('data', f'expected {total} values (offset {p} + dims {shape}), got {data.size}')
    return _split(data, p, shape, preamble, copy)


def _split(data: np.ndarray, p: int, shape: list, preamble: Sequence[str], copy: bool) -> tuple:
    """Check finiteness; ``(preamble copy, body (shape))``."""
    if not np.isfinite(data).all():
        k = int(np.flatnonzero(~np.isfinite(data))[0])
        where = f'preamble.{preamble[k]}' if k < p else f'data[{k - p}]'
        raise DecodeError(where, f'NaN or inf ({data[k]!r})')
    body = data[p:].reshape(shape)
    return data[:p].copy(), body.copy() if copy else body


def _int(preamble: np.ndarray, names: Sequence[str], name: str, lo: int = 0,
         hi: Optional[int] = None) -> int:
    """Integer preamble entry ``name``, checked to lie in ``[lo, hi)``."""
    v = float(preamble[names.index(name)])
    if v != math.floor(v) or abs(v) > _MAX_INT:
        raise DecodeError(f'preamble.{name}', f'not an integer: {v!r}')
    i = int(v)
    if i < lo or (hi is not None and i >= hi):
        raise DecodeError(f'preamble.{name}', f'{i} out of range [{lo}, {hi if hi is not None else "inf"})')
    return i


def _check_epoch(epoch: int, min_epoch: int, field: str = 'preamble.epoch') -> None:
    if epoch < min_epoch:
        raise DecodeError(field, f'stale epoch {epoch} < {min_epoch}')


def _team_size(n: int) -> int:
    if int(n) != n or n < 1:
        raise ValueError(f'n: team size must be a positive integer, got {n!r}')
    return int(n)


# ---------------------------------------------------------------------------------------------
# Gaussian mixtures: T-GC packets and estimates


def _gm_body(gm: GaussianMixture) -> np.ndarray:
    m = len(gm)
    return np.concatenate([gm.weights.reshape(m, 1), gm.means.reshape(m, STATE_DIM),
                           gm.covs.reshape(m, STATE_DIM * STATE_DIM)], axis=1)


def _gm_cdr(preamble: Sequence[float], gm: GaussianMixture, labels: tuple) -> bytes:
    """CDR bytes of a mixture payload, filled in place (what ``_pack_cdr(pre, _gm_body(gm))``
    gives, without the intermediate arrays)."""
    m, p = len(gm), len(preamble)
    out = np.empty(p + m * GM_COLUMNS)
    out[:p] = preamble
    body = out[p:].reshape(m, GM_COLUMNS)
    body[:, 0] = gm.weights
    body[:, 1:1 + STATE_DIM] = gm.means.reshape(m, STATE_DIM)
    body[:, 1 + STATE_DIM:] = gm.covs.reshape(m, STATE_DIM * STATE_DIM)
    return _template(labels, p, (GM_COLUMNS,)).encode(m, out)


def _gm_from_body(body: np.ndarray, field: str) -> GaussianMixture:
    # np.array copies always: body may be a read-only view on the received bytes
    w = np.array(body[:, 0])
    means = np.array(body[:, 1:1 + STATE_DIM])
    covs = np.array(body[:, 1 + STATE_DIM:]).reshape(-1, STATE_DIM, STATE_DIM)
    if np.any(w < 0):
        k = int(np.flatnonzero(w < 0)[0])
        raise DecodeError(f'{field}.weights[{k}]', f'negative weight {w[k]!r}')
    try:
        check_covariances(f'{field}.covs', covs)
    except ValueError as exc:
        field_name, _, why = str(exc).partition(': ')
        raise DecodeError(field_name, why) from None
    return GaussianMixture.unchecked(w, means, covs)


def _cardinality(value: float) -> float:
    if value < 0:
        raise DecodeError('preamble.cardinality', f'must be >= 0, got {value!r}')
    return float(value)


#: After :data:`TGC_PREAMBLE`, a relaying packet's header: its number of relayed sets, and 1 if
#: it carries scans (0 if not).
RELAY_HEADER = ('relay_count', 'relay_scans')
#: Preamble entries of each relayed set, after the header (and the sender's scan).
RELAY_PREAMBLE = ('origin', 'cardinality', 'count')
#: A scan record's fixed entries; its ``2 count`` measurement values ``z`` follow, row-major.
SCAN_PREAMBLE = ('count', 'fov_radius', 'position.x', 'position.y', 'position.z',
                 'H00', 'H01', 'H02', 'H03', 'H10', 'H11', 'H12', 'H13', 'R00', 'R01', 'R10', 'R11')


def _scan_record(scan: Measurements) -> list:
    return [len(scan.z), scan.fov_radius, *scan.position, *scan.H.reshape(-1), *scan.R.reshape(-1),
            *scan.z.reshape(-1)]


def _tgc_preamble(packet: TGCPacket) -> list:
    head = [packet.sender, packet.step, packet.round, packet.epoch, packet.cardinality]
    if not packet.relayed and packet.scan is None:
        return head
    scans = packet.scan is not None
    head.extend((len(packet.relayed), 1.0 if scans else 0.0))
    if scans:
        head.extend(_scan_record(packet.scan))
    for r in packet.relayed:
        head.extend((r.origin, r.cardinality, len(r.tgcs)))
        if scans:
            head.extend(_scan_record(r.scan))
    return head


def _tgc_rows(packet: TGCPacket) -> GaussianMixture:
    if not packet.relayed:
        return packet.tgcs
    return GaussianMixture.concatenate([packet.tgcs, *(r.tgcs for r in packet.relayed)])


def tgc_packet_to_msg(packet: TGCPacket) -> Float64MultiArray:
    """Encode a T-GC packet: preamble ``[sender, step, round, epoch, cardinality]``, one row
    ``[w, m (4), P (16, row-major)]`` per T-GC.

    A relaying packet (relayed sets, :attr:`TGCPacket.relayed`, or a scan, :attr:`TGCPacket.scan`)
    continues the preamble with ``[relay_count, relay_scans]``, the sender's scan record if
    ``relay_scans`` is 1, then per relayed set ``[origin, cardinality, count]`` and its origin's
    scan record; the sets' ``count`` rows follow the sender's own rows, in the same order. A scan
    record is :data:`SCAN_PREAMBLE` then its ``2 count`` values ``z``. Any other packet has the
    plain layout.
    """
    return _pack(_tgc_preamble(packet), _gm_body(_tgc_rows(packet)), TGC_LABELS)


def tgc_packet_to_cdr(packet: TGCPacket) -> bytes:
    """:func:`tgc_packet_to_msg` as CDR bytes, for ``Publisher.publish`` (``publish_raw``)."""
    return _gm_cdr(_tgc_preamble(packet), _tgc_rows(packet), TGC_LABELS)


@_decoder
def tgc_packet_from_msg(msg: F64Array, n: int, min_epoch: int = 0,
                        step: Optional[int] = None, max_round: Optional[int] = None) -> TGCPacket:
    """Decode and validate a T-GC packet of a team of ``n`` robots.

    The packet's arrays are read-only, so that its receivers can share it (as the headless
    engine hands one packet object to every neighbour).

    Parameters
    ----------
    msg : Float64MultiArray or bytes
        The message, or its CDR bytes (a ``raw=True`` subscription).
    n : int
        Team size: the sender must be in ``0 .. n-1``.
    min_epoch : int
        Packets of an older configuration epoch are stale (DecodeError on ``preamble.epoch``).
    step : int, optional
        When given, the packet must belong to this step.
    max_round : int, optional
        When given, the round must be below it (``L``).
    """
    return _tgc_packet(msg, n, min_epoch, step, max_round)


def _raw_int(raw: np.ndarray, i: int, name: str, lo: int, hi: Optional[int]) -> int:
    """Entry ``i`` of an unvalidated preamble as an integer in ``[lo, hi)`` (it shapes the rest)."""
    v = float(raw[i])
    if not math.isfinite(v) or v != math.floor(v) or v < lo or (hi is not None and v >= hi):
        raise DecodeError(f'preamble.{name}', f'expected an integer in [{lo}, {hi if hi is not None else "inf"}), '
                                              f'got {v!r}')
    return int(v)


def _relay_layout(raw: np.ndarray, offset: int, n: int) -> tuple:
    """Names of a relaying packet's ``offset`` preamble values, and where its records are.

    Returns ``(names, scan, relays)``: ``scan`` is the index of the sender's scan record (or
    None), ``relays`` one ``(index of origin, index of its scan record or None)`` per set.
    """
    names = list(TGC_PREAMBLE + RELAY_HEADER)
    if offset < len(names) or raw.size < offset:
        raise DecodeError('layout.data_offset', f'expected at least {len(names)} preamble values, got {offset}')
    k = _raw_int(raw, 5, 'relay_count', 0, n)
    scans = _raw_int(raw, 6, 'relay_scans', 0, 2) == 1

    def scan_record(prefix: str) -> int:
        start = len(names)
        if start >= offset:
            raise DecodeError('layout.data_offset', f'the preamble ends before {prefix}')
        q = _raw_int(raw, start, f'{prefix}.count', 0, (offset - start) // 2 + 1)
        names.extend(f'{prefix}.{field}' for field in SCAN_PREAMBLE)
        names.extend(f'{prefix}.z[{j // 2}][{j % 2}]' for j in range(2 * q))
        return start

    scan = scan_record('scan') if scans else None
    relays = []
    for i in range(k):
        at = len(names)
        names.extend(f'relayed[{i}].{field}' for field in RELAY_PREAMBLE)
        relays.append((at, scan_record(f'relayed[{i}].scan') if scans else None))
    if len(names) != offset:
        raise DecodeError('layout.data_offset', f'the relay records hold {len(names)} values, got {offset}')
    return tuple(names), scan, relays


def _scan_from(pre: np.ndarray, at: int, robot: int, step: int, prefix: str) -> Measurements:
    q = int(pre[at])
    z = np.array(pre[at + len(SCAN_PREAMBLE):at + len(SCAN_PREAMBLE) + 2 * q]).reshape(q, 2)
    try:
        return Measurements(robot=robot, step=step, z=z, H=np.array(pre[at + 5:at + 13]).reshape(2, 4),
                            R=np.array(pre[at + 13:at + 17]).reshape(2, 2), position=np.array(pre[at + 2:at + 5]),
                            fov_radius=float(pre[at + 1]))
    except ValueError as exc:
        raise _from_value_error(f'preamble.{prefix}', exc) from None


def _tgc_packet(msg: F64Array, n: int, min_epoch: int, step: Optional[int],
                max_round: Optional[int]) -> TGCPacket:
    n = _team_size(n)
    names, scan_at, relay_at = TGC_PREAMBLE, None, []
    try:
        pre, body = _unpack(msg, TGC_LABELS, names, (GM_COLUMNS,), copy=False)
    except DecodeError as exc:
        if exc.field != 'layout.data_offset':
            raise
        _, _, _, offset, raw = _layout(msg)
        names, scan_at, relay_at = _relay_layout(raw, int(offset), n)
        pre, body = _unpack(msg, TGC_LABELS, names, (GM_COLUMNS,), copy=False)
    sender = _int(pre, names, 'sender', 0, n)
    k = _int(pre, names, 'step')
    if step is not None and k != step:
        raise DecodeError('preamble.step', f'expected step {step}, got {k}')
    rnd = _int(pre, names, 'round', 0, max_round)
    epoch = _int(pre, names, 'epoch')
    _check_epoch(epoch, min_epoch)
    card = _cardinality(pre[4])
    scan = _scan_from(pre, scan_at, sender, k, 'scan') if scan_at is not None else None
    relays = []
    rows = 0
    for i, (at, scan_i) in enumerate(relay_at):
        origin = _int(pre, names, f'relayed[{i}].origin', 0, n)
        if origin == sender or (relays and origin <= relays[-1][0]):
            raise DecodeError(f'preamble.relayed[{i}].origin',
                              f'{origin}: must differ from the sender {sender} and ascend')
        r_card = float(pre[at + 1])
        if r_card < 0:
            raise DecodeError(f'preamble.relayed[{i}].cardinality', f'must be >= 0, got {r_card!r}')
        count = _int(pre, names, f'relayed[{i}].count')
        r_scan = _scan_from(pre, scan_i, origin, k, f'relayed[{i}].scan') if scan_i is not None else None
        relays.append((origin, r_card, count, r_scan))
        rows += count
    own = body.shape[0] - rows
    if own < 0:
        raise DecodeError('layout.dim[0].size', f'the relayed sets count {rows} rows, the packet has {body.shape[0]}')
    tgcs = _gm_from_body(body[:own], 'tgcs')
    sets = []
    start = own
    for i, (origin, r_card, count, r_scan) in enumerate(relays):
        gm = _gm_from_body(body[start:start + count], f'relayed[{i}].tgcs')
        sets.append(RelayedSet(origin=origin, cardinality=r_card, tgcs=gm, scan=r_scan))
        start += count
    for arr in (tgcs.weights, tgcs.means, tgcs.covs, *(a for r in sets for a in (r.tgcs.weights, r.tgcs.means,
                                                                                   r.tgcs.covs))):
        arr.setflags(write=False)
    return TGCPacket(sender=sender, step=k, round=rnd, epoch=epoch, cardinality=card, tgcs=tgcs,
                     relayed=tuple(sets), scan=scan)


def _estimate_preamble(estimate: Estimate) -> list:
    return [estimate.robot, estimate.step, estimate.epoch, estimate.cardinality]


def estimate_to_msg(estimate: Estimate) -> Float64MultiArray:
    """Encode an estimate: preamble ``[robot, step, epoch, cardinality]``, rows as T-GC packets."""
    return _pack(_estimate_preamble(estimate), _gm_body(estimate.tgcs), ESTIMATE_LABELS)


def estimate_to_cdr(estimate: Estimate) -> bytes:
    """:func:`estimate_to_msg` as CDR bytes, for ``Publisher.publish`` (``publish_raw``)."""
    return _gm_cdr(_estimate_preamble(estimate), estimate.tgcs, ESTIMATE_LABELS)


@_decoder
def estimate_from_msg(msg: F64Array, n: int, min_epoch: int = 0) -> Estimate:
    """Decode and validate a robot's estimate (robot in ``0 .. n-1``, epoch >= ``min_epoch``);
    ``msg`` is the message or its CDR bytes."""
    n = _team_size(n)
    pre, body = _unpack(msg, ESTIMATE_LABELS, ESTIMATE_PREAMBLE, (GM_COLUMNS,), copy=False)
    robot = _int(pre, ESTIMATE_PREAMBLE, 'robot', 0, n)
    k = _int(pre, ESTIMATE_PREAMBLE, 'step')
    epoch = _int(pre, ESTIMATE_PREAMBLE, 'epoch')
    _check_epoch(epoch, min_epoch)
    card = _cardinality(pre[3])
    return Estimate(robot=robot, step=k, epoch=epoch, cardinality=card, tgcs=_gm_from_body(body, 'tgcs'))


# ---------------------------------------------------------------------------------------------
# Measurements


def _measurements_preamble(meas: Measurements, epoch: int) -> np.ndarray:
    return np.concatenate([[meas.robot, meas.step, meas.fov_radius], meas.position,
                           meas.H.ravel(), meas.R.ravel(), [epoch]])


def measurements_to_msg(meas: Measurements, epoch: int = 0) -> Float64MultiArray:
    """Encode a scan: preamble ``[robot, step, fov_radius, position (3), H (8), R (4), epoch]``
    (row-major), one row ``[zx, zy]`` per measurement. ``epoch`` is the configuration epoch
    the world knows to be in force at this step: a tracker that has not received that
    configuration yet waits for it before processing the scan."""
    return _pack(_measurements_preamble(meas, epoch), meas.z, MEASUREMENT_LABELS)


def measurements_to_cdr(meas: Measurements, epoch: int = 0) -> bytes:
    """:func:`measurements_to_msg` as CDR bytes, for ``Publisher.publish`` (``publish_raw``)."""
    return _pack_cdr(_measurements_preamble(meas, epoch), meas.z, MEASUREMENT_LABELS)


@_decoder
def measurements_epoch(msg: F64Array) -> int:
    """The configuration epoch a scan names (see :func:`measurements_to_msg`)."""
    pre, _ = _unpack(msg, MEASUREMENT_LABELS, MEASUREMENT_PREAMBLE, (MEAS_DIM,))
    return _int(pre, MEASUREMENT_PREAMBLE, 'epoch')


@_decoder
def measurements_from_msg(msg: F64Array, n: int, step: Optional[int] = None) -> Measurements:
    """Decode and validate a scan of robot ``0 .. n-1`` (R SPD, FOV radius > 0); ``msg`` is
    the message or its CDR bytes."""
    return _measurements(msg, n, step)[0]


@_decoder
def measurements_with_epoch_from_msg(msg: F64Array, n: int,
                                     step: Optional[int] = None) -> Tuple[Measurements, int]:
    """:func:`measurements_from_msg` and :func:`measurements_epoch` in one validation pass."""
    return _measurements(msg, n, step)


def _measurements(msg: F64Array, n: int, step: Optional[int]) -> Tuple[Measurements, int]:
    n = _team_size(n)
    pre, z = _unpack(msg, MEASUREMENT_LABELS, MEASUREMENT_PREAMBLE, (MEAS_DIM,))
    robot = _int(pre, MEASUREMENT_PREAMBLE, 'robot', 0, n)
    k = _int(pre, MEASUREMENT_PREAMBLE, 'step')
    if step is not None and k != step:
        raise DecodeError('preamble.step', f'expected step {step}, got {k}')
    epoch = _int(pre, MEASUREMENT_PREAMBLE, 'epoch')
    fov = float(pre[2])
    if fov <= 0:
        raise DecodeError('preamble.fov_radius', f'must be > 0, got {fov!r}')
    position = pre[3:3 + POSITION_DIM].copy()
    H = pre[6:14].reshape(MEAS_DIM, STATE_DIM).copy()
    R = pre[14:18].reshape(MEAS_DIM, MEAS_DIM).copy()
    try:
        check_covariances('R', R[None])
    except ValueError as exc:
        raise DecodeError('preamble.R', str(exc).partition(': ')[2]) from None
    try:
        meas = Measurements(robot=robot, step=k, z=z, H=H, R=R, position=position, fov_radius=fov)
    except ValueError as exc:
        raise _from_value_error('measurements', exc) from None
    return meas, epoch


# ---------------------------------------------------------------------------------------------
# Sensor quality (diagnostic_msgs/DiagnosticArray)


def sensor_quality_to_msg(qualities: Iterable[SensorQuality], period_ns: int = STEP_PERIOD_NS,
                          degraded: Iterable[int] = ()) -> DiagnosticArray:
    """DiagnosticArray with one status per report (all of one step).

    Each status: ``name='robot_<i>/sensor_quality'``, ``hardware_id='robot_<i>/sensor'``,
    ``level`` OK (WARN for robots in ``degraded``), ``message='trace(R) = ...'`` and values
    ``robot``, ``step``, ``trace_R`` (``repr`` of the float: exact).
    """
    qualities = list(qualities)
    if not qualities:
        raise ValueError('qualities: at least one report is needed')
    steps = {q.step for q in qualities}
    if len(steps) != 1:
        raise ValueError(f'qualities: reports of several steps {sorted(steps)}')
    bad = set(int(i) for i in degraded)
    msg = DiagnosticArray()
    msg.header = Header(stamp=step_to_time(qualities[0].step, period_ns), frame_id='')
    for q in qualities:
        ns = topics.robot_ns(q.robot)
        tr = float(q.trace_r)
        msg.status.append(DiagnosticStatus(
            level=DiagnosticStatus.WARN if q.robot in bad else DiagnosticStatus.OK,
            name=ns + SENSOR_QUALITY_SUFFIX, hardware_id=ns + '/sensor',
            message=f'trace(R) = {tr:.6g} m^2',
            values=[KeyValue(key='robot', value=str(int(q.robot))),
                    KeyValue(key='step', value=str(int(q.step))),
                    KeyValue(key='trace_R', value=repr(tr))]))
    return msg


def _kv_int(values: dict, key: str, field: str) -> int:
    s = values.get(key)
    if s is None:
        raise DecodeError(field, f'missing value {key!r}')
    if not s.isdigit() or not s.isascii() or (len(s) > 1 and s[0] == '0'):
        raise DecodeError(field, f'{key} is not a non-negative integer: {s!r}')
    return int(s)


@_decoder
def sensor_quality_from_msg(msg: DiagnosticArray, n: int,
                            period_ns: int = STEP_PERIOD_NS) -> list:
    """The :class:`SensorQuality` reports carried by a DiagnosticArray, in status order.

    ``/diagnostics`` is shared with other ROS tools: statuses whose name does not end in
    ``/sensor_quality`` are skipped. Ours are validated strictly (robot in ``0 .. n-1`` and
    consistent with name and hardware_id, step equal to the header stamp's, trace finite > 0).
    """
    n = _team_size(n)
    if not isinstance(msg, DiagnosticArray):
        raise DecodeError('message', f'expected diagnostic_msgs/DiagnosticArray, got {type(msg).__name__}')
    stamp_step = time_to_step(msg.header.stamp, period_ns)
    out = []
    for s, status in enumerate(msg.status):
        if not status.name.endswith(SENSOR_QUALITY_SUFFIX):
            continue
        f = f'status[{s}]'
        values = {}
        for kv in status.values:
            if kv.key in values:
                raise DecodeError(f'{f}.values', f'duplicate key {kv.key!r}')
            values[kv.key] = kv.value
        robot = _kv_int(values, 'robot', f'{f}.values.robot')
        if robot >= n:
            raise DecodeError(f'{f}.values.robot', f'unknown robot {robot} (team of {n})')
        ns = topics.robot_ns(robot)
        if status.name != ns + SENSOR_QUALITY_SUFFIX:
            raise DecodeError(f'{f}.name', f'{status.name!r} does not match robot {robot}')
        if status.hardware_id != ns + '/sensor':
            raise DecodeError(f'{f}.hardware_id', f'{status.hardware_id!r} does not match robot {robot}')
        if status.level not in (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR,
                                DiagnosticStatus.STALE):
            raise DecodeError(f'{f}.level', f'unknown level {status.level!r}')
        k = _kv_int(values, 'step', f'{f}.values.step')
        if k != stamp_step:
            raise DecodeError(f'{f}.values.step', f'{k} differs from the header stamp step {stamp_step}')
        text = values.get('trace_R')
        if text is None:
            raise DecodeError(f'{f}.values.trace_R', 'missing')
        try:
            tr = float(text)
        except ValueError:
            raise DecodeError(f'{f}.values.trace_R', f'not a number: {text!r}') from None
        if not (math.isfinite(tr) and tr > 0):
            raise DecodeError(f'{f}.values.trace_R', f'must be finite and > 0, got {text!r}')
        out.append(SensorQuality(robot=robot, step=k, trace_r=tr))
    return out


# ---------------------------------------------------------------------------------------------
# Configuration


def configuration_to_msg(config: Configuration) -> Float64MultiArray:
    """Encode a configuration: preamble ``[epoch, start_step, n]``, body (2, n, n): the weights
    ``A`` then the adjacency ``A_u`` (0/1), both row-major. The adjacency travels explicitly:
    an edge may carry zero weight."""
    body = np.stack([config.weights, config.adjacency.astype(np.float64)])
    return _pack([config.epoch, config.start_step, config.n], body, CONFIGURATION_LABELS)


@_decoder
def configuration_from_msg(msg: F64Array, n: int, min_epoch: int = 0) -> Configuration:
    """Decode and validate a configuration of a team of ``n`` (epoch >= ``min_epoch``).

    All of :class:`Configuration`'s checks apply (symmetric doubly stochastic weights with a
    positive diagonal, supported on the edges of a connected graph).
    """
    n = _team_size(n)
    pre, body = _unpack(msg, CONFIGURATION_LABELS, CONFIGURATION_PREAMBLE, (n, n))
    if body.shape[0] != 2:
        raise DecodeError('layout.dim[0].size', f'expected 2 (weights, adjacency), got {body.shape[0]}')
    epoch = _int(pre, CONFIGURATION_PREAMBLE, 'epoch')
    _check_epoch(epoch, min_epoch)
    start = _int(pre, CONFIGURATION_PREAMBLE, 'start_step')
    nn = _int(pre, CONFIGURATION_PREAMBLE, 'n', 1)
    if nn != n:
        raise DecodeError('preamble.n', f'expected team size {n}, got {nn}')
    try:
        return Configuration(epoch=epoch, start_step=start, adjacency=body[1], weights=body[0])
    except ValueError as exc:
        raise _from_value_error('configuration', exc) from None


# ---------------------------------------------------------------------------------------------
# Poses and waypoints (geometry_msgs/PoseArray)


def _poses(positions: np.ndarray) -> list:
    return [Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                 orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)) for p in positions]


def _positions(poses: Sequence, n: int, field: str) -> np.ndarray:
    if len(poses) != n:
        raise DecodeError(field, f'expected {n} poses, got {len(poses)}')
    out = np.array([[p.position.x, p.position.y, p.position.z] for p in poses],
                   dtype=np.float64).reshape(n, POSITION_DIM)
    finite = np.isfinite(out)
    if not finite.all():
        i, j = np.argwhere(~finite)[0]
        raise DecodeError(f'{field}[{i}].position.{"xyz"[j]}', f'NaN or inf ({out[i, j]!r})')
    return out


def _check_frame(header: Header, frame: str) -> None:
    if header.frame_id != frame:
        raise DecodeError('header.frame_id', f'expected {frame!r}, got {header.frame_id!r}')


def robot_poses_to_msg(step: int, positions: np.ndarray,
                       period_ns: int = STEP_PERIOD_NS) -> PoseArray:
    """Every robot's position at step ``step``: pose ``i`` is robot ``i``, frame ``map``,
    identity orientation (the sensor looks straight down)."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != POSITION_DIM:
        raise ValueError(f'positions: expected shape (n, 3), got {pos.shape}')
    return PoseArray(header=Header(stamp=step_to_time(step, period_ns), frame_id=MAP_FRAME),
                     poses=_poses(pos))


@_decoder
def robot_poses_from_msg(msg: PoseArray, n: int, period_ns: int = STEP_PERIOD_NS) -> RobotPoses:
    """Decode the team's poses (exactly ``n``, finite, frame ``map``)."""
    n = _team_size(n)
    if not isinstance(msg, PoseArray):
        raise DecodeError('message', f'expected geometry_msgs/PoseArray, got {type(msg).__name__}')
    _check_frame(msg.header, MAP_FRAME)
    step = time_to_step(msg.header.stamp, period_ns)
    return RobotPoses(step=step, positions=_positions(msg.poses, n, 'poses'))


def pose_to_msg(step: int, position: np.ndarray, period_ns: int = STEP_PERIOD_NS) -> PoseStamped:
    """One robot's position at step ``step`` (for ``/robot_<i>/pose``)."""
    pos = np.asarray(position, dtype=np.float64).reshape(-1)
    if pos.shape != (POSITION_DIM,):
        raise ValueError(f'position: expected shape (3,), got {pos.shape}')
    return PoseStamped(header=Header(stamp=step_to_time(step, period_ns), frame_id=MAP_FRAME),
                       pose=_poses(pos[None])[0])


@_decoder
def pose_from_msg(msg: PoseStamped, period_ns: int = STEP_PERIOD_NS) -> tuple:
    """``(step, position (3,))`` of a ``/robot_<i>/pose`` message."""
    if not isinstance(msg, PoseStamped):
        raise DecodeError('message', f'expected geometry_msgs/PoseStamped, got {type(msg).__name__}')
    _check_frame(msg.header, MAP_FRAME)
    step = time_to_step(msg.header.stamp, period_ns)
    return step, _positions([msg.pose], 1, 'pose')[0]


def waypoints_to_msg(waypoints: Waypoints, step: int, period_ns: int = STEP_PERIOD_NS) -> PoseArray:
    """Encode waypoints decided at step ``step``: pose ``i`` is robot ``i``'s target (map frame),
    the epoch rides in ``header.frame_id = 'map;epoch=<e>'`` (PoseArray has no other free field;
    the MarkerArray, not this topic, is what viewers display)."""
    return PoseArray(header=Header(stamp=step_to_time(step, period_ns),
                                   frame_id=f'{WAYPOINTS_FRAME_PREFIX}{int(waypoints.epoch)}'),
                     poses=_poses(waypoints.positions))


@_decoder
def waypoints_from_msg(msg: PoseArray, n: int, min_epoch: int = 0,
                       period_ns: int = STEP_PERIOD_NS) -> Waypoints:
    """Decode waypoints for a team of ``n`` (epoch >= ``min_epoch``)."""
    n = _team_size(n)
    if not isinstance(msg, PoseArray):
        raise DecodeError('message', f'expected geometry_msgs/PoseArray, got {type(msg).__name__}')
    frame = msg.header.frame_id
    tail = frame[len(WAYPOINTS_FRAME_PREFIX):]
    if not frame.startswith(WAYPOINTS_FRAME_PREFIX) or not (tail.isascii() and tail.isdigit()) \
            or (len(tail) > 1 and tail[0] == '0'):
        raise DecodeError('header.frame_id', f"expected 'map;epoch=<int>', got {frame!r}")
    epoch = int(tail)
    _check_epoch(epoch, min_epoch, 'header.frame_id')
    time_to_step(msg.header.stamp, period_ns)
    return Waypoints(epoch=epoch, positions=_positions(msg.poses, n, 'poses'))


# ---------------------------------------------------------------------------------------------
# Ground truth


def truth_to_msg(truth: TruthSnapshot) -> Float64MultiArray:
    """Encode ground truth: preamble ``[step]``, one row ``[id, x, y, vx, vy]`` per target."""
    states = np.asarray(truth.states, dtype=np.float64).reshape(-1, STATE_DIM)
    ids = np.asarray(truth.ids).reshape(-1)
    if ids.shape[0] != states.shape[0]:
        raise ValueError(f'ids: {ids.shape[0]} ids for {states.shape[0]} states')
    body = np.concatenate([ids.astype(np.float64)[:, None], states], axis=1)
    return _pack([truth.step], body, TRUTH_LABELS)


@_decoder
def truth_from_msg(msg: F64Array) -> TruthSnapshot:
    """Decode ground truth (ids non-negative, unique integers)."""
    pre, body = _unpack(msg, TRUTH_LABELS, TRUTH_PREAMBLE, (1 + STATE_DIM,))
    step = _int(pre, TRUTH_PREAMBLE, 'step')
    ids = body[:, 0]
    bad = (ids != np.floor(ids)) | (ids < 0) | (ids > _MAX_INT)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise DecodeError(f'data[{k}].id', f'not a non-negative integer: {ids[k]!r}')
    ids = ids.astype(np.int64)
    if np.unique(ids).size != ids.size:
        raise DecodeError('data.id', 'duplicate target ids')
    return TruthSnapshot(step=step, states=np.ascontiguousarray(body[:, 1:]), ids=ids)


# ---------------------------------------------------------------------------------------------
# Done markers and the decision log


def done_to_msg(sender: str, step: int, period_ns: int = STEP_PERIOD_NS, epoch: Optional[int] = None,
                missed: Optional[int] = None) -> Header:
    """``std_msgs/Header``: ``stamp`` = sim time of the finished step, ``frame_id`` = sender
    (``'robot_<i>'``, ``'base_station'`` or ``'world'``) followed by optional ``;key=value``
    fields: ``;epoch=<e>`` (the base station names the configuration epoch in force from the
    next step, so the world knows whether to wait for new waypoints) and ``;missed=<m>`` (a
    tracker's count of neighbour packets it fused without in this step: lockstep was broken).
    """
    if sender not in (topics.BASE_STATION_NAME, topics.WORLD_NAME):
        topics.robot_index(sender)
    frame = sender
    for key, value in (('epoch', epoch), ('missed', missed)):
        if value is not None:
            if int(value) < 0:
                raise ValueError(f'{key}: must be >= 0, got {value!r}')
            frame += f'{DONE_FIELD_SEPARATOR}{key}={int(value)}'
    return Header(stamp=step_to_time(step, period_ns), frame_id=frame)


def _done_field(key: str, text: str) -> int:
    if not (text.isascii() and text.isdigit()) or (len(text) > 1 and text[0] == '0'):
        raise DecodeError('frame_id', f'bad {key} {text!r}')
    return int(text)


@_decoder
def done_from_msg(msg: Header, n: int, period_ns: int = STEP_PERIOD_NS) -> DoneMarker:
    """Decode a done marker; a robot sender must be in ``0 .. n-1``; unknown fields are errors."""
    n = _team_size(n)
    if not isinstance(msg, Header):
        raise DecodeError('message', f'expected std_msgs/Header, got {type(msg).__name__}')
    step = time_to_step(msg.stamp, period_ns, 'stamp')
    sender, *fields = msg.frame_id.split(DONE_FIELD_SEPARATOR)
    values: dict = {}
    for field in fields:
        key, sep, text = field.partition('=')
        if not sep or key not in DONE_FIELDS:
            raise DecodeError('frame_id', f'unknown field {field!r} (known: {", ".join(DONE_FIELDS)})')
        if key in values:
            raise DecodeError('frame_id', f'duplicate field {key!r}')
        values[key] = _done_field(key, text)
    if sender in (topics.BASE_STATION_NAME, topics.WORLD_NAME):
        return DoneMarker(sender=sender, step=step, robot=None, **values)
    try:
        robot = topics.robot_index(sender)
    except ValueError:
        raise DecodeError('frame_id', f'unknown sender {sender!r}') from None
    if sender != topics.robot_ns(robot):  # one spelling per robot: ASCII digits, no leading zero
        raise DecodeError('frame_id', f'unknown sender {sender!r}')
    if robot >= n:
        raise DecodeError('frame_id', f'unknown robot {robot} (team of {n})')
    return DoneMarker(sender=sender, step=step, robot=robot, **values)


def _json_default(obj: object) -> object:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f'record: cannot encode {type(obj).__name__} as JSON')


def decision_to_msg(record: dict) -> String:
    """The base station's decision record as compact JSON (numpy values converted; NaN/inf
    refused)."""
    if not isinstance(record, dict):
        raise ValueError(f'record: expected a dict, got {type(record).__name__}')
    return String(data=json.dumps(record, default=_json_default, allow_nan=False,
                                  sort_keys=True, separators=(',', ':')))


def _reject_constant(name: str) -> None:
    raise DecodeError('data', f'non-finite JSON constant {name}')


def _finite_float(text: str) -> float:
    # a literal beyond float64 (1e999) parses to inf, which the record must not carry
    value = float(text)
    if not math.isfinite(value):
        raise DecodeError('data', f'JSON number {text[:40]!r} overflows float64')
    return value


@_decoder
def decision_from_msg(msg: String) -> dict:
    """Decode a decision record (a JSON object; NaN, Infinity and numbers beyond float64 are
    refused)."""
    if not isinstance(msg, String):
        raise DecodeError('message', f'expected std_msgs/String, got {type(msg).__name__}')
    try:
        record = json.loads(msg.data, parse_constant=_reject_constant, parse_float=_finite_float)
    except json.JSONDecodeError as exc:
        raise DecodeError('data', f'not JSON ({exc})') from None
    except RecursionError:
        raise DecodeError('data', 'JSON nested too deeply') from None
    if not isinstance(record, dict):
        raise DecodeError('data', f'expected a JSON object, got {type(record).__name__}')
    return record


# ---------------------------------------------------------------------------------------------
# Detected robot losses (std_msgs/String)

#: How a loss on ``/world/losses`` was detected: the liveness rule (``team.node_timeout_s``).
LOSS_DETECTIONS = ('timeout',)


def losses_to_msg(losses: Sequence[dict]) -> String:
    """Every loss the world detected so far, ``[{'step', 'robot', 'detected'}, ...]``, as compact JSON."""
    out = []
    for i, e in enumerate(losses):
        step, robot, detected = e['step'], e['robot'], e['detected']
        if int(step) != step or step < 0 or int(robot) != robot or robot < 0 or detected not in LOSS_DETECTIONS:
            raise ValueError(f'losses[{i}]: expected step >= 0, robot >= 0 and detected in {LOSS_DETECTIONS}, got {e!r}')
        out.append({'step': int(step), 'robot': int(robot), 'detected': str(detected)})
    return String(data=json.dumps(out, separators=(',', ':')))


@_decoder
def losses_from_msg(msg: String, n: int) -> list:
    """Decode ``/world/losses``: a list of ``{'step', 'robot', 'detected'}``, robots in ``0 .. n-1``,
    each robot at most once."""
    n = _team_size(n)
    if not isinstance(msg, String):
        raise DecodeError('message', f'expected std_msgs/String, got {type(msg).__name__}')
    try:
        items = json.loads(msg.data, parse_constant=_reject_constant, parse_float=_finite_float)
    except json.JSONDecodeError as exc:
        raise DecodeError('data', f'not JSON ({exc})') from None
    except RecursionError:
        raise DecodeError('data', 'JSON nested too deeply') from None
    if not isinstance(items, list) or len(items) > n:
        raise DecodeError('data', f'expected a JSON list of at most {n} losses, got {str(items)[:80]}')
    out, seen = [], set()
    for i, e in enumerate(items):
        if not isinstance(e, dict) or set(e) != {'step', 'robot', 'detected'}:
            raise DecodeError(f'data[{i}]', f'expected {{step, robot, detected}}, got {str(e)[:80]}')
        step, robot = e['step'], e['robot']
        for name, v, hi in (('step', step, 2 ** 53), ('robot', robot, n)):
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < hi:
                raise DecodeError(f'data[{i}].{name}', f'expected an integer in [0, {hi}), got {v!r}')
        if e['detected'] not in LOSS_DETECTIONS:
            raise DecodeError(f'data[{i}].detected', f'expected one of {LOSS_DETECTIONS}, got {e["detected"]!r}')
        if robot in seen:
            raise DecodeError(f'data[{i}].robot', f'robot {robot} is listed twice')
        seen.add(robot)
        out.append({'step': step, 'robot': robot, 'detected': e['detected']})
    return out


# ---------------------------------------------------------------------------------------------
# Per-step metrics (sensor_msgs/JointState)


class StepMetricsLike(Protocol):
    """What :func:`metrics_to_msg` reads (``sim_world.evaluation.StepEvaluation`` has it)."""

    step: int
    truth_count: int
    ospa: Sequence[float]
    cardinality: Sequence[float]


@dataclass(frozen=True)
class StepMetrics:
    """The evaluation of one step, as ``/metrics`` carries it.

    ``ospa[i]`` [m] and ``cardinality[i]`` are robot ``i``'s; ``truth_count`` is the number of
    true targets in the evaluation region (what the OSPA is computed against).
    """

    step: int
    truth_count: int
    ospa: tuple
    cardinality: tuple


def _metric_values(name: str, values: Sequence[float], n: int) -> list:
    out = [float(v) for v in values]
    if len(out) != n:
        raise ValueError(f'{name}: expected {n} values (one per robot), got {len(out)}')
    for i, v in enumerate(out):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f'{name}[{i}]: must be finite and >= 0, got {v!r}')
    return out


def metrics_to_msg(metrics: StepMetricsLike, period_ns: int = STEP_PERIOD_NS) -> JointState:
    """The evaluation of one step as a ``sensor_msgs/JointState`` that Foxglove plots by index.

    One entry per robot: ``name[i] = 'robot_<i>'``, ``position[i]`` its OSPA [m],
    ``velocity[i]`` its cardinality estimate and ``effort[i]`` the number of true targets it is
    scored against (``truth_count``, the same for every robot). ``header.stamp`` = sim time
    of the step, ``frame_id = ''``. So robot ``i`` is ``/metrics.position[i]`` and
    ``/metrics.velocity[i]`` whatever the team size, and ``/metrics.effort[0]`` is the truth.
    """
    card = [float(v) for v in metrics.cardinality]
    n = len(card)
    if n < 1:
        raise ValueError('cardinality: at least one robot is needed')
    ospa_v = _metric_values('ospa', metrics.ospa, n)
    card = _metric_values('cardinality', card, n)
    count = metrics.truth_count
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0 or count > _MAX_INT:
        raise ValueError(f'truth_count: must be a non-negative integer, got {count!r}')
    return JointState(header=Header(stamp=step_to_time(metrics.step, period_ns), frame_id=''),
                      name=[topics.robot_ns(i) for i in range(n)],
                      position=array.array('d', ospa_v), velocity=array.array('d', card),
                      effort=array.array('d', [float(count)] * n))


@_decoder
def metrics_from_msg(msg: JointState, n: int, period_ns: int = STEP_PERIOD_NS) -> StepMetrics:
    """Decode ``/metrics`` of a team of ``n`` (layout of :func:`metrics_to_msg`, strictly)."""
    n = _team_size(n)
    if not isinstance(msg, JointState):
        raise DecodeError('message', f'expected sensor_msgs/JointState, got {type(msg).__name__}')
    if msg.header.frame_id != '':
        raise DecodeError('header.frame_id', f"expected '', got {msg.header.frame_id!r}")
    step = time_to_step(msg.header.stamp, period_ns)
    if len(msg.name) != n:
        raise DecodeError('name', f'expected {n} entries (one per robot), got {len(msg.name)}')
    for i, got in enumerate(msg.name):
        if got != topics.robot_ns(i):
            raise DecodeError(f'name[{i}]', f'expected {topics.robot_ns(i)!r}, got {got!r}')
    columns = {}
    for field in ('position', 'velocity', 'effort'):
        values = np.asarray(getattr(msg, field), dtype=np.float64)
        if values.shape != (n,):
            raise DecodeError(field, f'expected {n} values, got {values.size}')
        bad = ~(np.isfinite(values) & (values >= 0))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise DecodeError(f'{field}[{k}]', f'must be finite and >= 0, got {values[k]!r}')
        columns[field] = values
    effort = columns['effort']
    count = float(effort[0])
    if count != math.floor(count) or count > _MAX_INT:
        raise DecodeError('effort[0]', f'truth_count is not an integer: {count!r}')
    if (effort != count).any():
        k = int(np.flatnonzero(effort != count)[0])
        raise DecodeError(f'effort[{k}]', f'every robot is scored against the same truth_count '
                                          f'{count!r}, got {effort[k]!r}')
    return StepMetrics(step=step, truth_count=int(count), ospa=tuple(float(v) for v in columns['position']),
                       cardinality=tuple(float(v) for v in columns['velocity']))

__all__ = ['STEP_PERIOD_NS', 'MAP_FRAME', 'GM_COLUMNS', 'DoneMarker', 'RobotPoses',
           'step_to_time', 'time_to_ns', 'time_to_step', 'clock_msg', 'clock_to_step',
           'F64Array', 'tgc_packet_to_msg', 'tgc_packet_to_cdr', 'tgc_packet_from_msg',
           'estimate_to_msg', 'estimate_to_cdr', 'estimate_from_msg', 'measurements_to_msg',
           'measurements_to_cdr', 'measurements_from_msg', 'measurements_with_epoch_from_msg',
           'measurements_epoch', 'sensor_quality_to_msg',
           'sensor_quality_from_msg', 'configuration_to_msg', 'configuration_from_msg',
           'robot_poses_to_msg', 'robot_poses_from_msg', 'pose_to_msg', 'pose_from_msg',
           'waypoints_to_msg', 'waypoints_from_msg', 'truth_to_msg', 'truth_from_msg',
           'done_to_msg', 'done_from_msg', 'decision_to_msg', 'decision_from_msg',
           'LOSS_DETECTIONS', 'losses_to_msg', 'losses_from_msg',
           'StepMetricsLike', 'StepMetrics', 'metrics_to_msg', 'metrics_from_msg']
