"""The motion_sensor node: UDP, TCP (reconnect), file sources, stamps, STALE and recovery.

Every socket is on 127.0.0.1 (the network rule). The node's own diagnostics are read from
``/diagnostics`` by a subscriber, as a user would.
"""

import functools
import math
import operator
import socket
import threading
from pathlib import Path

import pytest

from ros_helpers import param

REPO = Path(__file__).resolve().parents[1]
S330 = REPO / '..' / 'shared' / 'data' / 'nbp1406' / 'NBP1406_s330-2014-08-01'
DEG = math.pi / 180.0


def nmea(body):
    cs = functools.reduce(operator.xor, map(ord, body), 0)
    return f'${body}*{cs:02X}'


def _free_port(kind=socket.SOCK_DGRAM):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _cycle(k, roll=1.0, pitch=2.0, heading=90.0):
    return [
        nmea(f'INZDA,1200{k // 60 % 60:02d}.{k % 60:02d},01,08,2014,,'),
        nmea('PSXN,20,1,0,0,0'),
        nmea(f'PSXN,23,{roll:.2f},{pitch:.2f},{heading:.2f},0.10'),
        nmea('PSXN,24,0.50,0.25,-1.00,0.00'),
    ]


class Tap:
    """Subscriptions to the node's topics and /diagnostics (its own status only)."""

    def __init__(self, ros_context, ns, executor, status_name):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from sensor_msgs.msg import Imu

        from gyro_nodes.nodes._common import QOS_DATA

        self.node = Node('tap', context=ros_context, namespace=ns)
        executor.add_node(self.node)
        self.att, self.gyro, self.ref, self.diag = [], [], [], []
        self.node.create_subscription(Imu, 'roll/imu', self.att.append, QOS_DATA)
        self.node.create_subscription(Imu, 'heading/gyrocompass', self.gyro.append, QOS_DATA)
        self.node.create_subscription(Imu, 'heading/reference', self.ref.append, QOS_DATA)

        def on_diag(arr):
            for s in arr.status:
                if s.name == status_name:
                    self.diag.append(
                        (s.level[0], s.message, {kv.key: kv.value for kv in s.values})
                    )

        self.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)


def _node(ros_context, ns, **params):
    from gyro_nodes.nodes.motion_sensor import MotionSensorNode

    return MotionSensorNode(
        context=ros_context,
        namespace=ns,
        parameter_overrides=[param(k, v) for k, v in params.items()],
    )


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_udp_datagrams_of_several_sentences(
    ros_context, events_executor, spin_until, unique_topic
):
    from msgs_util.convert import euler_angle

    port = _free_port()
    ns = f'/{unique_topic}'
    node = _node(ros_context, ns, source=f'udp://127.0.0.1:{port}', publish_hz=20.0)
    events_executor.add_node(node)
    tap = Tap(ros_context, ns, events_executor, node.get_fully_qualified_name().lstrip('/'))
    assert spin_until(events_executor, lambda: node.source.connected, 10.0)
    lines = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for k in range(5):
            datagram = _cycle(k) + [nmea('HEHDT,91.00,T'), nmea('INHDT,90.00,T')]
            if k == 2:
                datagram.append('$PSXN,23,1.00,2.00,90.00,0.10*00')  # bad checksum
            lines += datagram
            # CRLF line ends, the last sentence of the datagram without one
            tx.sendto('\r\n'.join(datagram).encode('ascii'), ('127.0.0.1', port))
        assert spin_until(
            events_executor,
            lambda: len(tap.att) >= 4 and len(tap.gyro) == 5 and len(tap.ref) == 5,
            20.0,
        ), (len(tap.att), len(tap.gyro), node.reader.counts.as_dict())
    c = node.reader.counts
    assert c.lines == len(lines) and c.balanced() and c.rejects['checksum'] == 1
    # the first cycle goes out before the reader knows that PSXN,24 follows: no rates
    first, later = tap.att[0], tap.att[1]
    assert first.angular_velocity_covariance[0] == -1.0
    q = (later.orientation.x, later.orientation.y, later.orientation.z, later.orientation.w)
    assert euler_angle(q, 'x') == pytest.approx(1.0 * DEG, abs=1e-12)  # port up
    assert euler_angle(q, 'y') == pytest.approx(-2.0 * DEG, abs=1e-12)  # bow up
    assert euler_angle(q, 'z') == pytest.approx(0.0, abs=1e-12)  # heading 90: east
    w = later.angular_velocity
    assert (w.x, w.y, w.z) == pytest.approx((0.5 * DEG, -0.25 * DEG, 1.0 * DEG), rel=1e-12)
    assert later.angular_velocity_covariance[0] == 0.0
    g = tap.gyro[0].orientation
    assert euler_angle((g.x, g.y, g.z, g.w), 'z') == pytest.approx(-1.0 * DEG, abs=1e-12)
    # /diagnostics within a period, with the counters by reason
    assert spin_until(
        events_executor, lambda: tap.diag and int(tap.diag[-1][2]['lines']) == len(lines), 5.0
    )
    level, message, values = tap.diag[-1]
    assert values['rejected_checksum'] == '1' and values['stamp'] == 'receive'
    assert int(values['published_attitude']) == len(tap.att)
    # the shared log's reduced horizontal quality (PSXN,20,1,...) leaves the attitude alone
    assert values['quality_attitude_reduced'] == '0'


