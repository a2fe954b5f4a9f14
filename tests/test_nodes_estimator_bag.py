"""The error estimator's bag (``bag_path``): what it records, and how it survives its end.

In process: every consumed topic, its statistics and diagnostics, read back with msgs_util
and rosbags. As processes: SIGTERM and SIGINT mid-run leave a complete bag; SIGKILL leaves
a broken one that ``gyro-errors bag recover`` rebuilds, losing at most the chunk in progress
(measured against what a listener saw before the kill).
"""

import math
import signal
import time

import pytest

from ros_helpers import param, start_process, stop_processes

TIMEOUT = 30.0
T0 = 1_700_000_000_000_000_000
NS = 1_000_000_000


def _stamp(msg):
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def test_estimator_records_what_it_consumes_and_publishes(
    ros_context, ros_executor, spin_until, unique_topic, tmp_path
):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rosbags.rosbag2 import Reader as RosbagsReader
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import String

    from gyro_nodes.core import RollProcess
    from gyro_nodes.nodes._common import QOS_DATA, QOS_LATCHED, roll_info_json
    from gyro_nodes.nodes.error_estimator import STAT_FIELDS, ErrorEstimatorNode
    from gyro_nodes.nodes.instrument import InstrumentNode
    from msgs_util import BagReader, arrays_to_joint_state, roll_to_imu

    ns = f'/{unique_topic}'
    bag_path = tmp_path / 'bag'
    inst = InstrumentNode('gyrostabilizer', context=ros_context, namespace=ns)
    est = ErrorEstimatorNode(
        context=ros_context,
        namespace=ns,
        parameter_overrides=[
            param('inputs', ['gyrostabilizer/output', 'other/output']),
            param('bag_path', str(bag_path)),
            param('bag_chunk_s', 0.5),
            param('bag_extra_topics', ['roll/imu', '/nothing/here:std_msgs/msg/String']),
            param('publish_hz', 50.0),
        ],
    )
    tap = Node('tap', namespace=ns, context=ros_context)
    for node in (inst, est, tap):
        ros_executor.add_node(node)
    roll = RollProcess.from_params(form='angle')
    text = roll_info_json(roll, 20.0, 1, 0, T0, 'b', False, '/test')
    tap.create_publisher(String, 'roll/params', QOS_LATCHED).publish(String(data=text))
    imu_pub = tap.create_publisher(Imu, 'roll/imu', QOS_DATA)
    other_pub = tap.create_publisher(JointState, 'other/output', QOS_DATA)
    diags, outs = [], []
    tap.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    tap.create_subscription(JointState, 'gyrostabilizer/output', outs.append, QOS_DATA)
    inp = est.inputs['gyrostabilizer/output']
    assert spin_until(ros_executor, lambda: inp.theory and est.recording_ready is False, TIMEOUT)
    assert spin_until(ros_executor, lambda: est._extras[0].sub is not None, TIMEOUT), (
        'roll/imu subscribed from its publisher'
    )
    assert est._extras[1].sub is None  # no publisher: waits
    n = 200
    for k in range(n):
        t = T0 + k * 50_000_000
        imu_pub.publish(roll_to_imu(t, 0.1 * math.sin(0.04 * k), 0.004 * math.cos(0.04 * k), 'b'))
        if k % 10 == 0:
            other_pub.publish(arrays_to_joint_state(t, ['x'], [float(k)]))
    other_pub.publish(arrays_to_joint_state(T0, ['x', 'y'], [1.0, 2.0]))  # malformed: names
    assert spin_until(
        ros_executor,
        lambda: inst.counts['processed'] == n and inp.counts['received'] == n,
        TIMEOUT,
    )
    assert spin_until(ros_executor, lambda: len(outs) == n and len(diags) >= 3, TIMEOUT)
    published = est.publish_now()
    assert spin_until(ros_executor, lambda: diags and _stamp(diags[-1]) > 0, TIMEOUT)
    count = est.bag.message_count
    est.destroy_node()  # finishes the bag
    ros_executor.remove_node(est)
    assert est.bag.closed

    with BagReader(bag_path) as r:
        topics = {t.name: (t.type, t.count) for t in r.topics()}
        raw = {}
        last = {}
        for m in r.messages(raw=True):
            assert m.log_time_ns >= last.get(m.topic, 0), m.topic  # monotonic per channel
            last[m.topic] = m.log_time_ns
            raw.setdefault(m.topic, []).append(m)
        assert r.verify() == count == sum(c for _, c in topics.values())
    assert topics[f'{ns}/gyrostabilizer/output'] == ('sensor_msgs/msg/JointState', n)
    assert topics[f'{ns}/other/output'] == ('sensor_msgs/msg/JointState', n // 10 + 1)
    assert topics[f'{ns}/roll/imu'] == ('sensor_msgs/msg/Imu', n)
    assert topics[f'{ns}/roll/params'] == ('std_msgs/msg/String', 1)
    assert '/nothing/here' not in topics
    for ch in ('alpha', 'beta', 'x'):
        assert topics[f'{ns}/estimator/{"other" if ch == "x" else "gyrostabilizer"}/{ch}'][0] == (
            'std_msgs/msg/Float64MultiArray'
        )
    # log times: the stamps of stamped messages, t0 for the roll's record
    outputs = raw[f'{ns}/gyrostabilizer/output']
    assert [m.log_time_ns for m in outputs] == [_stamp(o) for o in outs]
    assert [m.log_time_ns for m in raw[f'{ns}/roll/imu']] == [
        T0 + k * 50_000_000 for k in range(n)
    ]
    assert raw[f'{ns}/roll/params'][0].log_time_ns == T0
    # the recorded diagnostics are the published ones, byte for byte
    assert raw['/diagnostics'][-1].data == published
    store = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(bag_path) as r:
        conns = [c for c in r.connections if c.topic == f'{ns}/estimator/gyrostabilizer/alpha']
        stats = [store.deserialize_cdr(d, c.msgtype) for c, _, d in r.messages(connections=conns)]
    summary = est.summaries()['gyrostabilizer/alpha']
    assert list(stats[-1].data)[: STAT_FIELDS.index('std') + 1] == [
        float(summary[k]) for k in STAT_FIELDS[: STAT_FIELDS.index('std') + 1]
    ]
    assert stats[-1].layout.dim[0].label == ','.join(STAT_FIELDS)
    assert summary['rejected_malformed'] == 0
    assert est.summaries()['other/x']['rejected_malformed'] == 1


def test_estimator_refuses_a_bag_path_in_use(ros_context, tmp_path):
    from gyro_nodes.core.errors import ParameterError
    from gyro_nodes.nodes.error_estimator import ErrorEstimatorNode

    (tmp_path / 'used').mkdir()
    (tmp_path / 'used' / 'x').write_text('')
    with pytest.raises(ParameterError, match='bag_path.*not an empty directory'):
        ErrorEstimatorNode(
            context=ros_context, parameter_overrides=[param('bag_path', str(tmp_path / 'used'))]
        )
    with pytest.raises(ParameterError, match='bag_extra_topics'):
        ErrorEstimatorNode(
            context=ros_context, parameter_overrides=[param('bag_extra_topics', ['bad topic'])]
        )


# ------------------------------------------------------------------------------------------
# processes
# ------------------------------------------------------------------------------------------
CHUNK_S = 0.5
RATE_HZ = 50.0


def _rig(ros_context, ros_executor, spin_until, unique_topic, tmp_path):
    """A roll generator (real time), a gyrostabilizer and a recording estimator, as
    processes; a listener on the instrument's output. Returns (procs, estimator, outputs)."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from gyro_nodes.nodes._common import QOS_DATA

    ns = f'/{unique_topic}'
    ros = ['--ros-args', '-r', f'__ns:={ns}']
    procs = [
        start_process(
            tmp_path, 'gyrostabilizer', 'gyro_nodes.nodes.instrument', 'gyrostabilizer', *ros
        )
    ]
    est = start_process(
        tmp_path,
        'error_estimator',
        'gyro_nodes.nodes.error_estimator',
        *ros,
        '-p',
        'inputs:=[gyrostabilizer/output]',
        '-p',
        f'bag_path:={tmp_path / "bag"}',
        '-p',
        f'bag_chunk_s:={CHUNK_S}',
        '-p',
        'bag_extra_topics:=[roll/imu]',
        '-p',
        'publish_hz:=5.0',
    )
    procs.append(est)
    procs.append(
        start_process(
            tmp_path,
            'roll_generator',
            'gyro_nodes.nodes.roll_generator',
            *ros,
            '-p',
            f'rate_hz:={RATE_HZ}',
            '-p',
            'seed:=5',
            '-p',
            'wait_subscribers:=2',
        )
    )
    listener = Node('listener', context=ros_context)
    ros_executor.add_node(listener)
    outs = []
    listener.create_subscription(
        JointState, f'{ns}/gyrostabilizer/output', lambda m: outs.append(_stamp(m)), QOS_DATA
    )
    return procs, est, outs


def _logged(bag, topic):
    """Messages of ``topic`` in the bag so far, from its metadata.yaml (rewritten with the
    counts as chunks close)."""
    from msgs_util import read_metadata_yaml

    try:
        meta = read_metadata_yaml(bag)
    except Exception:  # noqa: BLE001 - not written yet
        return 0
    for t in (meta or {}).get('topics_with_message_count', []):
        if t['topic_metadata']['name'] == topic:
            return t['message_count']
    return 0


def _wait_for(ros_executor, spin_until, procs, outs, n, bag, topic):
    """Spin until the listener saw ``n`` outputs and the estimator has logged ``n / 2``."""

    def done():
        if any(p.poll() is not None for p in procs):
            return True
        return len(outs) >= n and _logged(bag, topic) >= n // 2

    ok = spin_until(ros_executor, done, 60.0)
    dead = [p.args[2:4] for p in procs if p.poll() is not None]
    assert not dead, f'exited early: {dead}: ' + ''.join(p.log_path.read_text() for p in procs)
    assert ok, f'{len(outs)} outputs seen, {_logged(bag, topic)} logged'


def _assert_gap_free(stamps, seen):
    """The recorded outputs are consecutive samples, and hold every one the listener saw in
    their span (the listener, discovered later, may have missed the first ones)."""
    step = int(round(NS / RATE_HZ))
    assert stamps and all(b - a == step for a, b in zip(stamps, stamps[1:])), 'a gap'
    assert {t for t in seen if stamps[0] <= t <= stamps[-1]} <= set(stamps)


def _signal_mid_run(ros_context, ros_executor, spin_until, unique_topic, tmp_path, run_s, sig):
    """Run the rig until ``run_s`` of outputs are in the bag, send ``sig`` to the estimator
    and wait for it to end; stop the other processes. Returns the estimator's process, the
    outputs the listener saw by then (what the estimator could have received) and the
    time of the signal."""
    procs, est, outs = _rig(ros_context, ros_executor, spin_until, unique_topic, tmp_path)
    try:
        topic = f'/{unique_topic}/gyrostabilizer/output'
        _wait_for(
            ros_executor, spin_until, procs, outs, int(run_s * RATE_HZ), tmp_path / 'bag', topic
        )
        est.send_signal(sig)
        sent_at = time.monotonic()
        est.wait(20)
        seen = list(outs)
    finally:
        stop_processes(procs)
    return est, seen, sent_at


@pytest.mark.slow
@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_signal_mid_run_leaves_a_complete_bag(
    ros_context, ros_executor, spin_until, unique_topic, tmp_path, sig
):
    from msgs_util import BagReader, read_metadata_yaml

    est, seen, _ = _signal_mid_run(
        ros_context, ros_executor, spin_until, unique_topic, tmp_path, 2.0, sig
    )
    assert est.returncode == 0, est.log_path.read_text()
    bag = tmp_path / 'bag'
    with BagReader(bag) as r:  # complete: footer, summary, indexes; every chunk checks
        counts = {t.name: t.count for t in r.topics()}
        assert r.verify() == sum(counts.values())
        stamps = [m.log_time_ns for m in r.read_raw([f'/{unique_topic}/gyrostabilizer/output'])]
    meta = read_metadata_yaml(bag)
    assert meta['message_count'] == sum(counts.values())
    assert counts[f'/{unique_topic}/roll/imu'] > 0 and counts['/diagnostics'] > 0
    _assert_gap_free(stamps, seen)
    assert len(stamps) >= RATE_HZ
    assert stamps[-1] >= seen[-1] - 0.25 * NS  # what came before the signal is in the bag


@pytest.mark.slow
def test_sigkill_then_recover_loses_at_most_the_chunk_in_progress(
    ros_context, ros_executor, spin_until, unique_topic, tmp_path, capsys
):
    from gyro_nodes.cli import main as cli_main
    from msgs_util import BagCorruptError, BagReader

    est, seen, killed_at = _signal_mid_run(
        ros_context, ros_executor, spin_until, unique_topic, tmp_path, 4.0, signal.SIGKILL
    )
    assert est.returncode == -signal.SIGKILL
    bag = tmp_path / 'bag'
    with pytest.raises(BagCorruptError, match='gyro-errors bag recover'):
        BagReader(bag)
    assert cli_main(['bag', 'recover', str(bag), '--out', str(tmp_path / 'fixed')]) == 0
    capsys.readouterr()
    with BagReader(tmp_path / 'fixed') as r:
        stamps = [m.log_time_ns for m in r.read_raw([f'/{unique_topic}/gyrostabilizer/output'])]
    _assert_gap_free(stamps, seen)
    lost_s = (seen[-1] - stamps[-1]) / NS
    # Measured bound: the chunk in progress spans at most CHUNK_S of log time and is flushed
    # every CHUNK_S of wall time; roll time runs at the wall clock here, and the listener
    # may be a little ahead of the estimator (it saw messages the estimator had not yet).
    print(
        f'SIGKILL: {len(seen)} outputs seen, {len(stamps)} recovered, {lost_s:.3f} s of roll '
        f'lost (bound {CHUNK_S} s chunk + 0.25 s in flight); killed {killed_at:.1f}'
    )
    assert lost_s <= CHUNK_S + 0.25
