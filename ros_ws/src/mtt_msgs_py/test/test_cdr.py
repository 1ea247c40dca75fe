"""mtt_msgs_py.cdr against rclpy's own serializer (the independent truth), both directions."""

import array
import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from mtt_msgs_py import cdr
from mtt_msgs_py.errors import DecodeError

CDR_FIELDS = ('message', 'cdr.encapsulation', 'layout.dim', 'layout.data_offset', 'data')


def _message(labels, sizes, strides, offset, data):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=lab, size=s, stride=t) for lab, s, t in zip(labels, sizes, strides)]
    msg.layout.data_offset = offset
    msg.data = array.array('d', np.asarray(data, dtype=np.float64).tobytes())
    return msg


def _random_case(rng):
    nd = int(rng.integers(0, 5))
    alphabet = list('abcxyz_,.|()0123') + ['\u00e9', '\u03c3', '\u2211']
    labels = [''.join(rng.choice(alphabet, size=int(rng.integers(0, 12)))) for _ in range(nd)]
    sizes = [int(v) for v in rng.integers(0, 2 ** 32, nd)]
    strides = [int(v) for v in rng.integers(0, 2 ** 32, nd)]
    offset = int(rng.integers(0, 2 ** 32))
    data = rng.normal(scale=1e3, size=int(rng.integers(0, 40)))
    if data.size and rng.random() < 0.3:
        data[rng.integers(data.size)] = rng.choice([np.nan, np.inf, -np.inf, -0.0, 5e-324, 1.7e308])
    return labels, sizes, strides, offset, data


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.mark.parametrize('seed', range(6))
def test_encode_matches_serialize_message(seed):
    """Same length, same values; where the bytes differ it is padding, which rclpy leaves
    uninitialised and we zero."""
    rng = np.random.default_rng(seed)
    for _ in range(200):
        case = _random_case(rng)
        ref = serialize_message(_message(*case))
        ours = cdr.encode(*case)
        assert len(ours) == len(ref)
        back = deserialize_message(ours, Float64MultiArray)
        assert [(d.label, d.size, d.stride) for d in back.layout.dim] == list(zip(*case[:3]))
        assert back.layout.data_offset == case[3]
        assert np.array_equal(_bits(np.frombuffer(back.data)), _bits(case[4]))
        diff = [i for i in range(len(ref)) if ours[i] != ref[i]]
        assert all(ours[i] == 0 for i in diff)
        assert (len(ours) - 4 - 8 * case[4].size) % 8 == 0  # the float64 sequence is 8-aligned


@pytest.mark.parametrize('seed', range(6))
def test_decode_reads_serialize_message(seed):
    rng = np.random.default_rng(100 + seed)
    for _ in range(200):
        labels, sizes, strides, offset, data = _random_case(rng)
        layout, values = cdr.decode(serialize_message(_message(labels, sizes, strides, offset, data)))
        assert layout == cdr.Layout(tuple(labels), tuple(sizes), tuple(strides), offset)
        assert values.dtype == np.float64 and np.array_equal(_bits(values), _bits(data))


@pytest.mark.parametrize('labels, count', [
    ((), 0), (('',), 0), (('a',), 0), (('ab',), 1), (('abc',), 2), (('abcd',), 0), (('abcdefg',), 3),
    (('tgc_component', 'w,x,y,vx,vy,P00..P33'), 0), (('tgc_component', 'w,x,y,vx,vy,P00..P33'), 26),
], ids=lambda v: repr(v))
def test_alignment_and_empty_data(labels, count):
    data = np.arange(count, dtype=np.float64) - 0.5
    case = (labels, [count] * len(labels), [1] * len(labels), 5, data)
    ref = serialize_message(_message(*case))
    ours = cdr.encode(*case)
    assert len(ours) == len(ref)
    assert deserialize_message(ours, Float64MultiArray) == deserialize_message(ref, Float64MultiArray)
    for buf in (ours, ref):
        layout, values = cdr.decode(buf)
        assert layout.labels == tuple(labels) and np.array_equal(values, data)


def test_empty_sequence_without_trailing_padding_decodes():
    """serialize_message pads before an empty float64 sequence; a serializer that does not is
    accepted too."""
    ours = cdr.encode(('ab',), (0,), (0,), 0, np.zeros(0))
    assert len(ours) % 8 == 4
    layout, values = cdr.decode(ours[:-4])
    assert layout.labels == ('ab',) and values.size == 0


def test_big_endian_decodes_like_rclpy():
    be = (b'\x00\x00\x00\x00' + struct.pack('>I', 2)
          + struct.pack('>I', 3) + b'ab\x00\x00' + struct.pack('>II', 2, 3)
          + struct.pack('>I', 7) + b'xyzuvw\x00\x00' + struct.pack('>II', 3, 1)
          + struct.pack('>I', 1) + struct.pack('>I', 3) + struct.pack('>3d', 1.5, -2.0, np.pi))
    ref = deserialize_message(be, Float64MultiArray)
    layout, values = cdr.decode(be)
    assert layout == cdr.Layout(('ab', 'xyzuvw'), (2, 3), (3, 1), 1)
    assert values.tolist() == list(ref.data) and values.dtype.isnative


