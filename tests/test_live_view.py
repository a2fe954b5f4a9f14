"""The live_view node against Foxglove's own WebSocket client (``@foxglove/ws-protocol``).

The client is ``tests/js/live_client.mjs`` under node: ``FoxgloveClient`` (ws-protocol
0.8.0) over the ``ws`` package, decoding with ``@foxglove/rosmsg2-serialization``; the npm
packages are installed as for the bag readers (tests/foxglove_npm.py). ws-protocol 0.8.0 is
the newest release and names ``foxglove.websocket.v1`` as its subprotocol, which the
foxglove-sdk 0.30.3 server refuses (HTTP 400: measured by
:func:`test_server_subprotocols`); the client is given a ``ws`` socket offering
``foxglove.sdk.v1``, the one the server accepts, and then speaks the published protocol
unchanged.

The graph is small and real: a roll generator (real time, 50 Hz), a gyrotachometer and an
error estimator in a namespace of the test, and the live_view node (port 0: a free port,
loopback), spun by one EventsExecutor on a thread while the test drives the client.
Cost: about 10 s of wall time for the module, most of it node start-up and the
estimator's first statistics.
"""

import contextlib
import json
import math
import queue
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from foxglove_npm import node_env

JS = Path(__file__).resolve().parent / 'js'
SDK_SUBPROTOCOL = 'foxglove.sdk.v1'
TIMEOUT = 30.0


class Client:
    """live_client.mjs as a subprocess: commands on stdin, events read by a thread."""

    def __init__(self, port, subprotocol=SDK_SUBPROTOCOL, deferred=False):
        node, env = node_env()
        args = [node, str(JS / 'live_client.mjs'), f'ws://127.0.0.1:{port}', subprotocol]
        self.proc = subprocess.Popen(
            args + (['--deferred'] if deferred else []),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        self.events = queue.Queue()
        self.seen = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            event = json.loads(line)
            event['_t'] = time.monotonic()  # when it came, for the tests' messages
            self.events.put(event)
        self.events.put({'ev': 'eof', '_t': time.monotonic()})

    def send(self, **cmd):
        self.proc.stdin.write(json.dumps(cmd) + '\n')
        self.proc.stdin.flush()

    def drain(self):
        """The events that came since the last look, added to :attr:`seen` (no waiting)."""
        new = []
        while True:
            try:
                new.append(self.events.get_nowait())
            except queue.Empty:
                self.seen += new
                return new

    def wait(self, predicate, timeout_s=TIMEOUT):
        """Read events until ``predicate(event)``; returns that event (fails on timeout)."""
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            assert left > 0, f'timed out; last events {self.seen[-5:]}'
            try:
                event = self.events.get(timeout=left)
            except queue.Empty:
                continue
            self.seen.append(event)
            assert event['ev'] != 'eof' or predicate(event), f'client ended: {self.seen[-5:]}'
            if predicate(event):
                return event

    def advertised(self):
        """Topics advertised minus unadvertised, over the events seen so far."""
        topics = set()
        for e in self.seen:
            if e['ev'] == 'advertise':
                topics |= {c['topic'] for c in e['channels']}
            elif e['ev'] == 'unadvertise':
                topics -= set(e['topics'])
        return topics

    def close(self):
        if not self.proc.stdin.closed:
            try:
                self.proc.stdin.close()
            except BrokenPipeError:
                pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(timeout=10)
        self.proc.stdout.close()
        self.stderr = self.proc.stderr.read()
        self.proc.stderr.close()


@contextlib.contextmanager
def spinning(executor):
    """Spin ``executor`` on a thread; yields ``on_executor(fn)``, which runs ``fn()`` on
    that thread between two slices of spinning and returns its result."""
    from rclpy.task import Future

    stop = threading.Event()
    calls = queue.Queue()

    def spin():
        # in slices, so that the thread ends before the executor is shut down (shutting
        # an EventsExecutor down while another thread spins it hangs); between slices it
        # runs the test's changes of the graph, never while a callback runs
        never = Future()
        while not stop.is_set():
            while not calls.empty():
                fn, done = calls.get()
                done.append(fn())
            executor.spin_until_future_complete(never, timeout_sec=0.1)

    def on_executor(fn):
        done = []
        calls.put((fn, done))
        end = time.monotonic() + TIMEOUT
        while not done:
            assert time.monotonic() < end and spinner.is_alive(), 'the executor stopped'
            time.sleep(0.02)
        return done[0]

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        yield on_executor
    finally:
        stop.set()
        spinner.join(timeout=10)


@pytest.fixture
def graph(request, ros_context, events_executor, unique_topic):
    """The small suite and a live_view serving its namespace and /diagnostics (further
    live_view parameters: the test's indirect parameter, a dict)."""
    from rclpy.parameter import Parameter

    from gyro_nodes.nodes.live_view import LiveViewNode
    from gyro_nodes.nodes.suite import NodeSpec, build_suite

    ns = f'/{unique_topic}'
    specs = [
        NodeSpec(
            'roll_generator',
            namespace=ns,
            params={
                'form': 'angle',
                'variance': 0.03,
                'mu': 0.1,
                'nu': 0.8,
                'rate_hz': 50.0,
                'realtime': True,
                'seed': 7,
            },
        ),
        NodeSpec('gyrotachometer', namespace=ns),
        NodeSpec(
            'error_estimator',
            namespace=ns,
            params={'inputs': ['gyrotachometer/output'], 'publish_hz': 5.0, 'window_s': 60.0},
        ),
    ]
    nodes = build_suite(specs, ros_context)
    live = LiveViewNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('port', value=0),
            Parameter('allowed_topics', value=[f'{ns}/*', '/diagnostics']),
            Parameter('discover_s', value=0.2),
            *[Parameter(k, value=v) for k, v in getattr(request, 'param', {}).items()],
        ],
    )
    for n in [*nodes, live]:
        events_executor.add_node(n)
    with spinning(events_executor) as on_executor:
        yield {
            'ns': ns,
            'live': live,
            'nodes': nodes,
            'executor': events_executor,
            'on_executor': on_executor,
        }


