"""The compiled ``DiagnosticArray`` encoder (``msgs_util/_cdr.c``) against its references.

``msgs_util.diagnostics.serialize_diagnostic_array`` writes the whole message in C. It must
give, for every input, the bytes of the Python encoder it replaced
(``diagnostics_cases.reference_serialize_diagnostic_array``) and those of rclpy's own
serializer for the same message built as an rclpy ``DiagnosticArray``
(``rclpy.serialization.serialize_message``; for this type, which has no sequence of 8-byte
primitives, rmw's buffer is exactly as long as the data, and ``test_cdr_wire.py`` shows that
it is the wire, through a ``raw=True`` subscription, random statuses included). rclpy leaves
the alignment padding unwritten (whatever its buffer held), so against rclpy every byte but
the padding is compared, and the padding of ours is zero; against the Python encoder and
the wire, every byte. ``rosbags``' strict decoder reads every message with the same content.
"""

import collections
import math
import random
import struct
import sys
import types

import numpy as np
import pytest

from diagnostics_cases import (
    SPECIAL_FLOATS,
    random_statuses,
    random_text,
    reference_serialize_diagnostic_array,
)
from msgs_util import _cdr
from msgs_util.diagnostics import Status, diagnostic_array, serialize_diagnostic_array, value_text

T_NS = 1_700_000_123_456_789_012
TYPE = 'diagnostic_msgs/msg/DiagnosticArray'


def _u32(data, off):
    return int.from_bytes(data[off : off + 4], 'little')


def _padding(data):
    """The byte positions of the alignment padding of a CDR DiagnosticArray (walked here
    from its lengths and counts, independently of both encoders); checks that the message
    ends with its last string."""
    pads = []

    def align(off):
        while (off - 4) % 4:
            pads.append(off)
            off += 1
        return off

    def string(off):
        off = align(off)
        n = _u32(data, off)
        assert n >= 1 and data[off + 3 + n] == 0
        return off + 4 + n

    off = string(12)  # encapsulation and stamp, then the frame id
    off = align(off)
    count = _u32(data, off)
    off += 4
    for _ in range(count):
        off += 1  # level
        for _ in range(3):
            off = string(off)
        off = align(off)
        k = _u32(data, off)
        off += 4
        for _ in range(2 * k):
            off = string(off)
    assert off == len(data)
    return pads


def _stamp(rng):
    return rng.choice(
        [
            T_NS,
            0,
            -1,
            -(2**31) * 10**9,
            (2**31 - 1) * 10**9 + 999_999_999,
            rng.randrange(-(2**31) * 10**9, 2**31 * 10**9),
        ]
    )


def test_same_bytes_as_the_python_encoder():
    """Every byte, on 3000 seeded random arrays (NUL characters in the texts included, which
    rclpy cannot build), with the frame ids and statuses of every length mod 4."""
    rng = random.Random(20261216)
    for i in range(3000):
        statuses, frame = random_statuses(rng, nul=i % 2 == 1)
        t = _stamp(rng)
        assert serialize_diagnostic_array(t, statuses, frame) == (
            reference_serialize_diagnostic_array(t, statuses, frame)
        ), (i, t, statuses, frame)
    for frame in ('', 'a', 'ab', 'abc', 'abcd', 'abcde', 'é', 'éé', '中', '😀'):
        for k in range(5):
            statuses = [Status('n' * j, j % 4, 'm' * (j + k), 'h' * (k % 3), {}) for j in range(k)]
            assert serialize_diagnostic_array(T_NS, statuses, frame) == (
                reference_serialize_diagnostic_array(T_NS, statuses, frame)
            )
    assert serialize_diagnostic_array(T_NS, []) == (
        b'\x00\x01\x00\x00' + struct.pack('<iI', *divmod(T_NS, 10**9)) + b'\x01\x00\x00\x00'
        + b'\x00' + b'\x00' * 3 + b'\x00\x00\x00\x00'
    )  # fmt: skip


