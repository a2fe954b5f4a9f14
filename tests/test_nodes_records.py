"""The instruments' ``axis``, ``<node>/params`` records and ``<node>/input`` health status.

Without ROS: the record's JSON, the override of a recorded value, the change rule that makes
a live run and its replay agree, the health levels. With ROS: an instrument on the y axis of
a general orientation, its records at start-up and after a change, its input status.
"""

import math

import numpy as np
import pytest

from gyro_nodes.core.errors import ParameterError
from gyro_nodes.core.instruments import make_instrument
from gyro_nodes.core.roll import RollGenerator, RollProcess
from gyro_nodes.core.simulate import SampledSimulation
from gyro_nodes.pipeline.health import InputHealth
from gyro_nodes.pipeline.param_records import (
    GROUPS,
    ChangeQueue,
    describe_stamps,
    motion_sensor_params,
    motion_sensor_record_json,
    override_values,
    params_record_json,
    parse_params_record,
)
from ros_helpers import param

TIMEOUT = 20.0


# -- without ROS ----------------------------------------------------------------------------
def test_params_record_round_trip_writes_nan_as_null():
    text = params_record_json('/ship/gyrocompass', 'instrument',
                              {'k': math.nan, 'Tk': 900.0, 'axis': 'y'}, seq=3,
                              after_ns=1_000, changed=['Tk', 'k'], model='gyrocompass')
    assert '"k": null' in text and 'NaN' not in text
    rec = parse_params_record(text)
    assert rec.node == '/ship/gyrocompass' and rec.model == 'gyrocompass' and rec.seq == 3
    assert math.isnan(rec.params['k']) and rec.params['Tk'] == 900.0
    assert rec.after_ns == 1_000 and rec.changed == ('Tk', 'k')
    est = parse_params_record(params_record_json('/e', 'error_estimator', {'settle_s': 5.0},
                                                 seq=1, after_ns={'a': 5, 'b': None}))
    assert est.after_ns == {'a': 5, 'b': None}
    with pytest.raises(ValueError, match='kind'):
        parse_params_record('{"node": "/x", "params": {}}')
    with pytest.raises(ValueError, match='kind'):
        params_record_json('/x', 'sextant', {}, seq=0, after_ns=None)
    with pytest.raises(ValueError, match='kind instrument or error_estimator or motion_sensor'):
        parse_params_record('{"node": "/x", "kind": "sextant", "params": {}}')


def test_the_motion_sensor_record_says_how_its_stamps_were_made():
    """The ``motion_sensor`` kind: its settings from the node's parameters (talkers as a
    comma-separated string) or from ``import``'s (a sequence) are one dict, and the stamp
    mode reads back in words. The node and the bag: tests/test_nmea_import.py."""
    settings = dict(latency_s=0.25, allow_missing_checksum=True, frame_id='imu',
                    cycle_s=0.5, device_max_age_s=2.0)
    text = motion_sensor_record_json('/ship/motion_sensor', ['udp://127.0.0.1:10110'],
                                     stamp='receive', gyrocompass_talkers='HE, HC', **settings)
    rec = parse_params_record(text)
    assert rec.kind == 'motion_sensor' and rec.node == '/ship/motion_sensor'
    assert rec.seq == 0 and rec.after_ns is None and rec.changed == ()
    assert rec.params == {'source_kind': 'udp', 'stamp': 'receive', 'latency_s': 0.25,
                          'allow_missing_checksum': True, 'gyrocompass_talkers': ['HE', 'HC'],
                          'frame_id': 'imu', 'cycle_s': 0.5, 'device_max_age_s': 2.0}
    assert rec.record['sources'] == ['udp://127.0.0.1:10110']
    assert describe_stamps(rec.params) == 'receive time minus latency_s 0.25 s'
    device = motion_sensor_params(['file://a.log', 'file://b.log'], stamp='device',
                                  gyrocompass_talkers=('HE',), **settings)
    assert device['source_kind'] == 'file' and device['gyrocompass_talkers'] == ['HE']
    assert describe_stamps(device) == "the device's UTC (ZDA/GGA of the cycle)"