def _js_number(x):
    """A float as live_client.mjs writes it: NaN and the infinities as strings."""
    if math.isfinite(x):
        return x
    return 'NaN' if math.isnan(x) else ('Infinity' if x > 0 else '-Infinity')


def _stats_topic(client, ns):
    return next(t for t in sorted(client.advertised()) if t.startswith(f'{ns}/estimator/'))


def test_server_subprotocols(graph):
    """Measured: the SDK server refuses the protocol's v1 name and takes foxglove.sdk.v1."""
    port = graph['live'].port
    old = Client(port, 'foxglove.websocket.v1')
    try:
        assert old.wait(lambda e: e['ev'] in ('refused', 'open'))['ev'] == 'refused'
        assert old.seen[-1]['status'] == 400
    finally:
        old.close()
    new = Client(port)
    try:
        opened = new.wait(lambda e: e['ev'] in ('refused', 'open'))
        assert (opened['ev'], opened.get('protocol')) == ('open', SDK_SUBPROTOCOL), opened
    finally:
        new.close()


def test_client_sees_the_suite_and_gets_its_bytes(graph):
    """Channels listed with ros2msg schemas; statistics and /diagnostics forwarded byte for
    byte as the ROS graph carries them, decoded by Foxglove's reader to the same values;
    nothing forwarded before a subscription; a new topic appears, a destroyed node's goes."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray, String

    ns, live, executor = graph['ns'], graph['live'], graph['executor']
    client = Client(live.port)
    try:
        client.wait(lambda e: e['ev'] == 'serverInfo')
        assert client.seen[-1]['capabilities'] == []  # no clientPublish by default
        end = time.monotonic() + TIMEOUT
        while not any(t.startswith(f'{ns}/estimator/') for t in client.advertised()):
            client.wait(lambda e: e['ev'] == 'advertise', end - time.monotonic())
        channels = {
            c['topic']: c for e in client.seen if e['ev'] == 'advertise' for c in e['channels']
        }
        stats = _stats_topic(client, ns)
        assert channels[stats]['encoding'] == 'cdr'
        assert channels[stats]['schemaEncoding'] == 'ros2msg'
        assert channels[stats]['schemaName'] == 'std_msgs/msg/Float64MultiArray'
        assert {f'{ns}/roll/imu', f'{ns}/gyrotachometer/output', '/diagnostics'} <= set(channels)
        assert all(t.startswith(f'{ns}/') or t == '/diagnostics' for t in channels)
        # no client subscription: no ROS subscription, nothing received or forwarded
        assert all(v[1:] == (False, 0, 0) for v in live.served().values()), live.served()

        # what a raw ROS subscription receives on the same topics
        helper = graph['nodes'][0]
        raw = {stats: [], '/diagnostics': []}
        on_executor = graph['on_executor']
        subs = on_executor(
            lambda: [
                helper.create_subscription(
                    Float64MultiArray if t == stats else DiagnosticArray,
                    t,
                    lambda data, t=t: raw[t].append(data),
                    100,
                    raw=True,
                )
                for t in raw
            ]
        )
        # the raw subscription first gets a message of each, so that it has everything the
        # client will be sent (the live_view subscribes only once the client asks)
        deadline = time.monotonic() + TIMEOUT
        while not all(raw.values()):
            assert time.monotonic() < deadline, {t: len(v) for t, v in raw.items()}
            time.sleep(0.05)
        client.send(op='subscribe', topic=stats)
        client.send(op='subscribe', topic='/diagnostics')
        got = {stats: [], '/diagnostics': []}
        while len(got[stats]) < 5 or len(got['/diagnostics']) < 5:
            e = client.wait(lambda e: e['ev'] == 'message')
            got[e['topic']].append(e)
        served = live.served()
        assert served[stats][1] and served['/diagnostics'][1]
        assert served[f'{ns}/roll/imu'][1:] == (False, 0, 0)  # not subscribed: not forwarded
        time.sleep(1.0)  # let the raw subscription catch up with the last forwarded ones
        for h in subs:
            on_executor(lambda h=h: helper.destroy_subscription(h))

        # statistics: a run of consecutive messages of the ROS subscription, byte for byte
        hexes = [m.hex() for m in raw[stats]]
        first = hexes.index(got[stats][0]['hex'])
        assert hexes[first : first + len(got[stats])] == [e['hex'] for e in got[stats]]
        for e in got[stats]:
            msg = deserialize_message(bytes.fromhex(e['hex']), Float64MultiArray)
            assert e['value']['data'] == [_js_number(x) for x in msg.data]
            assert int(e['timestamp']) > 0
        # diagnostics: each one the client got is one the ROS subscription got, same stamp
        by_stamp = {}
        for data in raw['/diagnostics']:
            msg = deserialize_message(data, DiagnosticArray)
            key = (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.status[0].name)
            by_stamp[key] = msg
        for e in got['/diagnostics']:
            v = e['value']
            key = (
                v['header']['stamp']['sec'],
                v['header']['stamp']['nanosec'],
                v['status'][0]['name'],
            )
            msg = by_stamp[key]
            assert [s['message'] for s in v['status']] == [s.message for s in msg.status]
            assert [[(kv['key'], kv['value']) for kv in s['values']] for s in v['status']] == [
                [(kv.key, kv.value) for kv in s.values] for s in msg.status
            ]

        # a topic started after the connection appears; its node destroyed, it goes
        late = f'{ns}/late/topic'
        extra = on_executor(lambda: helper.create_publisher(String, late, 10))
        client.wait(
            lambda e: e['ev'] == 'advertise' and any(c['topic'] == late for c in e['channels'])
        )
        assert client.seen[-1]['channels'][0]['schemaName'] == 'std_msgs/msg/String'
        on_executor(lambda: helper.destroy_publisher(extra))
        client.wait(lambda e: e['ev'] == 'unadvertise' and late in e['topics'])
        gyro = graph['nodes'][1]
        on_executor(lambda: (executor.remove_node(gyro), gyro.destroy_node()))
        client.wait(
            lambda e: e['ev'] == 'unadvertise' and f'{ns}/gyrotachometer/output' in e['topics']
        )
        assert live.counts['unadvertised_total'] >= 2
    finally:
        client.close()


def test_client_publish_refused(graph):
    """Without allow_client_publish a client's advertise is refused and nothing reaches ROS."""
    ns, live = graph['ns'], graph['live']
    client = Client(live.port)
    try:
        client.wait(lambda e: e['ev'] == 'serverInfo')
        client.send(op='advertise', topic=f'{ns}/from_client', schemaName='std_msgs/msg/String')
        status = client.wait(lambda e: e['ev'] == 'status')
        assert status['level'] == 2, status
        client.send(op='send', topic=f'{ns}/from_client')
        client.wait(lambda e: e['ev'] == 'done' and e['op'] == 'send')
        time.sleep(0.5)
        assert live.counts['client_published'] == 0
        node = graph['nodes'][0]
        assert node.count_publishers(f'{ns}/from_client') == 0
    finally:
        client.close()


