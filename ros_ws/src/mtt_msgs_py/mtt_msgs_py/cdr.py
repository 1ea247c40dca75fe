"""A small CDR codec for ``std_msgs/Float64MultiArray``: bytes <-> layout + float64 array.

The hot topics (T-GC packets, scans, estimates) travel as the serialized message itself:
rclpy publishes ``bytes`` with ``publish_raw`` and hands ``raw=True`` subscriptions the bytes
it took, so no Python message objects (one per dimension, plus ``array.array`` copies) are
built on either side. The bytes are the ones ``rclpy.serialization.serialize_message``
produces (classic CDR, XCDR1, as rmw_fastrtps and rmw_cyclonedds use), so every subscriber,
recording and viewer sees the same messages.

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

import struct
from dataclasses import dataclass
from typing import Sequence, Tuple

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
        A read-only view on ``buf`` (a native-order copy for a big-endian message).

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


__all__ = ['CDR_LE_HEADER', 'Layout', 'encode', 'decode']
