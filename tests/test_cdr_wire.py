"""The hand-written CDR of msgs_util.cdr is byte for byte what the middleware puts on the wire.

Every message type the project serializes by hand is published as an rclpy message by an
rclpy publisher and received by a ``raw=True`` subscription of the same process (through
the middleware, as a node or ``ros2 bag record`` receives it); the bytes received are
compared with the encoders (one message and batch), and decoded by the decoders. Every
field length that changes the padding is covered: frame ids of 0 to 8 bytes (every length
mod 4 and mod 8), empty and non-empty arrays, names of every length mod 4.

The test also shows where the 8 extra bytes of ``rclpy.serialization.serialize_message`` for
a JointState come from: its buffer is as long as rmw's size estimate
(``serialized_size(msg, rmw_estimate=True)``), the wire bytes are its prefix, and the tail
is the alignment that the estimate counts for the empty ``velocity`` and ``effort``.
"""

import random

import numpy as np
import pytest

from msgs_util import (
    arrays_to_joint_state,
    encode_imu_batch,
    encode_joint_state_batch,
    roll_to_imu,
    roll_to_imu_batch,
)
from msgs_util.cdr import (
    IMU_FIELDS,
    ImuCodec,
    JointStateCodec,
    decode_imu,
    decode_imu_batch,
    decode_joint_state,
    serialize_message,
    serialized_size,
)
from msgs_util.diagnostics import (
    Status,
    diagnostic_array,
    float64_multi_array,
    serialize_diagnostic_array,
    serialize_float64_multi_array,
)

FRAMES = ['', 'a', 'ab', 'abc', 'abcd', 'abcde', 'abcdef', 'abcdefg', 'abcdefgh', 'bäse']
NAME_SETS = [[], ['a'], ['ab', 'c'], ['gyro', 'x1y2z', 'abc', 'abcdefg']]
T_NS = 1_700_000_123_456_789_012


def _wire(context, executor, spin_until, topic, messages):
    """The bytes a raw subscription receives for each of ``messages``, in order."""
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    qos = QoSProfile(
        depth=len(messages) + 1,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE,
    )
    node = Node(f'wire_{len(executor.get_nodes())}', context=context)
    executor.add_node(node)
    got = []
    cls = type(messages[0])
    node.create_subscription(cls, topic, got.append, qos, raw=True)
    pub = node.create_publisher(cls, topic, qos)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0, 20.0)
    for m in messages:
        pub.publish(m)
    assert spin_until(executor, lambda: len(got) >= len(messages), 30.0), (
        f'{len(got)} of {len(messages)} messages received on {topic}'
    )
    assert len(got) == len(messages)
    return [bytes(g) for g in got]


def _check_rclpy_tail(messages, wire):
    """rclpy's buffer is rmw's estimate long; the wire is as long as the data.

    rclpy's buffer, cut to the wire's length, is the same message (its padding bytes are
    not written by Fast CDR, so they are whatever the buffer held: only the data is
    compared), and ``rosbags``' strict decoder, which refuses the uncut buffer of a type
    with empty ``float64[]``, reads it.
    """
    from rclpy.serialization import deserialize_message
    from rclpy.serialization import serialize_message as rclpy_serialize_message
    from rosbags.typesys import Stores, get_typestore

    from msgs_util.schema import msg_type_name

    store = get_typestore(Stores.ROS2_JAZZY)
    for m, w in zip(messages, wire):
        data = rclpy_serialize_message(m)
        assert len(w) == serialized_size(m)
        assert len(data) == serialized_size(m, rmw_estimate=True)
        assert deserialize_message(w, type(m)) == m
        cut = serialize_message(m)
        assert len(cut) == len(w) and deserialize_message(cut, type(m)) == m
        store.deserialize_cdr(cut, msg_type_name(m))
        store.deserialize_cdr(w, msg_type_name(m))
        if len(data) > len(w):
            with pytest.raises(Exception, match='size mismatch'):
                store.deserialize_cdr(data, msg_type_name(m))


@pytest.mark.slow
def test_imu_bytes_are_the_wire(ros_context, ros_executor, spin_until, unique_topic):
    msgs, expected = [], []
    for i, frame in enumerate(FRAMES):
        for angle in (0.25 + i, None):
            msgs.append(roll_to_imu(T_NS + i, angle, -0.5 * i, frame))
            expected.append((frame, angle, -0.5 * i, T_NS + i))
    wire = _wire(ros_context, ros_executor, spin_until, f'{unique_topic}/imu', msgs)
    _check_rclpy_tail(msgs, wire)
    for w, (frame, angle, rate, t) in zip(wire, expected):
        codec = ImuCodec(frame)
        values = ImuCodec.roll(angle, rate)
        assert codec.encode(t, values) == w
        assert bytes(codec.encode_batch(np.array([t, t]), [values, values])[1]) == w
        assert (
            bytes(
                roll_to_imu_batch(
                    np.array([t]), None if angle is None else [angle], [rate], frame
                )[0]
            )
            == w
        )
        t_dec, frame_dec, values_dec = decode_imu(w)
        assert (t_dec, frame_dec.decode(), values_dec) == (t, frame, tuple(values))
    batch = decode_imu_batch(wire)
    assert batch.frame_id == [e[0] for e in expected]
    assert batch.stamp_ns.tolist() == [e[3] for e in expected]
    for j, w in enumerate(wire):
        values = np.concatenate([getattr(batch, name)[j] for name, _, _ in IMU_FIELDS])
        assert values.tolist() == list(decode_imu(w)[2])
    # every field given, and a batch of mixed frame id lengths decodes row by row
    full = {name: np.arange(k - j) + 0.5 for name, j, k in IMU_FIELDS}
    rows = encode_imu_batch(np.array([T_NS]), 'abc', **full)
    assert decode_imu_batch([bytes(rows[0])] + wire[:3]).stamp_ns[1:].tolist() == [
        e[3] for e in expected[:3]
    ]


