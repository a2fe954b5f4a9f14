"""The ros2msg schema text of msgs_util.schema, checked against independent parsers."""

import os
import re
import sys
from pathlib import Path

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from msgs_util.schema import (
    DELIMITER,
    SchemaNotFoundError,
    interface_file,
    message_class,
    message_definition,
    msg_type_name,
    normalize_type_name,
    ros2msg_definition,
    split_type_name,
    type_description_hash,
)

NAMED_TYPES = [
    'sensor_msgs/msg/Imu',
    'sensor_msgs/msg/JointState',
    'diagnostic_msgs/msg/DiagnosticArray',
    'rosgraph_msgs/msg/Clock',
    'std_msgs/msg/Float64MultiArray',
]
PACKAGES = [
    'builtin_interfaces',
    'diagnostic_msgs',
    'geometry_msgs',
    'nav_msgs',
    'rosgraph_msgs',
    'sensor_msgs',
    'shape_msgs',
    'std_msgs',
    'stereo_msgs',
    'trajectory_msgs',
    'visualization_msgs',
]


def _all_types():
    names = []
    for package in PACKAGES:
        directory = Path(sys.prefix, 'share', package, 'msg')
        names += [f'{package}/msg/{p.stem}' for p in sorted(directory.glob('*.msg'))]
    return names


ALL_TYPES = _all_types()


def _sections(text):
    """Split a ros2msg text into (name or None, body) pairs."""
    parts = text.split(f'\n{DELIMITER}\n')
    out = [(None, parts[0])]
    for part in parts[1:]:
        head, _, body = part.partition('\n')
        assert head.startswith('MSG: '), head
        out.append((head[len('MSG: ') :], body))
    return out


def _closure(type_name):
    """Nested message types of a type, from its generated class (not from .msg text)."""
    from rosidl_parser.definition import AbstractNestedType, NamespacedType

    seen = set()
    stack = [type_name]
    while stack:
        cls = message_class(stack.pop())
        for slot in cls.SLOT_TYPES:
            if isinstance(slot, AbstractNestedType):
                slot = slot.value_type
            if isinstance(slot, NamespacedType):
                name = '/'.join([*slot.namespaces, slot.name])
                if name not in seen:
                    seen.add(name)
                    stack.append(name)
    return seen


def test_there_are_many_types():
    assert len(ALL_TYPES) > 100
    assert set(NAMED_TYPES) <= set(ALL_TYPES)


def test_clock_text_is_exactly_rosbag2s():
    # rosbag2_cpp LocalMessageDefinitionSource: own text, then '\n', 80 '=', 'MSG: <name as
    # the field spells it>', and the dependency's text.
    clock = (Path(sys.prefix) / 'share/rosgraph_msgs/msg/Clock.msg').read_text()
    time = (Path(sys.prefix) / 'share/builtin_interfaces/msg/Time.msg').read_text()
    expected = f'{clock}\n{"=" * 80}\nMSG: builtin_interfaces/Time\n{time}'
    assert ros2msg_definition('rosgraph_msgs/msg/Clock') == expected


def test_imu_dependency_order():
    # Depth first, each level's dependencies sorted (rosbag2 keeps them in a std::set).
    names = [name for name, _ in _sections(ros2msg_definition('sensor_msgs/msg/Imu'))[1:]]
    assert names == [
        'geometry_msgs/Quaternion',
        'geometry_msgs/Vector3',
        'std_msgs/Header',
        'builtin_interfaces/Time',
    ]


def test_same_package_dependency_is_named_with_the_package():
    names = [n for n, _ in _sections(ros2msg_definition('diagnostic_msgs/msg/DiagnosticArray'))]
    # DiagnosticStatus.msg says 'KeyValue[] values'
    assert names[1:] == [
        'diagnostic_msgs/DiagnosticStatus',
        'diagnostic_msgs/KeyValue',
        'std_msgs/Header',
        'builtin_interfaces/Time',
    ]


@pytest.mark.parametrize('type_name', ALL_TYPES)
def test_structure_and_completeness(type_name):
    text = ros2msg_definition(type_name)
    sections = _sections(text)
    own = interface_file(type_name).read_text()
    assert sections[0][1] == own
    names = [name for name, _ in sections[1:]]
    assert len(names) == len(set(names)), 'a dependency appears twice'
    for name, body in sections[1:]:
        assert re.fullmatch(r'[a-z0-9_]+/[A-Za-z0-9_]+', name)
        dependency = interface_file(name).read_text()
        assert body == dependency
    assert {normalize_type_name(n) for n in names} == _closure(type_name)
    for line in text.splitlines():
        if set(line) == {'='}:
            assert len(line) == 80


@pytest.mark.parametrize('type_name', ALL_TYPES)
def test_rosbags_parses_it_and_gets_the_installed_hash(type_name):
    typestore = get_typestore(Stores.EMPTY)
    types = get_types_from_msg(ros2msg_definition(type_name), type_name)
    typestore.register(types)
    assert set(types) == {type_name} | _closure(type_name)
    if 'char' in ros2msg_definition(type_name).split():
        pytest.skip('rosbags hashes char differently from rosidl (uint8)')
    # The REP-2011 hash covers every field name and type, recursively: the text says it all.
    assert typestore.hash_rihs01(type_name) == type_description_hash(type_name)


