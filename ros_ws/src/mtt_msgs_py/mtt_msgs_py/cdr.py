"""A small CDR codec for ``std_msgs/Float64MultiArray``: bytes <-> layout + float64 array.

The hot topics (T-GC packets, scans, estimates) travel as the serialized message itself:
rclpy publishes ``bytes`` with ``publish_raw`` and hands ``raw=True`` subscriptions the bytes
it took, so no Python message objects (one per dimension, plus ``array.array`` copies) are
built on either side. The bytes are the ones ``rclpy.serialization.serialize_message``
produces (classic CDR, what rmw_fastrtps sends), so every subscriber, recording and viewer sees
the same messages. :class:`Template` is the fast path for one payload kind whose layout only
varies in the first size: it encodes by splicing, and recognises such bytes without parsing.

Wire format (offsets after the 4-byte encapsulation header; every primitive aligned to its
size relative to that point)::

    uint32 ndims
    ndims x { uint32 len; char label[len] (NUL included); pad to 4; uint32 size; uint32 stride }
    uint32 data_offset
    uint32 count; pad to 8; float64 data[count]

``serialize_message`` emits the 8-byte alignment padding before ``data`` even when ``count`` is
0, and leaves padding bytes uninitialised; :func:`encode` writes zeros there, and
:func:`decode` ignores their contents. Both little- (``00 01``) and big-endian (``00 00``)
encapsulations decode; :func:`encode` writes little-endian.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from .errors import DecodeError

#: Encapsulation header of little-endian classic CDR (options 0).
CDR_LE_HEADER = b'\x00\x01\x00\x00'
_HEADER_SIZE = 4
_MAX_UINT32 = 2 ** 32 - 1
_U32 = {'<': struct.Struct('<I'), '>': struct.Struct('>I')}
_U32X2 = {'<': struct.Struct('<II'), '>': struct.Struct('>II')}
_F8 = {'<': np.dtype('<f8'), '>': np.dtype('>f8')}
_PAD = b'\x00' * 8


@dataclass(frozen=True)
class Layout:
    """``std_msgs/MultiArrayLayout`` as plain tuples (one entry per dimension)."""

    labels: Tuple[str, ...]
    sizes: Tuple[int, ...]
    strides: Tuple[int, ...]
    data_offset: int


def _u32(name: str, value: int) -> int:
    v = int(value)
    if v != value or not 0 <= v <= _MAX_UINT32:
        raise ValueError(f'{name}: must be an integer in [0, 2^32), got {value!r}')
    return v


def encode(labels: Sequence[str], sizes: Sequence[int], strides: Sequence[int], data_offset: int,
           data: np.ndarray) -> bytes:
    """Serialize a Float64MultiArray, byte for byte as ``serialize_message`` (padding zeroed).

    Parameters
    ----------
    labels, sizes, strides : sequences of equal length
        ``layout.dim[i].label / size / stride``; sizes and strides are uint32.
    data_offset : int
        ``layout.data_offset`` (uint32).
    data : ndarray
        The values of ``data``, flattened in C order and sent as little-endian float64.

    Returns
    -------
    bytes
        The CDR message including its encapsulation header.
    """
    if not len(labels) == len(sizes) == len(strides):
        raise ValueError(f'labels: {len(labels)} labels, {len(sizes)} sizes and {len(strides)} strides')
    pack = _U32['<'].pack
    parts = [CDR_LE_HEADER, pack(len(labels))]
    pos = 4  # payload bytes so far (alignment is relative to the end of the header)
    for i, label in enumerate(labels):
        text = label.encode('utf-8') + b'\x00'
        pad = -(pos + 4 + len(text)) % 4
        parts += [pack(len(text)), text, _PAD[:pad],
                  _U32X2['<'].pack(_u32(f'sizes[{i}]', sizes[i]), _u32(f'strides[{i}]', strides[i]))]
        pos += 4 + len(text) + pad + 8
    values = np.ascontiguousarray(data, dtype=_F8['<']).reshape(-1)
    parts += [_U32X2['<'].pack(_u32('data_offset', data_offset), _u32('data', values.size)),
              _PAD[:-(pos + 8) % 8], values.tobytes()]
    return b''.join(parts)


def decode(buf: bytes) -> Tuple[Layout, np.ndarray]:
    """Parse a serialized Float64MultiArray.

    Parameters
    ----------
    buf : bytes-like
        The message with its encapsulation header, as a ``raw=True`` subscription delivers it.
        Up to 7 bytes after the data (padding) are tolerated.

    Returns
    -------
    layout : Layout
    data : ndarray, shape (count,), float64
        A view on ``buf`` (read-only for ``bytes``; writable if ``buf`` is a writable buffer
        such as a ``bytearray``), or a native-order copy for a big-endian message.

    Raises
    ------
    DecodeError
        On anything malformed, naming the field: ``cdr.encapsulation``, ``layout.dim``,
        ``layout.dim[i].label``, ``layout.dim[i].size``, ``layout.data_offset``, ``data``.
    """
    try:
        view = memoryview(buf).cast('B')
    except TypeError:
        raise DecodeError('message', f'expected bytes, got {type(buf).__name__}') from None
    end = len(view)
    if end < _HEADER_SIZE:
        raise DecodeError('cdr.encapsulation', f'truncated: {end} bytes')
    kind = bytes(view[:2])
    if kind == b'\x00\x01':
        order = '<'
    elif kind == b'\x00\x00':
        order = '>'
    else:
        raise DecodeError('cdr.encapsulation', f'unsupported representation 0x{kind.hex()} (classic CDR only)')
    u32, u32x2 = _U32[order].unpack_from, _U32X2[order].unpack_from
    base = _HEADER_SIZE  # alignment origin
    pos = base

    def need(nbytes: int, field: str) -> None:
        if pos + nbytes > end:
            raise DecodeError(field, f'truncated: {nbytes} bytes needed at offset {pos}, {end - pos} left')

    need(4, 'layout.dim')
    (ndims,) = u32(view, pos)
    pos += 4
    if ndims * 12 > end - pos:  # a dimension takes at least 12 bytes
        raise DecodeError('layout.dim', f'{ndims} dimensions cannot fit in {end - pos} bytes')
    labels, sizes, strides = [], [], []
    for i in range(ndims):
        field = f'layout.dim[{i}].label'
        need(4, field)
        (length,) = u32(view, pos)
        pos += 4
        need(length, field)
        raw = bytes(view[pos:pos + length])
        pos += length
        if length:
            if raw[-1] != 0:
                raise DecodeError(field, 'string not NUL-terminated')
            raw = raw[:-1]
        try:
            labels.append(raw.decode('utf-8'))
        except UnicodeDecodeError:
            raise DecodeError(field, f'not UTF-8: {raw[:40]!r}') from None
        pos += -(pos - base) % 4
        need(8, f'layout.dim[{i}].size')
        size, stride = u32x2(view, pos)
        pos += 8
        sizes.append(size)
        strides.append(stride)
    need(4, 'layout.data_offset')
    (data_offset,) = u32(view, pos)
    pos += 4
    need(4, 'data')
    (count,) = u32(view, pos)
    pos += 4
    pad = -(pos - base) % 8
    if count:
        pos += pad
        need(8 * count, 'data')
    elif pos + pad <= end:
        pos += pad  # serialize_message pads before an empty sequence too
    if end - (pos + 8 * count) >= 8:
        raise DecodeError('data', f'{end - pos - 8 * count} bytes after the {count} values')
    data = np.frombuffer(view, dtype=_F8[order], count=count, offset=pos)
    if order == '>':
        data = data.astype(np.float64)
    return Layout(tuple(labels), tuple(sizes), tuple(strides), data_offset), data


class Template:
    """Fast acceptance of one payload kind: fixed labels, trailing sizes and ``data_offset``,
    any first size ``m``.

    :meth:`match` compares the layout bytes with the ones :func:`encode` writes for that kind
    (padding excepted, whose contents are unspecified) and reads ``m`` and the data; anything
    else (another layout, big-endian, truncated, trailing bytes) gives ``None``, and the caller
    takes the full :func:`decode` path, which names what is wrong. What ``match`` accepts,
    :func:`decode` accepts with the same layout and data.

    Parameters
    ----------
    labels : sequence of str
        ``layout.dim[i].label``, at least one.
    trailing : sequence of int
        Sizes of dimensions ``1 ..`` (strides are the row-major products).
    data_offset : int
        ``layout.data_offset``.
    """

    def __init__(self, labels: Sequence[str], trailing: Sequence[int], data_offset: int) -> None:
        if len(labels) != len(trailing) + 1:
            raise ValueError(f'trailing: {len(labels)} labels need {len(labels) - 1} trailing sizes')
        self.row = math.prod(int(t) for t in trailing)
        self.data_offset = _u32('data_offset', data_offset)
        pack = _U32['<'].pack
        checks = [(0, CDR_LE_HEADER[:2]), (4, pack(len(labels)))]
        pos = 8  # absolute offset (the payload starts at 4)
        for i, label in enumerate(labels):
            text = label.encode('utf-8') + b'\x00'
            checks.append((pos, pack(len(text)) + text))
            pos += 4 + len(text)
            pos += -(pos - _HEADER_SIZE) % 4
            if i == 0:
                self._size_at = pos
            else:
                size = _u32(f'trailing[{i - 1}]', trailing[i - 1])
                checks.append((pos, _U32X2['<'].pack(size, math.prod(int(t) for t in trailing[i - 1:]))))
            pos += 8
        checks.append((pos, pack(self.data_offset)))
        self._count_at = pos + 4
        self._data_at = pos + 8 + (-(pos + 8 - _HEADER_SIZE) % 8)
        self._checks = tuple((off, off + len(exp), exp) for off, exp in checks)
        strides = [0] + [math.prod(int(t) for t in trailing[i:]) for i in range(len(trailing))]
        blank = encode(labels, [0, *trailing], strides, self.data_offset, np.zeros(0))
        self._head = blank[:self._size_at]
        self._mid = blank[self._size_at + 8:self._count_at]
        self._pad = b'\x00' * (self._data_at - self._count_at - 4)

    def encode(self, m: int, data: np.ndarray) -> bytes:
        """:func:`encode` of this kind with first size ``m`` (``data`` flattened in C order)."""
        values = np.ascontiguousarray(data, dtype=_F8['<']).reshape(-1)
        m = _u32('m', m)
        _u32('m * row', m * self.row)
        if values.size != self.data_offset + m * self.row:
            raise ValueError(f'data: expected {self.data_offset + m * self.row} values, got {values.size}')
        return b''.join((self._head, _U32X2['<'].pack(m, m * self.row), self._mid,
                         _U32['<'].pack(values.size), self._pad, values.tobytes()))

    def match(self, buf: bytes) -> Optional[Tuple[int, np.ndarray]]:
        """``(m, data view)`` if ``buf`` is this kind's CDR message, else ``None``."""
        if len(buf) < self._data_at:
            return None
        for start, stop, exp in self._checks:
            if buf[start:stop] != exp:
                return None
        m, stride = _U32X2['<'].unpack_from(buf, self._size_at)
        (count,) = _U32['<'].unpack_from(buf, self._count_at)
        if stride != m * self.row or count != self.data_offset + m * self.row or count == 0:
            return None
        if not 0 <= len(buf) - self._data_at - 8 * count < 8:
            return None
        return m, np.frombuffer(buf, dtype=_F8['<'], count=count, offset=self._data_at)


__all__ = ['CDR_LE_HEADER', 'Layout', 'Template', 'encode', 'decode']