def test_decode_returns_a_view_on_the_bytes():
    buf = cdr.encode(('a',), (3,), (1,), 0, np.array([1.0, 2.0, 3.0]))
    _, values = cdr.decode(buf)
    assert not values.flags.writeable and values.base is not None


def test_truncation_at_every_length_names_a_field():
    buf = cdr.encode(('tgc_component', 'w,x,y,vx,vy,P00..P33'), (2, 21), (42, 21), 5, np.ones(47))
    for cut in range(len(buf)):
        with pytest.raises(DecodeError) as info:
            cdr.decode(buf[:cut])
        assert info.value.field.startswith(CDR_FIELDS), (cut, info.value.field)


def test_targeted_rejections():
    good = cdr.encode(('ab',), (1,), (1,), 0, np.ones(1))
    cases = [
        (b'\x00\x07' + good[2:], 'cdr.encapsulation'),                           # XCDR2
        (good[:4] + struct.pack('<I', 10 ** 6) + good[8:], 'layout.dim'),         # too many dims
        (good[:8] + struct.pack('<I', 999) + good[12:], 'layout.dim[0].label'),   # label too long
        (good[:12] + b'ab!' + good[15:], 'layout.dim[0].label'),                  # no NUL
        (good[:12] + b'\xff\xfe\x00' + good[15:], 'layout.dim[0].label'),         # not UTF-8
        (good + b'\x00' * 8, 'data'),                                             # trailing garbage
        (good[:28] + struct.pack('<I', 3) + good[32:], 'data'),                   # count > bytes
    ]
    for buf, field in cases:
        with pytest.raises(DecodeError) as info:
            cdr.decode(buf)
        assert info.value.field == field, (buf, info.value)
    for wrong in (None, 3.0, 'text', [1, 2]):
        with pytest.raises(DecodeError) as info:
            cdr.decode(wrong)
        assert info.value.field == 'message'


def test_fuzz_agrees_with_rclpy_when_it_decodes():
    """Corrupted bytes: decode raises only DecodeError; whatever it accepts, rclpy reads the same."""
    rng = np.random.default_rng(7)
    accepted = rejected = 0
    for _ in range(300):
        case = _random_case(rng)
        case = ([lab[:6] for lab in case[0]],) + case[1:]
        b = bytearray(cdr.encode(*case))
        for _ in range(int(rng.integers(1, 4))):
            b[rng.integers(4, len(b))] = int(rng.integers(256))
        if rng.random() < 0.3:
            b = b[:rng.integers(0, len(b) + 1)]
        try:
            layout, values = cdr.decode(bytes(b))
        except DecodeError as exc:
            assert exc.field.startswith(CDR_FIELDS)
            rejected += 1
            continue
        accepted += 1
        ref = deserialize_message(bytes(b), Float64MultiArray)
        assert layout.labels == tuple(d.label for d in ref.layout.dim)
        assert layout.sizes == tuple(d.size for d in ref.layout.dim)
        assert layout.strides == tuple(d.stride for d in ref.layout.dim)
        assert layout.data_offset == ref.layout.data_offset
        assert np.array_equal(_bits(values), _bits(np.frombuffer(ref.data)))
    assert accepted > 50 and rejected > 50


def test_encode_rejects_what_cdr_cannot_carry():
    with pytest.raises(ValueError, match='sizes'):
        cdr.encode(('a',), (2 ** 32,), (1,), 0, np.zeros(0))
    with pytest.raises(ValueError, match='data_offset'):
        cdr.encode((), (), (), -1, np.zeros(0))
    with pytest.raises(ValueError, match='labels'):
        cdr.encode(('a', 'b'), (1,), (1,), 0, np.zeros(0))


def test_template_encodes_and_matches_like_encode_and_decode():
    rng = np.random.default_rng(8)
    for labels, trailing, offset in [(('a',), (), 0), (('a',), (), 3), (('xy', 'abc'), (21,), 5),
                                     (('p|q', 'row', 'col'), (3, 3), 3), (('', '\u03c3'), (2,), 19)]:
        template = cdr.Template(labels, trailing, offset)
        row = int(np.prod(trailing))
        strides_of = lambda m: [m * row] + [int(np.prod(trailing[i:])) for i in range(len(trailing))]
        for m in range(5):
            data = rng.normal(size=offset + m * row)
            ours = template.encode(m, data)
            assert ours == cdr.encode(labels, [m, *trailing], strides_of(m), offset, data)
            got = template.match(ours)
            if data.size == 0:
                assert got is None  # left to decode (with or without the padding)
                continue
            assert got[0] == m and np.array_equal(got[1], data)
            layout, values = cdr.decode(ours)
            assert layout.sizes[0] == m and np.array_equal(values, data)
        wrong_stride = cdr.encode(labels, [2, *trailing], [2 * row + 1] + strides_of(2)[1:], offset,
                                  np.zeros(offset + 2 * row))
        assert template.match(wrong_stride) is None
        assert template.match(cdr.encode(labels[::-1], [2, *trailing], strides_of(2), offset,
                                         np.ones(offset + 2 * row))) is None or len(set(labels)) == 1
    with pytest.raises(ValueError, match='data'):
        cdr.Template(('a', 'b'), (2,), 1).encode(2, np.zeros(4))