def test_file_source_at_its_stamps_and_device_time(
    ros_context, events_executor, spin_until, unique_topic, tmp_path
):
    from std_msgs.msg import String

    from gyro_nodes.nodes._common import QOS_LATCHED
    from gyro_nodes.pipeline.param_records import parse_params_record
    from gyro_nodes.sensors.nmea import parse_iso_stamp_ns

    if S330.is_file():
        lines = S330.read_text().splitlines()[:400]  # 50 cycles
    else:  # the same layout, generated
        lines = []
        for k in range(50):
            for j, s in enumerate(_cycle(k)):
                lines.append(f'2014-08-01T12:00:{k:02d}.{2 + j}00000Z {s}')
    path = tmp_path / 'log'
    path.write_text('\n'.join(lines) + '\n')
    expected = [parse_iso_stamp_ns(x.split(' ')[0]) for x in lines if 'PSXN,23' in x]
    for stamp, latency in (('receive', 0.25), ('device', 0.0)):
        ns = f'/{unique_topic}_{stamp}'
        node = _node(
            ros_context, ns, source=f'file://{path}', speed=0.0, stamp=stamp, latency_s=latency
        )
        tap = Tap(ros_context, ns, events_executor, 'x')
        events_executor.add_node(node)
        assert spin_until(
            events_executor, lambda: node.finished and len(tap.att) == len(expected), 30.0
        ), (len(tap.att), node.reader.counts.as_dict())
        c = node.reader.counts
        assert c.lines == len(lines) and c.rejected == 0 and c.balanced()
        got = [_stamp_ns(m) for m in tap.att]
        if stamp == 'receive':  # the logger's stamp minus the latency
            assert got == [t - 250_000_000 for t in expected]
        else:  # the cycle's ZDA, before the logger received the PSXN,23
            assert all(0 < e - g < 1_000_000_000 for e, g in zip(expected, got))
        assert node.status()[4]['stamp'] == stamp
        # the stamp mode is recorded: the latched record, taken by a subscriber that came
        # after the whole file was read
        records = []
        tap.node.create_subscription(String, 'motion_sensor/params', records.append, QOS_LATCHED)
        assert spin_until(events_executor, lambda: records, 10.0)
        rec = parse_params_record(records[0].data)
        assert rec.kind == 'motion_sensor' and rec.node == f'{ns}/motion_sensor'
        assert rec.params['stamp'] == stamp and rec.params['latency_s'] == latency
        assert rec.params['source_kind'] == 'file'
        assert rec.record['sources'] == [f'file://{path}'] and len(records) == 1
        events_executor.remove_node(node)
        node.destroy_node()