@pytest.mark.slow
def test_joint_state_bytes_are_the_wire(ros_context, ros_executor, spin_until, unique_topic):
    msgs, cases = [], []
    for i, frame in enumerate(FRAMES):
        for names in NAME_SETS:
            pos = [0.1 * k - i for k in range(len(names))]
            msgs.append(arrays_to_joint_state(T_NS + i, names, pos, frame_id=frame))
            cases.append((frame, names, pos, T_NS + i))
    # velocity and effort not empty: what other publishers send, which the decoder reads
    full = [
        arrays_to_joint_state(T_NS, ['a', 'bc'], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0], f)
        for f in FRAMES[:4]
    ]
    wire = _wire(ros_context, ros_executor, spin_until, f'{unique_topic}/js', msgs + full)
    _check_rclpy_tail(msgs + full, wire)
    # the case of the issue: two joints, rclpy's buffer 8 bytes longer than the wire
    two = next(k for k, c in enumerate(cases) if len(c[1]) == 2)
    from rclpy.serialization import serialize_message as rclpy_serialize_message

    assert len(rclpy_serialize_message(msgs[two])) - len(wire[two]) == 8
    for w, (frame, names, pos, t) in zip(wire, cases):
        codec = JointStateCodec(names)
        assert codec.encode(t, frame.encode(), pos) == w
        assert codec.encode(t, frame.encode(), pos) == w  # the cached layout
        rows = codec.encode_batch(np.array([t]), np.array(pos).reshape(1, -1), frame)
        assert bytes(rows[0]) == w
        rows = encode_joint_state_batch(np.array([t]), names, np.reshape(pos, (1, -1)), frame)
        assert bytes(rows[0]) == w
        assert decode_joint_state(w) == (t, tuple(n.encode() for n in names), tuple(pos))
    for w in wire[len(cases) :]:
        assert decode_joint_state(w) == (T_NS, (b'a', b'bc'), (1.0, 2.0))


def _statuses(k):
    return [
        Status(
            f'n{"x" * j}',
            j % 4,
            'm' * (j + k),
            'h' * j,
            {f'k{"y" * i}': 0.1 * i for i in range(j + 1)},
        )
        for j in range(k)
    ]


@pytest.mark.slow
def test_diagnostics_bytes_are_the_wire(ros_context, ros_executor, spin_until, unique_topic):
    """Regular statuses, then seeded random ones (random unicode, floats of every kind,
    ints beyond int64, bools, None: ``diagnostics_cases.random_statuses``)."""
    from diagnostics_cases import random_statuses

    msgs, cases = [], []
    for i, frame in enumerate(FRAMES):
        for k in (0, 1, 3):
            arr = diagnostic_array(T_NS + i, _statuses(k))
            arr.header.frame_id = frame
            msgs.append(arr)
            cases.append((T_NS + i, _statuses(k), frame))
    rng = random.Random(7)
    for i in range(60):
        statuses, frame = random_statuses(rng)
        arr = diagnostic_array(T_NS - i, statuses)
        arr.header.frame_id = frame
        msgs.append(arr)
        cases.append((T_NS - i, statuses, frame))
    wire = _wire(ros_context, ros_executor, spin_until, f'{unique_topic}/diag', msgs)
    _check_rclpy_tail(msgs, wire)
    for w, (t, statuses, frame) in zip(wire, cases):
        assert serialize_diagnostic_array(t, statuses, frame) == w


@pytest.mark.slow
def test_float64_multi_array_bytes_are_the_wire(
    ros_context, ros_executor, spin_until, unique_topic
):
    msgs, cases = [], []
    for n in range(4):
        for labels in ([], ['a'], ['ab', 'c'], ['abc', 'defg', 'h']):
            data = [0.5 * i for i in range(n)]
            msgs.append(float64_multi_array(data, labels))
            cases.append((data, labels))
    wire = _wire(ros_context, ros_executor, spin_until, f'{unique_topic}/f64', msgs)
    _check_rclpy_tail(msgs, wire)
    for w, (data, labels) in zip(wire, cases):
        assert serialize_float64_multi_array(data, labels) == w


@pytest.mark.slow
def test_serialize_message_is_the_wire_for_strings(
    ros_context, ros_executor, spin_until, unique_topic
):
    """No rounding to 4: a String of 10 bytes is 10 bytes on the wire."""
    from std_msgs.msg import String

    msgs = [String(data='x' * k) for k in range(9)]
    wire = _wire(ros_context, ros_executor, spin_until, f'{unique_topic}/str', msgs)
    _check_rclpy_tail(msgs, wire)
    assert [len(w) for w in wire] == [9 + k for k in range(9)]


def test_decoders_refuse_damage():
    good_imu = ImuCodec('abc').encode(5, [0.0] * 37)
    good_js = JointStateCodec(['a', 'b']).encode(5, b'abc', [1.0, 2.0])
    for decode, good in ((decode_imu, good_imu), (decode_joint_state, good_js)):
        with pytest.raises(ValueError, match='little-endian CDR'):
            decode(b'\x01\x01' + good[2:])
        with pytest.raises((ValueError, __import__('struct').error)):
            decode(good[:-9])
    bad_count = bytearray(good_js)
    bad_count[20:24] = (10**6).to_bytes(4, 'little')  # name count
    with pytest.raises(ValueError, match='names do not fit'):
        decode_joint_state(bytes(bad_count))