@pytest.mark.parametrize('type_name', NAMED_TYPES)
def test_rosbags_fields_match_the_generated_class(type_name):
    typestore = get_typestore(Stores.EMPTY)
    typestore.register(get_types_from_msg(ros2msg_definition(type_name), type_name))
    for name in {type_name} | _closure(type_name):
        _, fields = typestore.fielddefs[name]
        assert [f for f, _ in fields] == list(message_class(name).get_fields_and_field_types())


@pytest.mark.parametrize('type_name', NAMED_TYPES)
def test_mcap_ros2_parser_reads_it(type_name):
    dynamic = pytest.importorskip('mcap_ros2._dynamic')
    decoders = dynamic.generate_dynamic(type_name, ros2msg_definition(type_name))
    assert type_name in decoders or type_name.replace('/msg/', '/') in decoders


def _write_package(prefix, package, files):
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True, exist_ok=True)
    (index / package).write_text('')
    msg = prefix / 'share' / package / 'msg'
    msg.mkdir(parents=True)
    for name, text in files.items():
        (msg / f'{name}.msg').write_text(text)


SYNTHETIC = {
    'Reading': (
        '# A reading, with everything the .msg grammar allows\n'
        'Header header  # the ROS 1 shorthand for std_msgs/Header\n'
        'int32 MODE_A=1\n'
        'string NAME="roll" # a string constant\n'
        'float64 gain 2.5\n'
        'int32[] counts [1, 2, 3]\n'
        'float64[3] vector\n'
        'Sample[<=4] samples\n'
        'Sample[] more\n'
        'string<=8 label\n'
        'uint8[<=16] raw\n'
        '   bool flag   # indented\n'
    ),
    'Sample': 'builtin_interfaces/Duration age\nfloat32 value -1.0\n',
}


@pytest.fixture
def synthetic_prefix(tmp_path, monkeypatch):
    _write_package(tmp_path, 'test_gyro_msgs', SYNTHETIC)
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'{tmp_path}{os.pathsep}{sys.prefix}')
    return tmp_path


def test_shorthand_header_constants_defaults_and_bounds(synthetic_prefix):
    text = ros2msg_definition('test_gyro_msgs/msg/Reading')
    names = [name for name, _ in _sections(text)[1:]]
    assert names == [
        'std_msgs/Header',
        'builtin_interfaces/Time',
        'test_gyro_msgs/Sample',
        'builtin_interfaces/Duration',
    ]
    assert _sections(text)[0][1] == SYNTHETIC['Reading']
    typestore = get_typestore(Stores.EMPTY)
    typestore.register(get_types_from_msg(text, 'test_gyro_msgs/msg/Reading'))
    consts, fields = typestore.fielddefs['test_gyro_msgs/msg/Reading']
    assert [c[0] for c in consts] == ['MODE_A', 'NAME']
    assert [f for f, _ in fields] == [
        'header',
        'gain',
        'counts',
        'vector',
        'samples',
        'more',
        'label',
        'raw',
        'flag',
    ]


def test_share_directory_falls_back_on_sys_prefix(monkeypatch):
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    path = interface_file('sensor_msgs/msg/Imu')
    assert path == Path(sys.prefix) / 'share' / 'sensor_msgs' / 'msg' / 'Imu.msg'
    assert ros2msg_definition('sensor_msgs/Imu').startswith(path.read_text())


def test_unknown_types_are_refused(synthetic_prefix):
    with pytest.raises(SchemaNotFoundError, match='no_such_pkg'):
        ros2msg_definition('no_such_pkg/msg/Thing')
    with pytest.raises(SchemaNotFoundError, match=r'Nope\.msg'):
        ros2msg_definition('std_msgs/msg/Nope')
    with pytest.raises(SchemaNotFoundError, match='no Python class'):
        message_class('test_gyro_msgs/msg/Reading')
    with pytest.raises(ValueError, match='pkg/msg/Type or pkg/Type'):
        split_type_name('Imu')
    assert type_description_hash('test_gyro_msgs/msg/Reading') == ''


def test_message_definition_falls_back_on_idl(tmp_path, monkeypatch):
    share = tmp_path / 'share'
    _write_package(tmp_path, 'idl_only_msgs', {})
    (share / 'idl_only_msgs' / 'msg' / 'Thing.idl').write_text(
        '#include "builtin_interfaces/msg/Time.idl"\nmodule idl_only_msgs { };\n'
    )
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'{tmp_path}{os.pathsep}{sys.prefix}')
    schema = message_definition('idl_only_msgs/msg/Thing')
    assert schema.encoding == 'ros2idl'
    assert schema.text.startswith(f'{DELIMITER}\nIDL: idl_only_msgs/msg/Thing\n#include')
    assert f'\n{DELIMITER}\nIDL: builtin_interfaces/msg/Time\n' in schema.text
    assert message_definition('sensor_msgs/Imu').encoding == 'ros2msg'


def test_names_classes_and_hashes():
    from sensor_msgs.msg import Imu

    assert normalize_type_name('sensor_msgs/Imu') == 'sensor_msgs/msg/Imu'
    assert message_class('sensor_msgs/msg/Imu') is Imu
    assert msg_type_name(Imu()) == msg_type_name(Imu) == 'sensor_msgs/msg/Imu'
    with pytest.raises(TypeError, match='not a generated ROS 2 message'):
        msg_type_name(3)
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    for name in NAMED_TYPES:
        assert type_description_hash(name) == jazzy.hash_rihs01(name)
