"""The live_view node on simulated time, against Foxglove's own client (tests/js/live_client.mjs,
as in tests/test_live_view.py): the time capability following a ``bag_player`` replay's
``/clock``, and a client that stops reading while the demo's suite runs.
"""

import math
import time

import pytest

from test_live_view import TIMEOUT, Client, spinning

T0 = 1_700_000_000_000_000_000
STEP = 100_000_000  # 10 Hz


def _live(context, *params):
    from rclpy.parameter import Parameter

    from gyro_nodes.nodes.live_view import LiveViewNode

    overrides = [Parameter('port', value=0), Parameter('use_sim_time', value=True)]
    return LiveViewNode(
        context=context,
        parameter_overrides=[*overrides, *(Parameter(k, value=v) for k, v in params)],
    )


def test_time_follows_the_replay_clock(ros_context, events_executor, unique_topic, tmp_path):
    """With use_sim_time the server offers ``time`` and sends the /clock of a bag_player
    replay: every time frame is a /clock value the player published, in increasing order,
    the last one the replay's last; at most time_hz frames a second. Cost: ~5 s."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from gyro_nodes.nodes.bag_player import BagPlayerNode
    from msgs_util import BagWriter

    bag = tmp_path / 'bag'
    with BagWriter(bag, fsync=False) as writer:
        writer.add_topic(f'/{unique_topic}/text', 'std_msgs/msg/String', [{'depth': 10}])
        for i in range(30):  # 2.9 s of bag
            writer.write(f'/{unique_topic}/text', String(data=str(i)), T0 + i * STEP)
    player = BagPlayerNode(
        context=ros_context,
        autostart=False,
        parameter_overrides=[
            Parameter('bag_path', value=str(bag)),
            Parameter('publish_clock', value=True),
            Parameter('clock_hz', value=10.0),
        ],
    )
    time_hz = 5.0
    live = _live(ros_context, ('allowed_topics', [f'/{unique_topic}/*']), ('time_hz', time_hz))
    tap = Node('tap', context=ros_context)
    clocks = []
    # deep: every /clock the player sent (its publisher is best effort, so the tap is too;
    # between two nodes of one executor in one process nothing is lost)
    tap.create_subscription(
        Clock, '/clock', lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT),
    )  # fmt: skip
    for n in (player, live, tap):
        events_executor.add_node(n)
    client = Client(live.port)
    try:
        with spinning(events_executor) as on_executor:
            info = client.wait(lambda e: e['ev'] == 'serverInfo')
            assert info['capabilities'] == ['time']
            start = time.monotonic()
            on_executor(player.start)
            end = start + TIMEOUT
            while not (player.finished and clocks):
                assert time.monotonic() < end, (player.published, clocks)
                time.sleep(0.05)
            last = clocks[-1]
            client.wait(lambda e: e['ev'] == 'time' and int(e['timestamp']) == last)
            elapsed = time.monotonic() - start
    finally:
        client.close()
    times = [int(e['timestamp']) for e in client.seen if e['ev'] == 'time']
    assert set(times) <= set(clocks), sorted(set(times) - set(clocks))
    assert times == sorted(set(times))  # increasing, each once
    assert last == T0 + 29 * STEP
    assert len(times) >= 3, times  # 2.9 s of replay: the time moved
    # the broadcast timer runs at time_hz on the steady clock: at most one frame a period
    assert len(times) <= math.ceil(elapsed * time_hz) + 1, (len(times), elapsed)
    assert live.counts['time_broadcasts'] >= len(times)
    # without use_sim_time no time capability: tests/test_live_view.py (capabilities [])


RATE_HZ = 50.0
DURATION_S = 120.0
RATE_FACTOR = 10.0  # the roll paced at 10 times real time: 12 s of wall time a run
PAUSE_AT = 0.1  # the client stops reading a tenth into the roll (1.2 s)
QUEUE = 1024  # the default: it absorbs the paced roll's bursts while the client reads


def _demo_run(context, slow_client):
    """The demo's suite (seed 1, simulated time, the roll paced) with a live_view; with
    ``slow_client`` a client subscribed to every topic, that stops reading at
    :data:`PAUSE_AT` of the roll. Returns the estimator's final summaries, the live_view's
    statuses on /diagnostics ``(monotonic time, level, message, values)`` and facts of
    the run."""
    from diagnostic_msgs.msg import DiagnosticArray

    from gyro_nodes.nodes.demo import demo_specs
    from gyro_nodes.nodes.suite import InProcessSuite

    specs = demo_specs(RATE_HZ, 1, DURATION_S, realtime=False)
    for s in specs:
        if s.kind == 'roll_generator':
            s.params['rate_factor'] = RATE_FACTOR
    suite = InProcessSuite(specs, context, sim_time=True)
    client = None
    statuses = []

    def on_diagnostics(msg):
        for s in msg.status:
            if s.name == 'live_view':
                values = {kv.key: kv.value for kv in s.values}
                statuses.append((time.monotonic(), s.level[0], s.message, values))

    try:
        live = _live(context, ('client_queue', QUEUE), ('discover_s', 0.2))
        suite.nodes.append(live)
        suite.executor.add_node(live)
        suite.helper.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 100)
        assert suite.wait_ready(30.0)
        if slow_client:
            client = Client(live.port)
            # every topic the suite has now; the estimator's statistics topics come with
            # its first statistics, in the roll: subscribed to by tick() before the pause
            assert suite.spin_until(
                lambda: (
                    client.drain() is not None
                    and len(live.served()) >= 10
                    and set(live.served()) <= client.advertised()
                ),
                TIMEOUT,
            ), (len(live.served()), set(live.served()) - client.advertised())
        subscribed, paused = set(), []
        if slow_client:
            subscribed = set(live.served())
            for topic in sorted(subscribed):
                client.send(op='subscribe', topic=topic)
            assert suite.spin_until(lambda: all(v[1] for v in live.served().values()), TIMEOUT), (
                live.served()
            )

        def tick():
            if not slow_client or paused:
                return
            client.drain()
            for topic in sorted(client.advertised() - subscribed):
                client.send(op='subscribe', topic=topic)
                subscribed.add(topic)
            done = min(g.published for g in suite.generators)
            every = all(v[1] for v in live.served().values())
            if every and done >= PAUSE_AT * RATE_HZ * DURATION_S:
                client.send(op='pause')
                paused.append(time.monotonic())

        start = time.monotonic()
        assert suite.run(timeout_s=120.0, on_tick=tick)
        ran_s = time.monotonic() - start
        est = suite.estimators[0]
        est.release_held()
        summaries = est.summaries()
        served = live.served()
        published = {g.get_namespace(): g.published for g in suite.generators}
    finally:
        if client is not None:
            client.send(op='exit')
            client.close()
        suite.close()
    return (
        summaries,
        statuses,
        {
            'ran_s': ran_s,
            'start': start,
            'pause': paused[0] if paused else None,
            'served': served,
            'published': published,
        },
    )


@pytest.mark.slow
def test_a_client_that_stops_reading(ros_context):
    """A client subscribed to every topic stops reading (its socket paused: the TCP buffers
    fill, then the SDK's queue of client_queue messages): /diagnostics shows the SDK's
    full-outbox record during the roll, level WARN, with the client's address, and none
    while it read; the roll keeps its pace, every message reaches the live_view and goes
    to the SDK, and the estimator's statistics are those of the same run without the
    client. Cost: two runs of 12 s of wall time, ~40 s in all."""
    from gyro_nodes.nodes.live_view import OUTBOX_MEANING, OUTBOX_THROTTLE_S, outbox_reports

    count, last = outbox_reports()
    # the SDK's throttle is per process: a record in the last 30 s would hide this one
    assert last is None or time.monotonic() - last[0] > OUTBOX_THROTTLE_S, (count, last)
    slow, statuses, run = _demo_run(ros_context, slow_client=True)
    count_after, last = outbox_reports()
    plain, _, plain_run = _demo_run(ros_context, slow_client=False)

    # the record: after the pause (none while the client read: the queue took the bursts),
    # on /diagnostics before the roll ended
    assert run['pause'] is not None and last is not None and count_after > count
    assert last[0] > run['pause'], last[0] - run['pause']
    full = [s for s in statuses if int(s[3]['client_outbox_full_events']) > 0]
    assert full, statuses[-1]
    t, level, message, values = full[0]
    assert t < run['start'] + run['ran_s'], (t - run['pause'], run['ran_s'])
    assert all(
        int(v['client_outbox_full_events']) == 0 for ts, _, _, v in statuses if ts < last[0]
    )
    assert level == 1, (level, message)  # WARN
    assert f'outbox of client {values["client_outbox_full_last_client"]} full' in message
    assert values['client_outbox_full_last_client'].startswith('127.0.0.1:')
    assert values['client_outbox_full_meaning'] == OUTBOX_MEANING
    assert values['client_drops'] == 'not reported by foxglove-sdk'

    # the roll kept its pace: 12 s of wall time (12.2 s measured with and without the
    # client, load average ~10 on 2 cores); a forwarder blocked by the client would hold
    # the executor, and the roll with it
    nominal_s = DURATION_S / RATE_FACTOR
    assert run['ran_s'] < 1.25 * nominal_s, (run['ran_s'], plain_run['ran_s'])
    n = int(RATE_HZ * DURATION_S)
    assert run['published'] == {'/rivkin': n, '/roitenberg': n}
    served = run['served']
    for topic in ('/rivkin/roll/imu', '/rivkin/gyrotachometer/output', '/roitenberg/roll/imu'):
        assert served[topic][2:] == (n, n), (topic, served[topic])  # received, forwarded
    assert all(v[1] and v[2] == v[3] for v in served.values()), served

    # the statistics: the same samples, the same values to rounding. The order in which
    # the samples are summed follows the executor's batching, which differs from run to
    # run (measured: the last digit of means and variances), so floats are equal to a
    # relative 1e-10: the rounding of 6000 terms is ~6000 * 2.2e-16 = 1.3e-12 relative,
    # while one sample more or less moves a mean by ~1/6000. Not compared: good_age_s, the
    # age of the last good sample at the moment of the summary, a reading of the clock
    # (which moves in the /clock's 0.1 s steps), not a statistic of the samples.
    assert slow.keys() == plain.keys() and len(slow) >= 8
    for name, d in slow.items():
        other = plain[name]
        assert d.keys() == other.keys()
        assert d['samples'] == other['samples'] > 0, name
        for k, x in d.items():
            if k == 'good_age_s':
                continue
            y = other[k]
            if isinstance(x, float) and not (math.isnan(x) and math.isnan(y)):
                assert x == pytest.approx(y, rel=1e-10, abs=1e-300), (name, k, x, y)
            elif not isinstance(x, float):
                assert x == y, (name, k, x, y)