def test_a_silent_udp_port_goes_stale_and_recovers(
    ros_context, events_executor, spin_until, unique_topic
):
    port = _free_port()
    ns = f'/{unique_topic}'
    node = _node(ros_context, ns, source=f'udp://127.0.0.1:{port}', publish_hz=10.0, stale_s=0.5)
    events_executor.add_node(node)
    tap = Tap(ros_context, ns, events_executor, node.get_fully_qualified_name().lstrip('/'))
    stale, ok = 3, 0
    # before the first line: STALE
    assert spin_until(events_executor, lambda: tap.diag, 5.0)
    assert tap.diag[-1][0] == stale and 'no line yet' in tap.diag[-1][1]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:

        def send(k):
            tx.sendto('\n'.join(_cycle(k)).encode('ascii'), ('127.0.0.1', port))

        send(0)
        assert spin_until(events_executor, lambda: tap.diag[-1][0] == ok, 5.0), tap.diag[-1]
        # silent: STALE within stale_s and a diagnostics period (0.5 s + 0.1 s)
        assert spin_until(events_executor, lambda: tap.diag[-1][0] == stale, 5.0), tap.diag[-1]
        assert 'silent for' in tap.diag[-1][1]
        send(1)
        assert spin_until(events_executor, lambda: tap.diag[-1][0] == ok, 5.0), tap.diag[-1]
    assert node.reader.counts.lines == 8 and node.reader.counts.accepted == 8


def test_tcp_reconnects_with_backoff(ros_context, events_executor, spin_until, unique_topic):
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(('127.0.0.1', 0))
    server.listen(2)
    port = server.getsockname()[1]
    ns = f'/{unique_topic}'
    node = _node(
        ros_context,
        ns,
        source=f'tcp://127.0.0.1:{port}',
        reconnect_min_s=0.1,
        reconnect_max_s=0.4,
    )
    events_executor.add_node(node)
    tap = Tap(ros_context, ns, events_executor, 'x')
    served = []

    def serve():  # two connections, each sends two cycles and closes
        for k in range(2):
            conn, _ = server.accept()
            with conn:
                for j in range(2):
                    conn.sendall(('\r\n'.join(_cycle(2 * k + j)) + '\r\n').encode('ascii'))
            served.append(k)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        assert spin_until(
            events_executor, lambda: len(served) == 2 and node.reader.counts.lines == 16, 20.0
        ), (served, node.source.status(), node.reader.counts.as_dict())
        assert spin_until(events_executor, lambda: len(tap.att) == 4, 5.0)
        s = node.source.status()
        assert s['connects'] >= 2 and s['disconnects'] >= 1
        assert node.reader.counts.rejected == 0
    finally:
        thread.join(5.0)
        server.close()


def test_a_bad_source_is_refused_with_the_reason(ros_context):
    from gyro_nodes.nodes.motion_sensor import MotionSensorNode

    with pytest.raises(ValueError, match="source 'ftp://x': the scheme"):
        MotionSensorNode(context=ros_context, parameter_overrides=[param('source', 'ftp://x')])
    with pytest.raises(ValueError, match='give udp://HOST:PORT'):
        MotionSensorNode(context=ros_context, parameter_overrides=[param('source', 'udp://x')])
    with pytest.raises(ValueError, match="stamp should be 'receive' or 'device'"):
        MotionSensorNode(context=ros_context, parameter_overrides=[param('stamp', 'gps')])


def test_serial_source_on_a_pty_and_its_unplug(
    ros_context, events_executor, spin_until, unique_topic
):
    """A pseudo terminal stands in for the serial port: lines written to its master side
    are read through pyserial; closing it (the cable pulled) is counted, the node lives on
    and goes STALE."""
    import os
    import tty

    master, slave = os.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    ns = f'/{unique_topic}'
    node = _node(
        ros_context,
        ns,
        source=f'serial://{path}?baud=4800',
        stale_s=0.5,
        publish_hz=10.0,
        reconnect_min_s=0.1,
        reconnect_max_s=0.2,
    )
    events_executor.add_node(node)
    tap = Tap(ros_context, ns, events_executor, node.get_fully_qualified_name().lstrip('/'))
    try:
        assert spin_until(events_executor, lambda: node.source.connected, 10.0)
        os.write(master, ('\r\n'.join(_cycle(0) + _cycle(1)) + '\r\n').encode('ascii'))
        assert spin_until(events_executor, lambda: len(tap.att) == 2, 10.0), (
            node.reader.counts.as_dict()
        )
    finally:
        os.close(master)
        os.close(slave)
    assert spin_until(events_executor, lambda: node.source.errors >= 1, 10.0)
    tap.diag.clear()
    assert spin_until(
        events_executor, lambda: tap.diag and 'silent for' in tap.diag[-1][1], 10.0
    ), tap.diag[-1:]
    level, message, values = tap.diag[-1]
    assert level == 3 and 'last error' in message and int(values['errors']) >= 1
    assert node.reader.counts.lines == 8