def test_a_file_value_of_a_group_makes_the_recorded_alternatives_not_given():
    recorded = {'H': 10.2, 'J0': 0.035, 'c': 494.0, 'b': 5.1, 'T': math.nan, 'xi': math.nan,
                'k': math.nan}
    got = override_values(recorded, {'T': 0.05, 'xi': 0.5, 'k': 0.01},
                          GROUPS['gyrotachometer'])
    assert all(math.isnan(got[n]) for n in ('H', 'J0', 'c', 'b'))
    assert (got['T'], got['xi'], got['k']) == (0.05, 0.5, 0.01)
    assert override_values(recorded, {'b': 6.0}, GROUPS['gyrotachometer'])['H'] == 10.2


def test_change_queue_applies_a_change_at_its_sample():
    log = []
    q = ChangeQueue()
    assert q.add(None, lambda: log.append('now'))           # no stamp: at once
    q.add(30, lambda: log.append('after 30'))
    q.add(10, lambda: log.append('after 10'))
    for t in (5, 10, 20, 30):
        q.before(t)
        log.append(t)
        q.after(t)
    assert log == ['now', 5, 10, 'after 10', 20, 30, 'after 30']
    q.add(45, lambda: log.append('after 45'))
    q.before(50)                  # the sample at 45 was lost: before the next one
    assert log[-1] == 'after 45' and not q


def test_input_health_levels():
    h = InputHealth('ship/gyrocompass/input', '/ship/gyrocompass', stale_s=2.0)
    counts = dict.fromkeys(('received', 'processed', 'nonfinite'), 0)
    name, level, message, hw, values = h.status(counts, 0.0)
    assert (name, level, hw) == ('ship/gyrocompass/input', 3, '/ship/gyrocompass')
    assert message == 'no sample yet'
    h.sample(1.0)
    counts.update(received=10, processed=10)
    assert h.status(counts, 1.5)[1] == 0
    h.sample(2.0)
    counts.update(received=30, nonfinite=20)
    h.rejected('nonfinite', 123)
    _, level, message, _, values = h.status(counts, 2.5)
    assert level == 1 and 'nonfinite +20' in message
    assert values['rejected'] == 20 and values['last_reason'] == 'nonfinite'
    assert values['last_reason_stamp_ns'] == 123
    assert h.status(counts, 3.0)[1] == 0           # no longer rising
    _, level, message, _, values = h.status(counts, 4.5)
    assert level == 3 and 'no sample for 2.5 s' in message
    counts['unsupported'] = 4
    h.sample(5.0)
    assert h.status(counts, 5.0)[1] == 2
    with pytest.raises(ValueError, match='stale_s'):
        InputHealth('x', 'x', 0.0)


