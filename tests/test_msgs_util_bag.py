"""Bags written by msgs_util.BagWriter, read back by msgs_util, mcap and rosbags."""

import os
import re
import signal

import numpy as np
import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import yaml
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from msgs_util import (
    BagReader,
    BagWriter,
    bag_info,
    format_info,
    message_class,
    ns_to_stamp,
    read_metadata_yaml,
    roll_to_imu,
    ros2msg_definition,
    type_description_hash,
)
from msgs_util.cdr import serialize_message
from msgs_util.qos import DURATION_INFINITE, load_qos_profiles

T0_NS = 1_700_000_000_123_456_789
STEP_NS = 10_000_000  # 100 Hz

TOPICS = {
    '/roll/imu': 'sensor_msgs/msg/Imu',
    '/joints': 'sensor_msgs/msg/JointState',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/matrix': 'std_msgs/msg/Float64MultiArray',
}


def _sample(type_name, i, rng):
    """A message of each type with every kind of field filled from ``rng``."""
    t_ns = T0_NS + i * STEP_NS
    if type_name == 'sensor_msgs/msg/Imu':
        msg = roll_to_imu(t_ns, float(rng.normal()), float(rng.normal()), 'imu' * (i % 4))
        msg.linear_acceleration.z = float(rng.normal())
        msg.angular_velocity_covariance[4] = float(rng.random())
        return msg
    cls = message_class(type_name)
    msg = cls()
    if type_name == 'sensor_msgs/msg/JointState':
        msg.header.stamp = ns_to_stamp(t_ns)
        msg.header.frame_id = 'base'
        n = 1 + i % 3
        msg.name = [f'joint_{k}' for k in range(n)]
        msg.position = rng.normal(size=n).tolist()
        msg.velocity = rng.normal(size=n).tolist() if i % 2 else []
        msg.effort = rng.normal(size=n).tolist()
    elif type_name == 'diagnostic_msgs/msg/DiagnosticArray':
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        msg.header.stamp = ns_to_stamp(t_ns)
        msg.status = [
            DiagnosticStatus(
                level=bytes([k % 4]),
                name=f'gyro {k}',
                message='ok' if k else 'Übersteuerung',
                hardware_id=f'hw{i}',
                values=[KeyValue(key='rms', value=f'{rng.random():.6f}')] * k,
            )
            for k in range(i % 3)
        ]
    elif type_name == 'rosgraph_msgs/msg/Clock':
        msg.clock = ns_to_stamp(t_ns)
    elif type_name == 'std_msgs/msg/Float64MultiArray':
        from std_msgs.msg import MultiArrayDimension

        rows = 1 + i % 3
        msg.layout.dim = [
            MultiArrayDimension(label='rows', size=rows, stride=rows * 2),
            MultiArrayDimension(label='cols', size=2, stride=2),
        ]
        msg.layout.data_offset = i % 5
        msg.data = rng.normal(size=rows * 2).tolist()
    return msg


def _write_bag(path, n, rng, **kwargs):
    """Write n messages per topic, every other one as bytes; return them per topic."""
    written = {topic: [] for topic in TOPICS}
    with BagWriter(path, **kwargs) as bag:
        for topic, type_name in TOPICS.items():
            bag.add_topic(topic, type_name)
        for i in range(n):
            for k, (topic, type_name) in enumerate(TOPICS.items()):
                msg = _sample(type_name, i, rng)
                log_ns = T0_NS + i * STEP_NS + k
                data = serialize_message(msg) if (i + k) % 2 else msg
                bag.write(topic, data, log_ns, publish_time_ns=log_ns - 1000)
                written[topic].append((log_ns, msg))
    return written


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'roundtrip'
    written = _write_bag(path, 120, np.random.default_rng(20240521), chunk_duration_ns=200_000_000)
    return path, written


def _same(theirs, ours, where=''):
    """Assert a rosbags message equals an rclpy one, field by field."""
    for name in ours.get_fields_and_field_types():
        a, b = getattr(theirs, name), getattr(ours, name)
        if hasattr(b, 'get_fields_and_field_types'):
            _same(a, b, f'{where}.{name}')
        elif isinstance(b, list) and b and hasattr(b[0], 'get_fields_and_field_types'):
            assert len(a) == len(b), f'{where}.{name}'
            for x, y in zip(a, b):
                _same(x, y, f'{where}.{name}[]')
        elif isinstance(b, (bytes, bytearray)):
            assert bytes([a]) == b if isinstance(a, int) else bytes(a) == b, f'{where}.{name}'
        elif isinstance(b, str):
            assert a == b, f'{where}.{name}'
        else:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=f'{where}.{name}')