def test_same_bytes_as_rclpy():
    """rclpy's serialize_message of the same message built by ``diagnostic_array`` (whose
    texts are ``str(key)`` and ``value_text(value)``): 600 seeded random arrays."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    rng = random.Random(61)
    for i in range(600):
        statuses, frame = random_statuses(rng)
        t = _stamp(rng)
        ours = serialize_diagnostic_array(t, statuses, frame)
        msg = diagnostic_array(t, statuses)
        msg.header.frame_id = frame
        theirs = serialize_message(msg)
        assert len(ours) == len(theirs), i
        pads = set(_padding(ours))
        assert all(ours[p] == 0 for p in pads)
        assert [b for j, b in enumerate(ours) if j not in pads] == [
            b for j, b in enumerate(theirs) if j not in pads
        ], (i, statuses, frame)
        assert deserialize_message(ours, DiagnosticArray) == msg
        got = store.deserialize_cdr(ours, TYPE)
        assert got.header.frame_id == frame
        assert (got.header.stamp.sec, got.header.stamp.nanosec) == divmod(t, 10**9)
        assert [(s.level, s.name, s.message, s.hardware_id) for s in got.status] == [
            (s.level, s.name, s.message, s.hardware_id) for s in statuses
        ]
        assert [[(kv.key, kv.value) for kv in s.values] for s in got.status] == [
            [(str(k), value_text(v)) for k, v in s.values.items()] for s in statuses
        ]


def test_value_texts():
    """The texts of the C fast paths (exact float, int, str) are ``value_text``'s, and every
    other type goes through ``value_text`` itself."""

    class F(float):
        def __format__(self, spec):
            return 'F!'

    class S(str):
        def __str__(self):
            return 'S!'

    class I(int):  # noqa: E742
        def __str__(self):
            return 'I!'

    special = [*SPECIAL_FLOATS, 2**63 - 1, -(2**63), 2**63, -(2**64), 10**100, 0, -0, True,
               None, np.float64(0.1), np.float32(0.1), np.float64(math.nan), np.int64(-7),
               np.uint8(200), np.bool_(True), F(0.25), F(math.nan), S('text'), I(3), 'é😀',
               '', (1, 2.5), b'bytes', 1 + 2j]  # fmt: skip
    values = {f'k{i}': v for i, v in enumerate(special)}
    st = [Status('n', 0, 'm', 'h', values)]
    data = serialize_diagnostic_array(T_NS, st)
    assert data == reference_serialize_diagnostic_array(T_NS, st)
    from rosbags.typesys import Stores, get_typestore

    got = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data, TYPE)
    assert [kv.value for kv in got.status[0].values] == [value_text(v) for v in special]
    texts = {kv.key: kv.value for kv in got.status[0].values}
    assert texts['k0'] == texts['k1'] == texts['k2'] == texts['k3'] == 'nan'  # every NaN
    assert [texts[f'k{i}'] for i in range(4, 8)] == ['inf', '-inf', '0', '-0']


def test_keys_of_other_types():
    """A key is ``str(key)`` unless it is an exact str, as in ``diagnostic_array``."""

    class K:
        def __str__(self):
            return 'ключ'

    class SK(str):
        def __str__(self):
            return 'not used'

    keys = [1, -2.5, math.nan, None, False, (1, 'a'), K(), SK('sk'), b'b', np.int64(4)]
    st = [Status('n', 1, '', '', {k: i for i, k in enumerate(keys)})]
    data = serialize_diagnostic_array(T_NS, st)
    assert data == reference_serialize_diagnostic_array(T_NS, st)
    from rclpy.serialization import deserialize_message

    msg = diagnostic_array(T_NS, st)
    from diagnostic_msgs.msg import DiagnosticArray

    assert deserialize_message(data, DiagnosticArray) == msg
    assert [kv.key for kv in msg.status[0].values] == [str(k) for k in keys]


def test_containers_of_other_types():
    """Statuses from any iterable, values from any mapping, status-like objects."""
    rng = random.Random(5)
    statuses, frame = random_statuses(rng, max_statuses=6)
    expected = reference_serialize_diagnostic_array(T_NS, statuses, frame)
    assert serialize_diagnostic_array(T_NS, iter(statuses), frame) == expected
    assert serialize_diagnostic_array(T_NS, tuple(statuses), frame) == expected
    alike = [types.SimpleNamespace(**s._asdict()) for s in statuses]
    assert serialize_diagnostic_array(T_NS, alike, frame) == expected
    for wrap in (collections.OrderedDict, types.MappingProxyType, collections.ChainMap):
        other = [s._replace(values=wrap(dict(s.values))) for s in statuses]
        assert serialize_diagnostic_array(T_NS, other, frame) == expected, wrap


def test_large_messages():
    """Beyond the encoder's first buffer (16 kB): a long message and 5000 values."""
    rng = random.Random(9)
    values = {f'key_{i}': rng.choice([rng.random(), i, 'v' * (i % 7)]) for i in range(5000)}
    st = [Status('big', 2, 'é' * 100_000, 'h', values), Status('after', 0, 'x', '', {'a': 1})]
    data = serialize_diagnostic_array(T_NS, st, 'frame')
    assert len(data) > 200_000
    assert data == reference_serialize_diagnostic_array(T_NS, st, 'frame')