# -- an instrument node ---------------------------------------------------------------------
def _quaternion(yaw, pitch, roll):
    """(x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.column_stack([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def _rig(ros_context, ros_executor, spin_until, ns, model, params):
    from rclpy.node import Node
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import String

    from gyro_nodes.nodes._common import QOS_DATA, QOS_LATCHED
    from gyro_nodes.nodes.instrument import InstrumentNode

    node = InstrumentNode(model, context=ros_context, namespace=ns,
                          parameter_overrides=[param(k, v) for k, v in params.items()])
    tap = Node('tap', namespace=ns, context=ros_context)
    for n in (node, tap):
        ros_executor.add_node(n)
    out, records = [], []
    tap.create_subscription(JointState, f'{model}/output', out.append, QOS_DATA)
    tap.create_subscription(String, f'{model}/params', records.append, QOS_LATCHED)
    pub = tap.create_publisher(Imu, 'roll/imu', QOS_DATA)
    assert spin_until(ros_executor, lambda: pub.get_subscription_count() > 0 and records
                      and node._out.get_subscription_count() > 0, TIMEOUT)
    return node, tap, pub, out, records


@pytest.mark.numerics
def test_instrument_on_the_y_axis_of_a_general_orientation(
    ros_context, ros_executor, spin_until, unique_topic
):
    """A sensor mounted with its y axis along the roll axis: the roll is the pitch of the
    quaternion (with a heading in it), the rate angular_velocity.y."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu
    from std_msgs.msg import String

    from gyro_nodes.nodes._common import QOS_LATCHED, roll_info_json
    from msgs_util import encode_imu_batch, euler_angle

    roll = RollProcess.from_params(form='angle')
    dt, n = 0.05, 200
    node, tap, pub, out, _ = _rig(ros_context, ros_executor, spin_until, unique_topic,
                                  'gyrostabilizer', {'axis': 'y'})
    tap.create_publisher(String, 'roll/params', QOS_LATCHED).publish(
        String(data=roll_info_json(roll, 1 / dt, 1, 0, 0, 'imu', False, '/test')))
    assert spin_until(ros_executor, lambda: node.roll_info is not None, TIMEOUT)
    _, x = RollGenerator(roll, dt, np.random.default_rng(3)).next(n)
    s = np.arange(n) * dt
    q = _quaternion(1.0 + 0.01 * s, x[:, 0], 0.05 * np.sin(0.3 * s))
    w = np.column_stack([0.015 * np.cos(0.3 * s), x[:, 1], np.full(n, 0.01)])
    t = 1_000_000_000 + np.arange(n, dtype=np.int64) * 50_000_000
    rows = encode_imu_batch(t, 'imu', orientation=q, angular_velocity=w)
    for row in rows:
        pub.publish(deserialize_message(bytes(row), Imu))
    assert spin_until(ros_executor, lambda: len(out) == n, TIMEOUT), len(out)
    sim = SampledSimulation(make_instrument('gyrostabilizer'), dt, base='angle', roll=roll)
    expected = sim.process(euler_angle(q, 'y'), w[:, 1])
    np.testing.assert_allclose(np.array([m.position for m in out]), expected, rtol=0,
                               atol=1e-12)
    # a bad axis is refused with the reason, the old one kept
    res = node.set_parameters([param('axis', 'w')])[0]
    assert not res.successful and 'axis' in res.reason and node.axis == 'y'


def test_instrument_refuses_a_bad_axis_at_start_up(ros_context):
    from gyro_nodes.nodes.instrument import InstrumentNode

    with pytest.raises(ParameterError, match='axis'):
        InstrumentNode('gyropendulum', context=ros_context,
                       parameter_overrides=[param('axis', 'roll')])


def test_instrument_records_its_parameters_and_reports_its_input(
    ros_context, ros_executor, spin_until, unique_topic
):
    from msgs_util.convert import roll_to_imu

    node, tap, pub, out, records = _rig(ros_context, ros_executor, spin_until, unique_topic,
                                        'gyropendulum', {'a_H': 0.006})
    first = parse_params_record(records[0].data)
    assert first.seq == 0 and first.after_ns is None and first.params['a_H'] == 0.006
    assert first.node == f'/{unique_topic}/gyropendulum' and first.model == 'gyropendulum'
    assert first.record['roll_params_topic'] == f'/{unique_topic}/roll/params'
    t = [1_000_000_000 + k * 50_000_000 for k in range(10)]
    for k, tk in enumerate(t):
        pub.publish(roll_to_imu(tk, 0.01 * k, 0.001, 'b'))
    pub.publish(roll_to_imu(t[-1], 0.0, 0.0, 'b'))              # duplicate
    pub.publish(roll_to_imu(t[-1] + 1, math.nan, 0.0, 'b'))     # nonfinite
    assert spin_until(ros_executor, lambda: node.counts['received'] == 12, TIMEOUT)
    assert node.set_parameters([param('a_H', 0.008)])[0].successful
    assert spin_until(ros_executor, lambda: len(records) == 2, TIMEOUT)
    rec = parse_params_record(records[1].data)
    assert rec.seq == 1 and rec.changed == ('a_H',) and rec.params['a_H'] == 0.008
    assert rec.after_ns == t[-1] + 1                 # the last sample received before it
    name, level, message, hw, values = node.publish_health()
    assert name == f'{unique_topic}/gyropendulum/input' and hw == f'/{unique_topic}/gyropendulum'
    assert level == 1 and values['duplicate'] == 1 and values['nonfinite'] == 1
    assert values['last_reason'] == 'nonfinite' and values['rejected'] == 2
    assert values['processed'] == 10 and values['axis'] == 'x'
    assert node.publish_health()[1] == 0
    # a parameter that is not the node's does not restart the instrument or make a record
    assert node.set_parameters([param('use_sim_time', False)])[0].successful
    for _ in range(3):
        ros_executor.spin_once(timeout_sec=0.05)
    assert len(records) == 2