def test_round_trip_through_bag_reader(bag):
    path, written = bag
    with BagReader(path) as reader:
        read = list(reader.messages())
        raw = list(reader.messages(raw=True))
    assert len(read) == sum(len(v) for v in written.values())
    by_topic = {topic: [] for topic in TOPICS}
    for message, raw_message in zip(read, raw):
        assert message.type_name == TOPICS[message.topic]
        assert message.publish_time_ns == message.log_time_ns - 1000
        # Not compared as bytes: rclpy leaves the CDR padding bytes uninitialized.
        assert deserialize_message(raw_message.data, type(message.data)) == message.data
        by_topic[message.topic].append((message.log_time_ns, message.data))
    assert by_topic == written
    log_times = [m.log_time_ns for m in read]
    assert log_times == sorted(log_times)


def test_rosbags_reads_identical_values(bag):
    path, written = bag
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(path) as reader:
        from_schema = get_typestore(Stores.EMPTY)
        for connection in reader.connections:
            assert connection.msgdef.data == ros2msg_definition(connection.msgtype)
            assert connection.digest == type_description_hash(connection.msgtype)
            from_schema.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        assert reader.message_count == sum(len(v) for v in written.values())
        got = {topic: [] for topic in TOPICS}
        for connection, timestamp, data in reader.messages():
            got[connection.topic].append(
                (
                    timestamp,
                    jazzy.deserialize_cdr(data, connection.msgtype),
                    from_schema.deserialize_cdr(data, connection.msgtype),
                )
            )
    for topic, messages in written.items():
        assert [t for t, _, _ in got[topic]] == [t for t, _ in messages]
        for (_, builtin, parsed), (_, ours) in zip(got[topic], messages):
            _same(builtin, ours, topic)
            _same(parsed, ours, topic)


def test_timestamps_are_monotonic_per_channel(bag):
    path, _ = bag
    last = {}
    with BagReader(path) as reader:
        for message in reader.messages(raw=True):
            assert message.log_time_ns > last.get(message.topic, -1)
            last[message.topic] = message.log_time_ns
    with RosbagsReader(path) as reader:
        last = {}
        for connection, timestamp, _ in reader.messages():
            assert timestamp > last.get(connection.topic, -1)
            last[connection.topic] = timestamp


def test_metadata_yaml_matches_the_bag(bag):
    path, written = bag
    text = (path / 'metadata.yaml').read_text()
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    first = min(t for v in written.values() for t, _ in v)
    last = max(t for v in written.values() for t, _ in v)
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['relative_file_paths'] == ['roundtrip_0.mcap']
    assert info['starting_time'] == {'nanoseconds_since_epoch': first}
    assert info['duration'] == {'nanoseconds': last - first}
    assert info['message_count'] == sum(len(v) for v in written.values())
    assert info['files'] == [
        {
            'path': 'roundtrip_0.mcap',
            'starting_time': {'nanoseconds_since_epoch': first},
            'duration': {'nanoseconds': last - first},
            'message_count': info['message_count'],
        }
    ]
    assert info['compression_format'] == info['compression_mode'] == ''
    assert info['custom_data'] is None
    topics = info['topics_with_message_count']
    assert [t['topic_metadata']['name'] for t in topics] == list(TOPICS)
    for topic in topics:
        meta = topic['topic_metadata']
        assert topic['message_count'] == len(written[meta['name']])
        assert meta['type'] == TOPICS[meta['name']]
        assert meta['serialization_format'] == 'cdr'
        assert re.fullmatch(r'RIHS01_[0-9a-f]{64}', meta['type_description_hash'])
        # Version 9: a YAML sequence of profiles, not a string.
        (profile,) = meta['offered_qos_profiles']
        assert list(profile) == [
            'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions',
        ]  # fmt: skip
        assert profile['deadline'] == DURATION_INFINITE
    # yaml-cpp's layout: sequences indented under their key, null as '~'.
    assert '\n  topics_with_message_count:\n    - topic_metadata:\n' in text
    assert '\n  custom_data: ~\n' in text
    assert read_metadata_yaml(path) == info