@pytest.mark.parametrize('graph', [{'allow_client_publish': True}], indirect=True)
def test_client_publish_allowed(graph):
    """With allow_client_publish a client channel (cdr, a known schemaName) gets a ROS
    publisher and its messages arrive in the graph as the bytes the client sent, in order;
    an unknown schemaName is refused (counted), and publishes nothing."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64

    ns, live, on_executor = graph['ns'], graph['live'], graph['on_executor']
    topic, unknown = f'{ns}/from_client', f'{ns}/unknown_type'
    helper = graph['nodes'][0]
    got = []
    sub = on_executor(
        lambda: helper.create_subscription(Float64, topic, got.append, 100, raw=True)
    )
    client = Client(live.port)
    try:
        assert client.wait(lambda e: e['ev'] == 'serverInfo')['capabilities'] == ['clientPublish']
        client.send(op='advertise', topic=unknown, schemaName='no_such_pkg/msg/Nothing')
        client.send(op='advertise', topic=topic, schemaName='std_msgs/msg/Float64')
        end = time.monotonic() + TIMEOUT
        # the publisher is the node's (made on its executor from the client's advertise);
        # the messages are sent once it has matched the test's subscription
        while not any(p.get_subscription_count() for p in list(live._client_pubs.values())):
            assert time.monotonic() < end, live.counts
            time.sleep(0.05)
        assert live.counts['client_refused'] == 1  # the unknown type
        assert helper.count_publishers(unknown) == 0
        sent = [serialize_message(Float64(data=x)) for x in (0.5, -1.25, 3.0e8, math.pi, 0.0)]
        for data in sent:
            client.send(op='send', topic=topic, hex=data.hex())
        while len(got) < len(sent):
            assert time.monotonic() < end, (got, live.counts)
            time.sleep(0.05)
        client.send(op='send', topic=unknown)  # on a refused channel: not published
        client.wait(lambda e: e['ev'] == 'done' and e['op'] == 'send')
        end = time.monotonic() + 1.0
        while live.counts['client_refused'] < 2:
            assert time.monotonic() < end, live.counts
            time.sleep(0.05)
        assert got == sent
        assert live.counts['client_published'] == len(sent)
        on_executor(lambda: helper.destroy_subscription(sub))
    finally:
        client.close()


def test_port_in_use_refused(ros_context):
    from rclpy.parameter import Parameter

    from gyro_nodes.nodes.live_view import LiveViewNode, PortInUseError

    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(PortInUseError, match=rf'port = {port}: is in use on 127\.0\.0\.1'):
            LiveViewNode(context=ros_context, parameter_overrides=[Parameter('port', value=port)])


def test_layout_topics_are_served(ros_context):
    """Every topic that config/foxglove_layout.json shows is one the live server serves
    beside the demo's suite (default allowed_topics). Cost: a 30 s demo at 20 Hz, ~3 s."""
    from rclpy.parameter import Parameter

    from gyro_nodes.nodes.demo import demo_specs
    from gyro_nodes.nodes.live_view import LiveViewNode
    from gyro_nodes.nodes.suite import InProcessSuite

    layout = (Path(__file__).resolve().parents[1] / 'config' / 'foxglove_layout.json').read_text()
    wanted = set(re.findall(r'"(/[A-Za-z0-9_/]+)', layout))
    assert len(wanted) >= 10, wanted  # the rolls and the estimator's statistics
    suite = InProcessSuite(demo_specs(20.0, 1, 30.0, realtime=False), ros_context, sim_time=True)
    try:
        live = LiveViewNode(context=ros_context, parameter_overrides=[Parameter('port', value=0)])
        suite.nodes.append(live)
        suite.executor.add_node(live)
        assert suite.wait_ready(30.0)
        assert suite.run(timeout_s=60.0)
        assert suite.spin_until(lambda: wanted <= set(live.served()), 10.0), wanted - set(
            live.served()
        )
    finally:
        suite.close()


