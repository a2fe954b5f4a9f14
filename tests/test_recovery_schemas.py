"""Recovery writes only schemas that parse and have the recorded type hash.

A Schema record outside the chunks has no CRC: damage there reaches the recovery. Each case
writes a bag, damages the text of one schema in the file (the same length, so that the rest
of the file stays in place), recovers it, and checks what came back.
"""


import pytest

from msgs_util import BagWriter, recover_bag
from msgs_util.schema import (
    SchemaDefinition,
    SchemaError,
    check_definition,
    message_definition,
    type_description_hash,
)

IMU = 'sensor_msgs/msg/Imu'
# a type no ament prefix holds: only the bag has its definition
CUSTOM = SchemaDefinition('gyro_test_msgs/msg/Sample', 'ros2msg', 'float64 value\nint32 count\n')


def _bag(tmp_path):
    import numpy as np

    from msgs_util import roll_to_imu_batch

    bag = tmp_path / 'bag'
    with BagWriter(bag, fsync=False) as w:
        w.add_topic('/roll/imu', IMU)
        custom_hash = check_definition(CUSTOM)
        w.add_topic('/sample', CUSTOM.name, schema=CUSTOM, type_hash=custom_hash)
        t = np.arange(1, 11, dtype=np.int64) * 1_000_000
        w.write_many([('/roll/imu', t, roll_to_imu_batch(t, np.zeros(10), np.ones(10)))])
        for k in range(10):
            w.write('/sample', b'\x00\x01\x00\x00' + bytes(8) + k.to_bytes(4, 'little'), k + 1)
    return bag, custom_hash


def _damage(bag, old, new):
    assert len(old) == len(new)
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    assert data.count(old) >= 1
    mcap.write_bytes(data.replace(old, new, 1))  # the first: the record outside the chunks


def _rosbags_topics(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        return {c.topic: sum(1 for _ in reader.messages([c])) for c in reader.connections}


def test_check_definition_parses_and_hashes():
    for name in (IMU, 'sensor_msgs/msg/JointState', 'diagnostic_msgs/msg/DiagnosticArray'):
        assert check_definition(message_definition(name)) == type_description_hash(name)
    imu = message_definition(IMU)
    with pytest.raises(SchemaError, match='is not the recorded type hash'):
        check_definition(imu._replace(text=imu.text.replace('float64[9]', 'float64[1]', 1)),
                         type_description_hash(IMU))
    with pytest.raises(SchemaError, match='does not parse'):
        check_definition(imu._replace(text=imu.text.replace('float64', 'float65', 1)))
    with pytest.raises(SchemaError, match='not defined'):
        check_definition(imu._replace(text=imu.text.split('=' * 80)[0]))
    with pytest.raises(SchemaError, match='type name'):
        check_definition(imu._replace(name='sensor msgs/Imu'))
    with pytest.raises(SchemaError, match='encoding'):
        check_definition(imu._replace(encoding='jsonschema'))


def test_a_damaged_schema_is_replaced_by_the_installed_one(tmp_path):
    bag, _ = _bag(tmp_path)
    # parses, but another type: its hash gives it away
    _damage(bag, b'float64[9] orientation_covariance', b'float64[1] orientation_covariance')
    (bag / 'metadata.yaml').unlink(missing_ok=True)
    report = recover_bag(bag, tmp_path / 'fixed')
    assert report.messages_per_topic == {'/roll/imu': 10, '/sample': 10}
    assert any('/roll/imu: its schema is damaged' in p and 'installed definition' in p
               for p in report.problems), report.problems
    assert _rosbags_topics(tmp_path / 'fixed') == {'/roll/imu': 10, '/sample': 10}


def test_a_damaged_schema_of_an_unknown_type_drops_its_channel(tmp_path):
    bag, _ = _bag(tmp_path)
    _damage(bag, b'int32 count', b'int32 co@nt')  # does not parse; no installed definition
    report = recover_bag(bag, tmp_path / 'fixed')
    assert report.messages_per_topic == {'/roll/imu': 10}
    assert any('/sample' in p and 'dropped' in p for p in report.problems), report.problems
    assert any(p.startswith('10 messages of /sample dropped') for p in report.problems)
    assert _rosbags_topics(tmp_path / 'fixed') == {'/roll/imu': 10}


def test_an_intact_schema_is_kept(tmp_path):
    bag, custom_hash = _bag(tmp_path)
    report = recover_bag(bag, tmp_path / 'fixed')
    assert not [p for p in report.problems if 'schema' in p]
    from mcap.reader import make_reader

    with open(next((tmp_path / 'fixed').glob('*.mcap')), 'rb') as f:
        schemas = {s.name: s.data.decode() for s in make_reader(f).get_summary().schemas.values()}
    assert schemas[CUSTOM.name] == CUSTOM.text
    assert schemas[IMU] == message_definition(IMU).text