def test_mcap_layout(bag):
    path, written = bag
    with open(path / 'roundtrip_0.mcap', 'rb') as stream:
        reader = make_reader(stream, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = list(reader.iter_metadata())
        count = sum(1 for _ in reader.iter_messages())
    assert header.profile == 'ros2'
    assert header.library.startswith('gyro_nodes msgs_util/')
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
    assert {s.name for s in summary.schemas.values()} == set(TOPICS.values())
    assert count == summary.statistics.message_count == sum(len(v) for v in written.values())
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        qos = load_qos_profiles(channel.metadata['offered_qos_profiles'])
        meta = read_metadata_yaml(path)['topics_with_message_count'][channel.id - 1]
        assert qos == meta['topic_metadata']['offered_qos_profiles']
        assert channel.metadata['offered_qos_profiles'].startswith('- history: keep_last\n')
    for index in summary.chunk_indexes:
        assert index.compression == 'zstd'
        assert index.message_index_offsets, 'chunks have message indexes'
        assert index.message_end_time - index.message_start_time <= 200_000_000
    (record,) = metadata
    assert record.name == 'rosbag2'
    serialized = yaml.safe_load(record.metadata['serialized_metadata'])
    assert serialized == read_metadata_yaml(path)


def test_chunks_close_by_log_time(tmp_path):
    with BagWriter(tmp_path / 'bag', chunk_duration_ns=200_000_000, fsync=False) as bag:
        bag.add_topic('/imu', 'sensor_msgs/msg/Imu')
        for i in range(100):
            bag.write('/imu', roll_to_imu(i * STEP_NS, 0.0, 0.0, 'f'), i * STEP_NS)
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    # A chunk closes with the message that makes its span reach 200 ms: 21 at 100 Hz.
    spans = [(c.message_start_time, c.message_end_time) for c in chunks]
    assert spans == [
        (s, min(s + 20 * STEP_NS, 99 * STEP_NS)) for s in range(0, 100 * STEP_NS, 21 * STEP_NS)
    ]


def test_chunk_duration_zero_gives_a_chunk_per_message(tmp_path):
    with BagWriter(tmp_path / 'bag', chunk_duration_ns=0, fsync=False) as bag:
        bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for i in range(5):
            bag.write('/clock', message_class('rosgraph_msgs/msg/Clock')(), i)
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as stream:
        assert len(make_reader(stream).get_summary().chunk_indexes) == 5


def test_metadata_yaml_exists_while_recording(tmp_path):
    bag = BagWriter(tmp_path / 'live')
    info = read_metadata_yaml(tmp_path / 'live')
    assert info['message_count'] == 0 and info['topics_with_message_count'] == []
    bag.add_topic(
        '/clock', 'rosgraph_msgs/msg/Clock', [{'depth': 1, 'durability': 'transient_local'}]
    )
    info = read_metadata_yaml(tmp_path / 'live')
    (topic,) = info['topics_with_message_count']
    assert topic['topic_metadata']['name'] == '/clock' and topic['message_count'] == 0
    (qos,) = topic['topic_metadata']['offered_qos_profiles']
    assert qos['depth'] == 1 and qos['durability'] == 'transient_local'
    bag.write('/clock', message_class('rosgraph_msgs/msg/Clock')(), 5)
    bag.close()
    bag.close()  # idempotent
    assert read_metadata_yaml(tmp_path / 'live')['message_count'] == 1


def _listed(path):
    return [
        t['topic_metadata']['name'] for t in read_metadata_yaml(path)['topics_with_message_count']
    ]


def test_adding_topics_lists_them_once_at_the_end(tmp_path):
    bag = BagWriter(tmp_path / 'b', fsync=False)
    with bag.adding_topics():
        bag.add_topic('/a', 'std_msgs/msg/String')
        with bag.adding_topics():  # nested: the outermost block writes
            bag.add_topic('/b', 'std_msgs/msg/String')
        assert _listed(tmp_path / 'b') == []
        bag.write('/a', message_class('std_msgs/msg/String')(data='x'), 5)
    assert _listed(tmp_path / 'b') == ['/a', '/b']
    bag.add_topic('/c', 'std_msgs/msg/String')  # outside a block: at once
    assert _listed(tmp_path / 'b') == ['/a', '/b', '/c']
    with bag.adding_topics():  # the bag closed inside the block lists every topic
        bag.add_topic('/d', 'std_msgs/msg/String')
        bag.close()
    assert _listed(tmp_path / 'b') == ['/a', '/b', '/c', '/d']
    with RosbagsReader(tmp_path / 'b') as r:
        assert sorted(c.topic for c in r.connections) == ['/a', '/b', '/c', '/d']
    with pytest.raises(ValueError, match='closed'):
        with bag.adding_topics():
            pass


def test_qos_from_rclpy_profiles(tmp_path):
    from rclpy.qos import qos_profile_sensor_data

    with BagWriter(tmp_path / 'bag') as bag:
        bag.add_topic('/imu', 'sensor_msgs/msg/Imu', [qos_profile_sensor_data])
    with BagReader(tmp_path / 'bag') as reader:
        (topic,) = reader.topics()
    assert topic.qos_profiles == [
        {
            'history': 'keep_last',
            'depth': 5,
            'reliability': 'best_effort',
            'durability': 'volatile',
            'deadline': {'sec': 0, 'nsec': 0},
            'lifespan': {'sec': 0, 'nsec': 0},
            'liveliness': 'system_default',
            'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
            'avoid_ros_namespace_conventions': False,
        }
    ]


def test_refusals(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('')
    with pytest.raises(FileExistsError, match='not an empty directory'):
        BagWriter(tmp_path / 'full')
    with pytest.raises(ValueError, match='compression should be one of'):
        BagWriter(tmp_path / 'c', compression='gzip')
    with BagWriter(tmp_path / 'bag') as bag:
        channel = bag.add_topic('/imu', 'sensor_msgs/msg/Imu')
        assert bag.add_topic('/imu', 'sensor_msgs/Imu') == channel
        with pytest.raises(ValueError, match='was added with type sensor_msgs/msg/Imu'):
            bag.add_topic('/imu', 'std_msgs/msg/Header')
        imu = roll_to_imu(0, 0.0, 0.0, 'f')
        with pytest.raises(TypeError, match='integer number of nanoseconds'):
            bag.write('/imu', imu, 1.5)
        with pytest.raises(ValueError, match=r'in \[0, 2\*\*64\)'):
            bag.write('/imu', imu, -1)
        with pytest.raises(KeyError, match='/nope'):
            bag.write('/nope', imu, 1)
        with pytest.raises(TypeError, match='has type sensor_msgs/msg/Imu, got a std_msgs'):
            bag.write('/imu', message_class('std_msgs/msg/Header')(), 1)
        bag.write(channel, imu, 1)
    with pytest.raises(ValueError, match='is closed'):
        bag.write('/imu', imu, 2)


def test_exit_finishes_the_file_on_error(tmp_path):
    with pytest.raises(RuntimeError, match='boom'):
        with BagWriter(tmp_path / 'bag') as bag:
            bag.add_topic('/imu', 'sensor_msgs/msg/Imu')
            bag.write('/imu', roll_to_imu(0, 0.1, 0.2, 'f'), 10)
            raise RuntimeError('boom')
    with BagReader(tmp_path / 'bag') as reader:
        (message,) = reader.messages()
    assert message.data.angular_velocity.x == 0.2


class _Interrupting(list):
    """The queue of the chunk in progress, interrupted by a 'signal' right after an append."""

    def __init__(self, bag, items):
        super().__init__(items)
        self.bag = bag

    def append(self, item):
        super().append(item)
        self.bag.close()  # what the old handlers did: close, then raise
        raise KeyboardInterrupt


@pytest.mark.parametrize('where', ['before the record is queued', 'after'])
def test_a_handler_that_closes_and_raises_inside_a_write_leaves_whole_records(tmp_path, where):
    """Issue 11 item 4: a handler closing the bag and raising KeyboardInterrupt in the
    middle of write() must leave the records written before whole, the file finished."""
    bag = BagWriter(tmp_path / 'bag', chunk_duration_ns=None)
    bag.add_topic('/imu', 'sensor_msgs/msg/Imu')
    for i in range(5):
        bag.write('/imu', roll_to_imu(i, 0.0, float(i), 'f'), i + 1)
    if where == 'after':
        bag._pending = _Interrupting(bag, bag._pending)
    else:

        def interrupted(*args):
            bag.close()
            raise KeyboardInterrupt

        bag._split_wanted = interrupted
    with pytest.raises(KeyboardInterrupt):
        bag.write('/imu', roll_to_imu(5, 0.0, 5.0, 'f'), 6)
    assert bag.closed
    expected = [float(i) for i in range(6 if where == 'after' else 5)]
    with BagReader(tmp_path / 'bag') as reader:
        assert reader.verify() == len(expected)
        assert [m.data.angular_velocity.x for m in reader.messages()] == expected
    assert read_metadata_yaml(tmp_path / 'bag')['message_count'] == len(expected)


def test_close_from_a_real_signal_handler(tmp_path):
    bag = BagWriter(tmp_path / 'bag', chunk_duration_ns=50 * STEP_NS, fsync=False)
    bag.add_topic('/imu', 'sensor_msgs/msg/Imu')
    previous = signal.signal(signal.SIGALRM, lambda *_: bag.close())
    written = 0
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.05)
        for i in range(10**6):
            try:
                bag.write('/imu', roll_to_imu(i, 0.0, float(i), 'f'), i * STEP_NS)
            except ValueError:
                break
            written += 1
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    assert bag.closed and written > 0
    with BagReader(tmp_path / 'bag') as reader:
        assert reader.verify() == written
        rates = [m.data.angular_velocity.x for m in reader.messages()]
    assert rates == [float(i) for i in range(written)]
    assert read_metadata_yaml(tmp_path / 'bag')['message_count'] == written


def test_reader_filters_and_orders(tmp_path):
    rng = np.random.default_rng(7)
    times = rng.permutation(200) * STEP_NS
    with BagWriter(tmp_path / 'bag', chunk_duration_ns=None, chunk_size=4096) as bag:
        bag.add_topic('/a', 'rosgraph_msgs/msg/Clock')
        bag.add_topic('/b', 'rosgraph_msgs/msg/Clock')
        for k, t in enumerate(times):
            bag.write('/a' if k % 2 else '/b', _sample('rosgraph_msgs/msg/Clock', 0, rng), int(t))
    with BagReader(tmp_path / 'bag' / 'bag_0.mcap') as reader:
        everything = [m.log_time_ns for m in reader.messages(raw=True)]
        assert everything == sorted(times.tolist())
        only_a = list(reader.messages('/a', start_ns=50 * STEP_NS, end_ns=150 * STEP_NS))
        expected = sorted(
            int(t) for k, t in enumerate(times) if k % 2 and 50 * STEP_NS <= t < 150 * STEP_NS
        )
        assert [m.log_time_ns for m in only_a] == expected
        assert {m.topic for m in only_a} == {'/a'}
        raw = list(reader.read_raw(['/b']))
        assert [m.log_time_ns for m in raw] == sorted(
            int(t) for k, t in enumerate(times) if not k % 2
        )
        assert all(isinstance(m.data, bytes) for m in raw)
        assert [t.count for t in reader.topics()] == [100, 100]


def test_bag_info_and_format(bag):
    path, written = bag
    info = bag_info(path)
    total = sum(len(v) for v in written.values())
    assert info['files'] == ['roundtrip_0.mcap']
    assert info['bag_size'] == (path / 'roundtrip_0.mcap').stat().st_size
    assert info['storage_identifier'] == 'mcap' and info['ros_distro'] == 'jazzy'
    assert info['message_count'] == total
    assert info['duration_ns'] == info['end_ns'] - info['start_ns'] == 119 * STEP_NS + 4
    assert [t['name'] for t in info['topics']] == sorted(TOPICS)
    text = format_info(info)
    lines = text.split('\n')
    assert lines[0] == ''
    assert lines[1] == 'Files:             roundtrip_0.mcap'
    assert re.fullmatch(r'Bag size:          \d+\.\d KiB', lines[2])
    assert lines[3] == 'Storage id:        mcap'
    assert lines[4] == 'ROS Distro:        jazzy'
    assert lines[5] == 'Duration:          1.190000004s'
    assert re.fullmatch(
        r'Start:             [A-Z][a-z]{2} [ \d]\d \d{4} \d\d:\d\d:\d\d\.\d{9} '
        r'\(1700000000\.123456789\)',
        lines[6],
    )
    assert lines[7].endswith('(1700000001.313456793)')
    assert lines[8] == f'Messages:          {total}'
    assert lines[9] == (
        'Topic information: Topic: /clock | Type: rosgraph_msgs/msg/Clock | Count: 120 | '
        'Serialization Format: cdr'
    )
    assert lines[10].startswith(' ' * 19 + 'Topic: /diagnostics | Type: diagnostic_msgs/')
    assert lines[14:] == ['Service:           0', 'Service information: ']


def test_importing_msgs_util_does_not_import_rclpy():
    import subprocess
    import sys

    code = 'import sys, msgs_util; print(sorted(m for m in sys.modules if "rclpy" in m))'
    result = subprocess.run(
        [sys.executable, '-c', code],
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
        capture_output=True,
        text=True,
        check=True,
    )
    assert result.stdout.strip() == '[]'


def _foreign_mcap(path, **writer_options):
    """An MCAP file as another writer lays it out (rosbag2 presets, no CRC, no summary...)."""
    clock = message_class('rosgraph_msgs/msg/Clock')
    with open(path, 'wb') as stream:
        writer = Writer(stream, **writer_options)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema(
            'rosgraph_msgs/msg/Clock',
            'ros2msg',
            ros2msg_definition('rosgraph_msgs/Clock').encode(),
        )
        channel = writer.register_channel('/clock', 'cdr', schema, {'offered_qos_profiles': ''})
        for i in (3, 1, 2):  # out of order: read back in log-time order
            writer.add_message(channel, i, serialize_message(clock(clock=ns_to_stamp(i))), i)
        writer.finish()


@pytest.mark.parametrize(
    'options',
    [
        {'use_chunking': False},  # rosbag2's 'fastwrite' preset: messages outside chunks
        {'enable_crcs': False},  # rosbag2's default: no chunk CRC
        {
            'index_types': IndexType.NONE,
            'repeat_channels': False,
            'repeat_schemas': False,
            'use_statistics': False,
            'use_summary_offsets': False,
        },  # no summary at all
    ],
    ids=['unchunked', 'no-crc', 'no-summary'],
)
def test_reads_valid_files_of_other_layouts(tmp_path, options):
    _foreign_mcap(tmp_path / 'x.mcap', **options)
    with BagReader(tmp_path / 'x.mcap') as reader:
        assert [t.count for t in reader.topics()] == [3]
        assert [m.log_time_ns for m in reader.messages()] == [1, 2, 3]
        assert [m.data.clock.nanosec for m in reader.messages()] == [1, 2, 3]
        assert reader.verify() == 3
    assert bag_info(tmp_path / 'x.mcap')['message_count'] == 3


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_other_chunk_compressions(tmp_path, compression):
    with BagWriter(tmp_path / 'bag', compression=compression) as bag:
        bag.add_topic('/imu', 'sensor_msgs/msg/Imu')
        for i in range(10):
            bag.write('/imu', roll_to_imu(i, 0.0, float(i), 'f'), i)
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as stream:
        (index,) = make_reader(stream).get_summary().chunk_indexes
    assert index.compression == {'lz4': 'lz4', 'none': ''}[compression]
    with BagReader(tmp_path / 'bag') as reader:
        assert [m.data.angular_velocity.x for m in reader.messages()] == list(
            map(float, range(10))
        )


def test_several_files_are_merged_in_log_time_order(tmp_path):
    clock = message_class('rosgraph_msgs/msg/Clock')
    for name, times in (('a', range(0, 20, 2)), ('b', range(1, 20, 2))):
        with BagWriter(tmp_path / name) as bag:
            bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
            for t in times:
                bag.write('/clock', clock(clock=ns_to_stamp(t)), t)
    split = tmp_path / 'split'
    split.mkdir()
    (tmp_path / 'a' / 'a_0.mcap').rename(split / 'split_0.mcap')
    (tmp_path / 'b' / 'b_0.mcap').rename(split / 'split_1.mcap')
    with BagReader(split) as reader:  # no metadata.yaml: every .mcap, in name order
        assert [m.log_time_ns for m in reader.messages()] == list(range(20))
        assert [m.log_time_ns for m in reader.read_raw()] == list(range(20))
        assert [(t.name, t.count) for t in reader.topics()] == [('/clock', 20)]
        assert (reader.start_ns, reader.end_ns, reader.message_count) == (0, 19, 20)


def test_a_type_that_is_not_installed_fails_only_when_deserialized(tmp_path):
    from msgs_util import SchemaDefinition, SchemaNotFoundError

    with BagWriter(tmp_path / 'bag') as bag:
        bag.add_topic(
            '/thing',
            'not_installed_msgs/msg/Thing',
            schema=SchemaDefinition('not_installed_msgs/msg/Thing', 'ros2msg', 'int32 x\n'),
            type_hash='',
        )
        bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        bag.write('/thing', b'\x00\x01\x00\x00\x07\x00\x00\x00', 1)
        bag.write('/clock', message_class('rosgraph_msgs/msg/Clock')(), 2)
    with BagReader(tmp_path / 'bag') as reader:
        assert [m.topic for m in reader.messages('/clock')] == ['/clock']
        assert [m.data for m in reader.messages('/thing', raw=True)] == [
            b'\x00\x01\x00\x00\x07\x00\x00\x00'
        ]
        with pytest.raises(SchemaNotFoundError, match='not_installed_msgs'):
            list(reader.messages())
