"""``gyro-errors import``: logger files to a suite bag, the same bytes as the node publishes,
and what replay, identify and report make of it (the shared logs where present).

Cost: the generated log (120 s at 5 Hz, 3 000 lines) reads in 0.1 s; the node's run of the
same file about 2 s; the shared logs' import 0.4 s, their identification 1-2 s each.
"""

import functools
import json
import math
import operator
from pathlib import Path

import numpy as np
import pytest

from gyro_nodes.cli import main
from gyro_nodes.offline import nmea_log, records
from ros_helpers import param

REPO = Path(__file__).resolve().parents[1]
NBP = REPO / '..' / 'shared' / 'data' / 'nbp1406'
S330 = NBP / 'NBP1406_s330-2014-08-01'
GYR1 = NBP / 'NBP1406_gyr1-2014-08-01'


def nmea(body):
    cs = functools.reduce(operator.xor, map(ord, body), 0)
    return f'${body}*{cs:02X}'


def _stamp(t_s):
    sec = int(t_s)
    us = int(round((t_s - sec) * 1e6))
    return f'2014-08-01T12:{sec // 60:02d}:{sec % 60:02d}.{us:06d}Z'


def _random_roll_deg(n, dt, seed=18):
    from gyro_nodes.core.roll import RollGenerator, RollProcess

    roll = RollProcess.from_params(form='angle', variance=0.003, mu=0.1, lam=0.63)
    _, x = RollGenerator(roll, dt, np.random.default_rng(seed)).next(n)
    return np.degrees(x[:, 0])


def _log(path, n=600, dt=0.2, rates=True, gyro=True, roll_deg=None):
    """A Seapath + gyrocompass log: roll 3 deg at 10 s (or ``roll_deg``), heading 90 + 2
    deg at 30 s; the gyrocompass 0.1 deg off the INS. With ``rates``, ``PSXN,24`` after
    each ``PSXN,23``."""
    lines = []
    for k in range(n):
        t = k * dt
        roll = 3.0 * math.sin(2 * math.pi * t / 10.0) if roll_deg is None else roll_deg[k]
        head = 90.0 + 2.0 * math.sin(2 * math.pi * t / 30.0)
        droll = 3.0 * 2 * math.pi / 10.0 * math.cos(2 * math.pi * t / 10.0)
        if k % 5 == 0:
            lines.append(f'{_stamp(t + 0.01)} ' + nmea('PSXN,20,1,0,0,0'))
        lines.append(f'{_stamp(t + 0.02)} ' + nmea(f'PSXN,23,{roll:.2f},0.50,{head:.2f},0.1'))
        if rates:
            lines.append(f'{_stamp(t + 0.03)} ' + nmea(f'PSXN,24,{droll:.2f},0.00,0.00,0.00'))
        lines.append(f'{_stamp(t + 0.04)} ' + nmea(f'INHDT,{head:.2f},T'))
        if gyro:
            lines.append(f'{_stamp(t + 0.05)} ' + nmea(f'HEHDT,{head + 0.1:.2f},T'))
    path.write_text('\n'.join(lines) + '\n')
    return path


def _bag_messages(bag):
    from msgs_util import BagReader

    out = {}
    with BagReader(bag) as r:
        for m in r.read_raw([t.name for t in r.topics()]):
            out.setdefault(m.topic.strip('/'), []).append(bytes(m.data))
    return out