def test_bad_levels_are_refused():
    """A level is an integer of OK 0, WARN 1, ERROR 2, STALE 3 (the Python encoder kept its
    low byte: 256 was OK, -1 an unknown 255)."""
    for level in (-1, 4, 255, 256, 2**70):
        with pytest.raises(ValueError, match=r'level should be OK 0, WARN 1, ERROR 2 or STALE'):
            serialize_diagnostic_array(T_NS, [Status('n', level, '', '', {})])
    for level in (1.0, '1', None, b'\x01'):
        with pytest.raises(TypeError, match='level should be an integer'):
            serialize_diagnostic_array(T_NS, [Status('n', level, '', '', {})])
    for level in (np.int8(3), np.uint64(0), True):
        data = serialize_diagnostic_array(T_NS, [Status('n', level, '', '', {})])
        assert data == reference_serialize_diagnostic_array(T_NS, [Status('n', level, '', '', {})])


def _both_raise(exc, statuses, frame='', t=T_NS, match=None):
    for encode in (serialize_diagnostic_array, reference_serialize_diagnostic_array):
        with pytest.raises(exc, match=match):
            encode(t, statuses, frame)


def test_bad_texts_raise_as_python_does():
    """Lone surrogates, keys and values whose ``str`` fails, non-str texts, a dict changed
    during the encoding, stamps beyond int32: the errors of the Python encoder."""
    bad = '\ud800x'
    _both_raise(UnicodeEncodeError, [], bad, match='surrogates not allowed')
    for field in ('name', 'message', 'hardware_id'):
        st = Status('n', 0, 'm', 'h', {})._replace(**{field: bad})
        _both_raise(UnicodeEncodeError, [st], match='surrogates not allowed')
    _both_raise(UnicodeEncodeError, [Status('n', 0, '', '', {bad: 1})])
    _both_raise(UnicodeEncodeError, [Status('n', 0, '', '', {'k': bad})])

    class Fails:
        def __str__(self):
            raise LookupError('no text')

    _both_raise(LookupError, [Status('n', 0, '', '', {Fails(): 1})], match='no text')
    _both_raise(LookupError, [Status('n', 0, '', '', {'k': Fails()})], match='no text')
    _both_raise(AttributeError, [Status(None, 0, '', '', {})], match='encode')
    _both_raise(AttributeError, [Status('n', 0, '', 5, {})], match='encode')
    _both_raise(AttributeError, [], None, match='encode')
    _both_raise(
        AttributeError,
        [types.SimpleNamespace(level=0, name='n', message='', hardware_id='')],
        match='values',
    )
    _both_raise(AttributeError, [Status('n', 0, '', '', [1, 2])], match='items')
    _both_raise(TypeError, [Status('n', 0, '', '', 5)], match='len')

    values = {'a': 1}

    class Grows:
        def __str__(self):
            values['z'] = 0
            return 'g'

    values['b'] = Grows()
    values['c'] = 2
    for encode in (serialize_diagnostic_array, reference_serialize_diagnostic_array):
        values.pop('z', None)
        with pytest.raises(RuntimeError, match='changed size during iteration'):
            encode(T_NS, [Status('n', 0, '', '', values)])
    _both_raise(struct.error, [], t=2**31 * 10**9)
    _both_raise(struct.error, [], t=-(2**31) * 10**9 - 1)


def test_module_arguments_and_references():
    """The C function checks its own arguments, and keeps no reference on any path."""
    with pytest.raises(TypeError, match='takes 4 arguments'):
        _cdr.diagnostic_array(b'\x00' * 8, '', [])
    with pytest.raises(TypeError, match='stamp should be 8 bytes'):
        _cdr.diagnostic_array(b'\x00' * 7, '', [], value_text)
    with pytest.raises(TypeError, match='value_text should be callable'):
        _cdr.diagnostic_array(b'\x00' * 8, '', [], None)

    class Key:
        def __str__(self):
            return 'key'

    key, value, text, status_values = Key(), object(), random_text(random.Random(1)), {}
    status_values.update({key: value, 'k': text, 'f': 0.5, 'i': 10**30})
    good = [Status('n', 0, '', '', status_values)]
    failing = good + [Status('n', 9, '', '', {})]
    objects = (key, value, text, status_values, good[0])
    before = [sys.getrefcount(o) for o in objects]
    for _ in range(200):
        serialize_diagnostic_array(T_NS, good)
        with pytest.raises(ValueError):
            serialize_diagnostic_array(T_NS, failing)
    assert [sys.getrefcount(o) for o in objects] == before