def test_demo_live_matches_its_bag(tmp_path):
    """``gyro-errors demo --live PORT --realtime --out BAG``: what Foxglove's client gets
    is, byte for byte, what the demo's bag recorded (statistics: a run of consecutive
    messages; /diagnostics: same header stamp and status name), with timestamps on the same
    (wall) clock as the bag's log times. Cost: a 10 s real-time demo, ~15 s of wall time."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from msgs_util import BagReader
    from ros_helpers import process_env

    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    # the client is started (its npm packages installed on a fresh machine, node and the
    # packages loaded) and subscribed before the demo, and connects when the server is up:
    # its start-up, seconds on a loaded machine, is not taken from the 10 s the demo runs
    client = Client(port, deferred=True)
    stats = '/estimator/rivkin/gyrotachometer/error'
    client.send(op='subscribe', topic=stats)  # taken when the topic is advertised
    client.send(op='subscribe', topic='/diagnostics')
    bag, err = tmp_path / 'bag', tmp_path / 'stderr.txt'
    cmd = [
        sys.executable,
        '-m',
        'gyro_nodes.cli',
        'demo',
        '--live',
        str(port),
        '--realtime',
        '--duration',
        '10',
        '--rate',
        '20',
        '--out',
        str(bag),
    ]
    with open(err, 'w') as err_file:
        demo = subprocess.Popen(
            cmd,
            stdout=subprocess.DEVNULL,
            stderr=err_file,
            env=process_env(),
            cwd=Path(__file__).resolve().parents[1],
        )
    try:
        end = time.monotonic() + TIMEOUT
        while f'live: ws://127.0.0.1:{port}' not in err.read_text():
            assert demo.poll() is None and time.monotonic() < end, err.read_text()
            time.sleep(0.1)
        client.send(op='connect')
        client.wait(lambda e: e['ev'] in ('close', 'eof'), 60.0)  # the demo ended
        assert demo.wait(timeout=60) == 0, err.read_text()
    finally:
        client.close()
        if demo.poll() is None:
            demo.kill()
            demo.wait()
    got = [e for e in client.seen if e['ev'] == 'message']
    with BagReader(bag) as reader:
        recorded = list(reader.messages([stats, '/diagnostics'], raw=True))
    bag_stats = [(m.data.hex(), m.log_time_ns) for m in recorded if m.topic == stats]
    live_stats = [(e['hex'], int(e['timestamp'])) for e in got if e['topic'] == stats]
    # what came, when (s after the client connected), for a failure's message
    opened = next((e['_t'] for e in client.seen if e['ev'] == 'open'), math.nan)
    timeline = [(e['ev'], e.get('topic'), round(e['_t'] - opened, 2)) for e in client.seen
                if e['ev'] != 'message' or e['topic'] == stats]  # fmt: skip
    assert len(live_stats) >= 3, timeline
    hexes = [h for h, _ in bag_stats]
    live_hexes = [h for h, _ in live_stats]
    # the run of bag messages the client got; found by its stamps' neighbourhood too, since
    # statistics before the first sample repeat the same bytes
    firsts = [k for k in range(len(hexes)) if hexes[k : k + len(live_hexes)] == live_hexes]
    assert firsts, (len(hexes), timeline)
    first = min(firsts, key=lambda k: abs(bag_stats[k][1] - live_stats[0][1]))
    # both stamps are receptions of one publication in one process, on the wall clock:
    # they differ by the scheduling of two callbacks, far below a second
    for (_, logged), (_, live) in zip(bag_stats[first:], live_stats):
        assert abs(live - logged) < 2e9, (live, logged)

    def key(data):
        msg = deserialize_message(data, DiagnosticArray)
        return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.status[0].name)

    bag_diag = {key(m.data): m.data for m in recorded if m.topic == '/diagnostics'}
    live_diag = [bytes.fromhex(e['hex']) for e in got if e['topic'] == '/diagnostics']
    matched = [d for d in live_diag if key(d) in bag_diag]
    assert len(matched) >= 3, (len(live_diag), len(bag_diag))
    assert all(bag_diag[key(d)] == d for d in matched)
