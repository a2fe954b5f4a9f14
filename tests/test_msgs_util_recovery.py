"""Truncated and corrupted bags: clear errors from BagReader, exact recovery by recover_bag.

What is intact is established with the mcap library's own record classes (the chunk
indexes of the unbroken file and its chunks broken up into records), not with the scanner
under test.
"""

import os
import random
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore

from msgs_util import (
    BagCorruptError,
    BagReader,
    BagWriter,
    _records,
    arrays_to_joint_state,
    read_metadata_yaml,
    recover_bag,
    roll_to_imu,
)

REPO = Path(__file__).resolve().parents[1]
T0_NS = 1_700_000_000_000_000_000
STEP_NS = 10_000_000
CHUNK_NS = 200_000_000
RECOVER_HINT = 'gyro-errors bag recover'


def _write(path, seconds=3):
    rng = np.random.default_rng(11)
    with BagWriter(path, chunk_duration_ns=CHUNK_NS, custom_data={'run': 'test'}) as bag:
        bag.add_topic('/roll/imu', 'sensor_msgs/msg/Imu', [{'depth': 50}])
        bag.add_topic('/joints', 'sensor_msgs/msg/JointState')
        for i in range(int(seconds * 1e9) // STEP_NS):
            t = T0_NS + i * STEP_NS
            bag.write('/roll/imu', roll_to_imu(t, float(rng.normal()), 0.1, 'imu'), t)
            if i % 2 == 0:
                joints = arrays_to_joint_state(t, ['a', 'b'], rng.normal(size=2))
                bag.write('/joints', joints, t + 1)


class Layout:
    """The chunks of an unbroken file and the messages in each, in file order."""

    def __init__(self, mcap_path):
        self.data = mcap_path.read_bytes()
        with open(mcap_path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
            channels = {i: c.topic for i, c in summary.channels.items()}
            self.indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
            self.chunks = []
            for index in self.indexes:
                stream.seek(index.chunk_start_offset + 9)  # past opcode and record length
                records = breakup_chunk(Chunk.read(ReadDataStream(stream)), validate_crc=True)
                self.chunks.append(
                    [
                        (channels[r.channel_id], r.log_time, r.data)
                        for r in records
                        if isinstance(r, Message)
                    ]
                )
        footer = len(self.data) - 8 - 29  # closing magic, Footer record
        self.summary_start = int.from_bytes(self.data[footer + 9 : footer + 17], 'little')

    def messages(self, chunks):
        return [m for k in chunks for m in self.chunks[k]]


@pytest.fixture(scope='module')
def original(tmp_path_factory):
    path = tmp_path_factory.mktemp('original') / 'bag'
    _write(path)
    layout = Layout(path / 'bag_0.mcap')
    assert len(layout.chunks) >= 10
    return path, layout


def _broken_copy(original_path, tmp_path, data, name='broken'):
    broken = tmp_path / name
    broken.mkdir()
    shutil.copy(original_path / 'metadata.yaml', broken / 'metadata.yaml')
    (broken / 'bag_0.mcap').write_bytes(data)
    return broken


def _recovered(path):
    with BagReader(path) as reader:
        return [(m.topic, m.log_time_ns, m.data) for m in reader.messages(raw=True)]


def _cut_points(layout):
    """(name, offset, indexes of the chunks that stay whole)."""
    idx = layout.indexes
    n = len(idx)
    k = n // 2
    return [
        ('inside the first chunk', idx[0].chunk_start_offset + idx[0].chunk_length // 2, []),
        ('mid chunk k', idx[k].chunk_start_offset + idx[k].chunk_length // 3, range(k)),
        ('chunk k record header', idx[k].chunk_start_offset + 5, range(k)),
        ('just after chunk k', idx[k].chunk_start_offset + idx[k].chunk_length, range(k + 1)),
        ('at chunk k+1', idx[k + 1].chunk_start_offset, range(k + 1)),
        ('last chunk, last byte', idx[-1].chunk_start_offset + idx[-1].chunk_length - 1,
         range(n - 1)),
        ('inside the summary', layout.summary_start + 40, range(n)),
        ('the last byte', len(layout.data) - 1, range(n)),
    ]  # fmt: skip


def test_truncated_files_give_a_clear_error_and_recover_exactly(original, tmp_path):
    path, layout = original
    for i, (name, offset, whole) in enumerate(_cut_points(layout)):
        broken = _broken_copy(path, tmp_path, layout.data[:offset], f'cut{i}')
        expected = layout.messages(whole)
        with pytest.raises(BagCorruptError, match='is corrupted') as caught:
            BagReader(broken)
        error = caught.value
        assert error.intact_messages == len(expected), name
        assert error.intact_chunks == len(whole), name
        if expected:
            assert RECOVER_HINT in str(error) and f'{len(expected)} messages' in str(error)
        else:
            assert 'nothing can be recovered' in str(error)
        assert 'Traceback' not in str(error)

        report = recover_bag(broken, tmp_path / f'fixed{i}')
        assert report.messages_recovered == len(expected), name
        with BagReader(tmp_path / f'fixed{i}') as reader:  # even with no message left
            assert [t.name for t in reader.topics()] == ['/roll/imu', '/joints']
        assert report.chunks_intact == len(whole)
        assert report.truncated
        assert _recovered(tmp_path / f'fixed{i}') == sorted(expected, key=lambda m: m[1])
        topics = {m[0] for m in expected}
        assert {t: report.messages_per_topic[t] for t in topics} == {
            t: sum(1 for m in expected if m[0] == t) for t in topics
        }


def test_recovered_bag_keeps_schemas_channels_and_metadata(original, tmp_path):
    path, layout = original
    idx = layout.indexes[4]
    broken = _broken_copy(path, tmp_path, layout.data[: idx.chunk_start_offset + 100])
    recover_bag(broken, tmp_path / 'fixed')
    with BagReader(path) as a, BagReader(tmp_path / 'fixed') as b:
        assert [t._replace(count=0) for t in a.topics()] == [
            t._replace(count=0) for t in b.topics()
        ]
        for topic in a.topics():
            assert a.schema(topic.name) == b.schema(topic.name)
    metadata = read_metadata_yaml(tmp_path / 'fixed')
    assert metadata['custom_data'] == {'run': 'test'}
    assert metadata['ros_distro'] == 'jazzy'
    assert metadata['message_count'] == len(layout.messages(range(4)))
    # ... and the independent reader agrees.
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(tmp_path / 'fixed') as reader:
        got = [(c.topic, t) for c, t, raw in reader.messages()]
        for c, _, raw in reader.messages():
            jazzy.deserialize_cdr(raw, c.msgtype)
    assert got == sorted(((m[0], m[1]) for m in layout.messages(range(4))), key=lambda m: m[1])


def _flip(data, offset, bit=3):
    data = bytearray(data)
    data[offset] ^= 1 << bit
    return bytes(data)


def test_a_flipped_byte_in_a_chunk_loses_that_chunk_only(original, tmp_path):
    path, layout = original
    k = 3
    index = layout.indexes[k]
    broken = _broken_copy(
        path, tmp_path, _flip(layout.data, index.chunk_start_offset + index.chunk_length // 2)
    )
    with BagReader(broken) as reader:  # the summary is intact: the damage shows when read
        with pytest.raises(BagCorruptError, match=f'the chunk at byte {index.chunk_start_offset}'):
            list(reader.messages())
        with pytest.raises(BagCorruptError, match=RECOVER_HINT):
            reader.verify()
    keep = [j for j in range(len(layout.chunks)) if j != k]
    report = recover_bag(broken, tmp_path / 'fixed')
    assert report.messages_recovered == len(layout.messages(keep))
    assert not report.truncated and report.chunks_intact == len(layout.chunks) - 1
    assert report.bytes_skipped == index.chunk_length
    (lost,) = report.lost_chunks
    assert lost.offset == index.chunk_start_offset
    assert lost.start_ns == index.message_start_time
    lost_topics = [m[0] for m in layout.chunks[k]]
    assert lost.messages_per_topic == {t: lost_topics.count(t) for t in set(lost_topics)}
    assert report.lost_per_topic == lost.messages_per_topic
    assert report.expected_source == 'statistics'
    assert _recovered(tmp_path / 'fixed') == layout.messages(keep)
    assert f'lost chunk at byte {index.chunk_start_offset}' in report.format()


def test_a_flipped_byte_in_the_summary(original, tmp_path):
    path, layout = original
    broken = _broken_copy(path, tmp_path, _flip(layout.data, layout.summary_start + 30))
    with pytest.raises(BagCorruptError, match='summary CRC mismatch'):
        BagReader(broken)
    report = recover_bag(broken, tmp_path / 'fixed')
    assert report.messages_recovered == len(layout.messages(range(len(layout.chunks))))


def test_random_flips_never_escape_as_other_errors(original, tmp_path):
    path, layout = original
    everything = layout.messages(range(len(layout.chunks)))
    largest = max(len(c) for c in layout.chunks)
    rng = random.Random(5)
    for trial in range(40):
        offset = rng.randrange(8, len(layout.data))
        data = _flip(layout.data, offset, rng.randrange(8))
        broken = _broken_copy(path, tmp_path, data, f'flip{trial}')
        try:
            with BagReader(broken) as reader:
                read = [(m.topic, m.log_time_ns, m.data) for m in reader.messages(raw=True)]
            # Undetected flips are in bytes no reader needs (indexes, time bounds, copies).
            assert sorted(read, key=lambda m: m[1]) == sorted(everything, key=lambda m: m[1])
        except BagCorruptError as error:
            assert 'is corrupted' in str(error)
        report = recover_bag(broken, tmp_path / f'fixed{trial}')
        assert report.messages_recovered >= len(everything) - largest, (offset, report.format())


def test_stale_metadata_counts_are_reported_as_such(original, tmp_path):
    path, layout = original
    idx = layout.indexes[2]
    broken = _broken_copy(path, tmp_path, layout.data[: idx.chunk_start_offset + 10])
    report = recover_bag(broken, tmp_path / 'fixed')
    assert report.expected_source == 'metadata.yaml'
    total = len(layout.messages(range(len(layout.chunks))))
    assert sum(report.lost_per_topic.values()) == total - report.messages_recovered


def test_refusals(original, tmp_path):
    path, _ = original
    with pytest.raises(ValueError, match='should differ'):
        recover_bag(path, path)
    garbage = tmp_path / 'garbage'
    garbage.mkdir()
    (garbage / 'x.mcap').write_bytes(os.urandom(1000))
    with pytest.raises(BagCorruptError, match='nothing can be recovered'):
        recover_bag(garbage, tmp_path / 'fixed')
    assert not (tmp_path / 'fixed').exists()
    with pytest.raises(BagCorruptError, match='does not start with the MCAP magic'):
        BagReader(garbage / 'x.mcap')
    with pytest.raises(FileNotFoundError):
        recover_bag(tmp_path / 'nope', tmp_path / 'fixed2')
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'empty' / 'e.mcap').write_bytes(b'')
    with pytest.raises(BagCorruptError, match='nothing can be recovered'):
        BagReader(tmp_path / 'empty' / 'e.mcap')


def test_the_scanner_agrees_with_the_mcap_library_on_an_unbroken_file(original):
    _, layout = original
    scan = _records.scan_file(layout.data)
    assert scan.finished and not scan.truncated and not scan.problems
    assert [c.offset for c in scan.chunks] == [i.chunk_start_offset for i in layout.indexes]
    assert [c.message_count for c in scan.chunks] == [len(c) for c in layout.chunks]


CHILD = r"""
import sys, time
from msgs_util import BagWriter, roll_to_imu
bag = BagWriter(sys.argv[1], chunk_duration_ns=200_000_000)
bag.add_topic('/roll/imu', 'sensor_msgs/msg/Imu')
t0 = 1_700_000_000_000_000_000
i = 0
while True:
    t = t0 + i * 10_000_000
    bag.write('/roll/imu', roll_to_imu(t, 1e-3 * i, 0.1, 'imu'), t)
    i += 1
    print(i, flush=True)
    time.sleep(0.0002)
"""


def _kill_after(path, at_least, timeout_s=60.0):
    """Run the writer child, SIGKILL it once it said ``at_least`` messages were written."""
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')]),
    )
    child = subprocess.Popen(
        [sys.executable, '-c', CHILD, str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        cwd=REPO,
    )
    written = 0
    deadline = time.monotonic() + timeout_s
    try:
        while written < at_least:
            remaining = deadline - time.monotonic()
            assert remaining > 0, 'the child did not report in time'
            ready, _, _ = select.select([child.stdout], [], [], remaining)
            if not ready:
                continue
            line = child.stdout.readline()
            assert line, f'the child ended: {child.stderr.read().decode()}'
            written = int(line)
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait(timeout=30)
        child.stdout.close()
        child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    return written


@pytest.mark.parametrize('at_least', [150, 333, 517])
def test_sigkill_loses_at_most_one_chunk_duration(tmp_path, at_least):
    bag = tmp_path / 'killed'
    written = _kill_after(bag, at_least)
    assert read_metadata_yaml(bag)['topics_with_message_count'][0]['topic_metadata']['name'] == (
        '/roll/imu'
    )
    with pytest.raises(BagCorruptError, match=RECOVER_HINT):
        BagReader(bag)
    report = recover_bag(bag, tmp_path / 'fixed')
    recovered = report.messages_recovered
    per_chunk = CHUNK_NS // STEP_NS  # messages in one chunk duration of log time
    # Measured: lost = written - recovered is at most the messages of the unfinished chunk.
    print(
        f'SIGKILL after {written} reported: {recovered} recovered, '
        f'{written - recovered} lost (bound {per_chunk})'
    )
    assert recovered >= written - per_chunk
    times = [m[1] for m in _recovered(tmp_path / 'fixed')]
    assert times == [T0_NS + i * STEP_NS for i in range(recovered)], 'a gap-free prefix'