def _bag_record(bag, topic='/motion_sensor/params'):
    """The text of the bag's motion sensor record (exactly one) and its log time."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from msgs_util import BagReader

    with BagReader(bag) as r:
        types = {t.name: (t.type, t.qos_profiles) for t in r.topics()}
        msgs = list(r.read_raw([topic]))
    assert types[topic][0] == 'std_msgs/msg/String', types
    assert types[topic][1][0]['durability'] == 'transient_local'  # latched, as the node's
    assert len(msgs) == 1
    return deserialize_message(bytes(msgs[0].data), String).data, msgs[0].log_time_ns


def test_import_writes_the_topics_and_counts(tmp_path, capsys):
    log = _log(tmp_path / 'seapath.log')
    bag = tmp_path / 'bag'
    assert main(['import', str(log), '--out', str(bag), '--json']) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc['topics'] == {
        '/roll/imu': 600,
        '/heading/gyrocompass': 600,
        '/heading/reference': 600,
    }
    c = doc['files'][str(log)]
    assert c['lines'] == 600 * 4 + 120 and c['rejected'] == 0 and c['accepted'] == c['lines']
    # PSXN,20 says reduced horizontal quality: the attitude is normal
    assert c['quality_attitude_reduced'] == 0 and c['quality_attitude_normal'] == 600
    t, angle, rate = records.read_bag(bag)
    assert t.size == 600 and rate is not None
    # the angle: 0.01 deg resolution; the rate (PSXN,24) read, the first cycle's not
    # (the reader learns that rates follow the attitude from that cycle)
    expected = np.radians(np.round(3.0 * np.sin(2 * np.pi * np.arange(600) * 0.2 / 10.0), 2))
    np.testing.assert_allclose(angle, expected, atol=1e-12)
    assert np.isnan(rate[0]) and np.isfinite(rate[1:]).all()
    # the motion sensor's record: how the stamps were made (the default: the logger's
    # receive stamp, no latency), at the bag's first stamp
    from gyro_nodes.pipeline.param_records import parse_params_record

    text, log_ns = _bag_record(bag)
    rec = parse_params_record(text)
    assert rec.kind == 'motion_sensor' and rec.node == '/motion_sensor'
    assert rec.params == {
        'source_kind': 'file',
        'stamp': 'receive',
        'latency_s': 0.0,
        'allow_missing_checksum': False,
        'gyrocompass_talkers': ['HE'],
        'frame_id': 'base_link',
        'cycle_s': 0.5,
        'device_max_age_s': 2.0,
    }
    assert rec.record['sources'] == [f'file://{log}']
    first = nmea_log.read_logs([log]).topics
    assert log_ns == min(int(t[0]) for t, _ in first.values())
    # a bag is refused over an existing one, a missing file by name
    assert main(['import', str(log), '--out', str(bag)]) == 2
    assert main(['import', str(tmp_path / 'nope'), '--out', str(tmp_path / 'b2')]) == 2
    assert 'nope: no such file' in capsys.readouterr().err


def test_the_bag_holds_the_bytes_the_node_publishes(
    tmp_path, ros_context, events_executor, spin_until, unique_topic
):
    """One code path: the node on ``file://`` (speed 0) and ``import`` of the same file
    give the same messages, byte for byte, on every topic, and the same record of their
    settings (the node's latched ``motion_sensor/params``, the bag's), character for
    character."""
    from rclpy.node import Node
    from sensor_msgs.msg import Imu
    from std_msgs.msg import String

    from gyro_nodes.nodes._common import QOS_DATA, QOS_LATCHED
    from gyro_nodes.nodes.motion_sensor import MotionSensorNode

    log = _log(tmp_path / 'seapath.log', n=200)
    bag = tmp_path / 'bag'
    settings = dict(latency_s=0.125, gyrocompass_talkers=('HE',), allow_missing_checksum=True)
    nmea_log.import_logs([log], bag, **settings)
    want = _bag_messages(bag)
    assert want.pop('motion_sensor/params')  # the record: compared below, as text
    ns = f'/{unique_topic}'
    # the same import under the node's namespace: the record names the same node
    nmea_log.import_logs([log], tmp_path / 'bag_ns', namespace=unique_topic, **settings)
    text, _ = _bag_record(tmp_path / 'bag_ns', f'{ns}/motion_sensor/params')
    tap = Node('tap', context=ros_context, namespace=ns)
    got = {t: [] for t in want}
    for topic in want:
        tap.create_subscription(Imu, topic, got[topic].append, QOS_DATA, raw=True)
    events_executor.add_node(tap)
    node = MotionSensorNode(
        context=ros_context,
        namespace=ns,
        parameter_overrides=[
            param('source', f'file://{log}'),
            param('speed', 0.0),
            param('latency_s', 0.125),
            param('gyrocompass_talkers', 'HE'),
            param('allow_missing_checksum', True),
        ],
    )
    events_executor.add_node(node)
    # latched: a subscriber that comes after the node still gets its record
    records = []
    tap.create_subscription(String, 'motion_sensor/params', records.append, QOS_LATCHED)
    assert spin_until(
        events_executor,
        lambda: node.finished and all(len(got[t]) == len(want[t]) for t in want),
        30.0,
    ), ({t: len(v) for t, v in got.items()}, node.reader.counts.as_dict())
    for topic in want:
        assert [bytes(m) for m in got[topic]] == want[topic], topic
    assert spin_until(events_executor, lambda: records, 10.0)
    assert [r.data for r in records] == [text] == [node.record]


def test_a_live_run_records_the_motion_sensors_record(
    tmp_path, ros_context, events_executor, spin_until, unique_topic
):
    """The way docs/sensors.md gives to keep the stamp mode of a live run: the error
    estimator records ``motion_sensor/params`` (``bag_extra_topics``, type and latched QoS
    from its publisher), and the bag's records (what ``replay`` reads) hold the node's
    record as published. Cost: a 200-cycle file, about 2 s."""
    from gyro_nodes.nodes.error_estimator import ErrorEstimatorNode
    from gyro_nodes.nodes.motion_sensor import MotionSensorNode
    from gyro_nodes.offline.params import bag_records
    from msgs_util import BagReader

    log = _log(tmp_path / 'seapath.log', n=200)
    ns = f'/{unique_topic}'
    bag = tmp_path / 'bag'
    est = ErrorEstimatorNode(
        context=ros_context,
        namespace=ns,
        parameter_overrides=[
            param('inputs', ['gyrostabilizer/output']),
            param('bag_path', str(bag)),
            param('bag_extra_topics', ['motion_sensor/params']),
            param('publish_hz', 0.01),  # nothing else written: its own record, then this
        ],
    )
    assert est._bag.count == 1  # the estimator's own record
    node = MotionSensorNode(
        context=ros_context,
        namespace=ns,
        parameter_overrides=[
            param('source', f'file://{log}'),
            param('speed', 0.0),
            param('stamp', 'device'),
        ],
    )
    for n in (est, node):
        events_executor.add_node(n)
    assert spin_until(events_executor, lambda: est._extras[0].sub is not None, 10.0)
    assert spin_until(events_executor, lambda: est._bag.count == 2, 10.0)
    est.destroy_node()  # finishes the bag
    events_executor.remove_node(est)
    with BagReader(bag) as r:
        records = bag_records(r, {t.name: t.type for t in r.topics()})
    ((log_ns, rec),) = records[f'{ns}/motion_sensor']
    assert rec.kind == 'motion_sensor' and rec.params['stamp'] == 'device'
    assert json.dumps(rec.record, sort_keys=True, allow_nan=False) == node.record


def test_rate_not_provided_is_an_angle_only_record(tmp_path, capsys):
    """A Seapath without ``PSXN,24``: ``angular_velocity_covariance[0] = -1`` in every
    message; read back as no rate (not 0), identified from the angle alone, and the bag
    replays and reports as a ``roll-bag --from-csv`` of the angle does."""
    roll = _random_roll_deg(1500, 0.2)
    log = _log(tmp_path / 'seapath.log', n=1500, rates=False, gyro=False, roll_deg=roll)
    bag = tmp_path / 'bag'
    assert main(['import', str(log), '--out', str(bag)]) == 0
    capsys.readouterr()
    t, angle, rate = records.read_bag(bag)
    assert rate is None and t.size == 1500
    assert records.read_record(log)[2] is None
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out'), '--json']) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {n.split('/')[0] for n in doc['summaries']} == {
        'gyrotachometer',
        'gyrostabilizer',
        'gyropendulum',
        'gyrocompass',
    }
    assert all(r['theory_source'] == 'identified' for r in doc['summaries'].values())
    # the instruments derive the rate (pipeline/instrument.py): every sample but the three
    # that start it reaches the statistics
    for name, counts in doc['instruments'].items():
        assert (counts['priming'], counts['rate_derived']) == (3, 1497), name
        assert counts['processed'] == 1497 and counts['nonfinite'] == 0, name
    assert all(r['samples'] == 1497 for r in doc['summaries'].values())
    # the bag's motion sensor record: how the stamps were made, in the replay and its bag
    assert doc['sensors']['/motion_sensor']['stamps'] == 'receive time minus latency_s 0 s'
    assert doc['sensors']['/motion_sensor']['params']['stamp'] == 'receive'
    assert _bag_record(tmp_path / 'out')[0] == _bag_record(bag)[0]
    assert main(['report', str(bag), '--out', str(tmp_path / 'rep'), '--json']) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep['kind'] == 'roll'
    assert rep['sensors'] == {
        '/motion_sensor': {
            k: doc['sensors']['/motion_sensor'][k] for k in ('stamps', 'params', 'sources')
        }
    }
    assert any(
        n.startswith('motion sensor /motion_sensor: stamps receive time minus')
        for n in rep['notes']
    )
    # the record's verdict: every channel, predicted (with its interval) beside the replay
    rows = {r['name']: r for r in rep['verdict'] if r['level'] == 'replay'}
    assert set(rows) == set(doc['summaries'])
    for name, r in rows.items():
        assert r['predicted'] == pytest.approx(
            doc['summaries'][name]['predicted_std'], rel=1e-9
        ), name
        assert r['predicted_low'] < r['predicted'] < r['predicted_high'], name
        assert r['std'] is not None and r['samples'] > 0, name


def _identify_json(capsys, *args):
    assert main(['identify', *map(str, args), '--json']) == 0
    return json.loads(capsys.readouterr().out)


def _shared():
    if not (S330.is_file() and GYR1.is_file()):
        pytest.skip(f'{NBP} is absent')


@pytest.mark.numerics
def test_shared_logs_identify_the_same_from_the_file_and_the_bag(tmp_path, capsys):
    _shared()
    bag = tmp_path / 'bag'
    assert main(['import', str(S330), str(GYR1), '--out', str(bag)]) == 0
    out = capsys.readouterr().out
    assert '625 /roll/imu, 5000 /heading/gyrocompass, 625 /heading/reference' in out
    a = _identify_json(capsys, S330)
    b = _identify_json(capsys, bag)
    assert a['K'] == b['K'] == 2
    for x, y in zip(a['components'], b['components'], strict=True):
        assert x['period_s'] == pytest.approx(y['period_s'], rel=1e-9)
        assert x['variance'] == pytest.approx(y['variance'], rel=1e-9)
    for model, chans in a['predicted'].items():
        for ch, p in chans.items():
            assert b['predicted'][model][ch]['std'] == pytest.approx(p['std'], rel=1e-9)
    # the Seapath sent no PSXN,24: the replay's instruments derive the rate from the
    # angles and every sample but the first three of the 625 is in the statistics
    assert main(['replay', str(bag), '--out', str(tmp_path / 'rep'), '--json']) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep['roll_messages'] == 625 and rep['roll_s'] > 600
    assert all(r['samples'] == 622 for r in rep['summaries'].values())
    # the bag has the gyrocompass and the INS heading: identify adds its measured error
    assert 'gyrocompass' not in a
    assert b['gyrocompass']['latency_s'] == pytest.approx(1.17, abs=0.01)
    # the roll's dominant period (a 12.5-13.5 s interval) and std (0.58 deg)
    periods = sorted(c['period_s'] for c in a['components'])
    assert 12.0 < periods[-1] < 14.0
    assert math.degrees(math.sqrt(a['variance'])) == pytest.approx(0.58, abs=0.1)


def test_bag_player_plays_the_imported_bag(
    tmp_path, ros_context, events_executor, spin_until, unique_topic
):
    """bag_player takes an imported bag as any other: every message of the three topics,
    as recorded, and the motion sensor's record. Cost: 600 messages at 100x (0.4 s)."""
    from rclpy.node import Node
    from sensor_msgs.msg import Imu
    from std_msgs.msg import String

    from gyro_nodes.nodes._common import QOS_DATA
    from gyro_nodes.nodes.bag_player import BagPlayerNode

    log = _log(tmp_path / 'seapath.log', n=200)
    bag = tmp_path / 'bag'
    nmea_log.import_logs([log], bag)
    want = _bag_messages(bag)
    topics = ('/roll/imu', '/heading/gyrocompass', '/heading/reference', '/motion_sensor/params')
    player = BagPlayerNode(
        context=ros_context,
        autostart=False,
        parameter_overrides=[
            param('bag_path', str(bag)),
            param('rate', 100.0),
            param('remap', [f'{t}:=/{unique_topic}{t}' for t in topics]),
        ],
    )
    tap = Node('tap', context=ros_context)
    got = {t.strip('/'): [] for t in topics}
    for t in topics:
        tap.create_subscription(
            String if t.endswith('/params') else Imu,
            f'/{unique_topic}{t}',
            got[t.strip('/')].append,
            QOS_DATA,
            raw=True,
        )
    for n in (player, tap):
        events_executor.add_node(n)
    assert spin_until(
        events_executor, lambda: player.count_subscribers(f'/{unique_topic}/roll/imu') >= 1, 10
    )
    player.start()
    assert spin_until(
        events_executor,
        lambda: player.finished and all(len(got[t]) == len(want[t]) for t in want),
        30.0,
    ), {t: len(v) for t, v in got.items()}
    for t in want:
        assert [bytes(m) for m in got[t]] == want[t], t