def test_estimator_applies_an_instrument_change_at_its_sample_and_records_where(
    ros_context, ros_executor, spin_until, unique_topic, tmp_path
):
    """An early record waits for its sample; a late one applies at once; the bag logs each
    at the stamp it took effect after (what the replay applies it at)."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from gyro_nodes.core.instruments import MODELS
    from gyro_nodes.nodes._common import QOS_DATA, QOS_LATCHED, roll_info_json
    from gyro_nodes.nodes.error_estimator import ErrorEstimatorNode
    from msgs_util import BagReader, arrays_to_joint_state

    ns = f'/{unique_topic}'
    est = ErrorEstimatorNode(context=ros_context, namespace=ns, parameter_overrides=[
        param('inputs', ['gyrostabilizer/output']), param('bag_path', str(tmp_path / 'b'))])
    tap = Node('tap', namespace=ns, context=ros_context)
    for n in (est, tap):
        ros_executor.add_node(n)
    records = tap.create_publisher(String, 'gyrostabilizer/params', QOS_LATCHED)
    outputs = tap.create_publisher(JointState, 'gyrostabilizer/output', QOS_DATA)
    roll = RollProcess.from_params(form='angle')
    tap.create_publisher(String, 'roll/params', QOS_LATCHED).publish(
        String(data=roll_info_json(roll, 20.0, 1, 0, 0, 'b', False, '/test')))
    values = {k: (math.nan if p.default is None else float(p.default))
              for k, p in MODELS['gyrostabilizer'].PARAMS.items()}
    node = f'{ns}/gyrostabilizer'

    def record(seq, after, **change):
        text = params_record_json(node, 'instrument', {**values, **change}, seq=seq,
                                  after_ns=after, model='gyrostabilizer',
                                  roll_params_topic=f'{ns}/roll/params')
        records.publish(String(data=text))

    inp = est.inputs['gyrostabilizer/output']
    t = [10_000_000_000 + k * 50_000_000 for k in range(40)]

    def send(ks):
        for k in ks:
            outputs.publish(arrays_to_joint_state(t[k], ['alpha', 'beta'], [1e-3 * k, 0.1]))
        assert spin_until(ros_executor, lambda: inp.last_ns == t[ks[-1]], TIMEOUT)

    record(0, None)
    assert spin_until(ros_executor, lambda: inp.theory and outputs.get_subscription_count(),
                      TIMEOUT)
    send(range(10))
    record(1, t[4], A=60.0)                  # late: the estimator is at t[9] already
    assert spin_until(ros_executor, lambda: inp.values['A'] == 60.0, TIMEOUT)
    send(range(10, 15))
    assert inp.pipe.stats['alpha'].summary()['samples'] == 5
    record(2, t[20], A=70.0)                 # early: waits for the output after t[20]
    assert spin_until(ros_executor, lambda: len(inp.changes) == 1, TIMEOUT)
    send(range(15, 20))
    assert inp.values['A'] == 60.0
    send(range(20, 25))
    assert inp.values['A'] == 70.0 and inp.pipe.stats['alpha'].summary()['samples'] == 4
    est.destroy_node()
    ros_executor.remove_node(est)
    with BagReader(tmp_path / 'b') as r:
        logged = [(m.log_time_ns, parse_params_record(m.data.data).seq)
                  for m in r.messages([f'{node}/params'])]
    assert logged == [(t[0] - 1, 0), (t[9], 1), (t[20], 2)]
