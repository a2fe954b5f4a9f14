"""Instrument health on ``/diagnostics``, with the suite as separate processes.

- 20 NaN messages on ``roll/imu``: every instrument's ``<instrument>/input`` status counts
  them (``nonfinite``, WARN, last reason) within one of its publish periods, and no statistic
  of the error estimator moves.
- An instrument killed with SIGKILL and started again mid-run: the estimator marks its
  statuses STALE, then takes its outputs again, and its bag stays readable.
"""

import math
import signal
import time

import pytest

from gyro_nodes.core.instruments import MODELS as MODEL_CLASSES
from ros_helpers import start_process, stop_processes

TIMEOUT = 60.0
MODELS = ('gyrotachometer', 'gyrostabilizer', 'gyropendulum', 'gyrocompass')


def _listen(ros_context, ros_executor, ns):
    """A listener of ``/diagnostics``: ``{status name: (monotonic time, level, values)}`` of
    the last status of each name under ``ns``, and every input status in order."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    listener = Node('listener', context=ros_context)
    ros_executor.add_node(listener)
    latest, inputs = {}, []

    def on_diag(msg):
        now = time.monotonic()
        for st in msg.status:
            if st.hardware_id.startswith(ns + '/'):
                entry = (now, st.level[0], {kv.key: kv.value for kv in st.values}, st.message)
                latest[st.name] = entry
                if st.name.endswith('/input'):
                    inputs.append((st.name, *entry))

    listener.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    return listener, latest, inputs


def _alive(procs):
    dead = [p.args[2:4] for p in procs if p.poll() is not None]
    assert not dead, f'exited early: {dead}: ' + ''.join(p.log_path.read_text() for p in procs)


@pytest.mark.slow
def test_nan_messages_show_on_diagnostics_and_move_no_statistic(
    ros_context, ros_executor, spin_until, unique_topic, tmp_path
):
    from rclpy.node import Node
    from sensor_msgs.msg import Imu

    from gyro_nodes.nodes._common import QOS_DATA
    from msgs_util import roll_to_imu

    ns = f'/{unique_topic}'
    ros = ['--ros-args', '-r', f'__ns:={ns}']
    period_s = 0.5  # the instruments' diagnostics_hz = 2
    procs = [
        start_process(
            tmp_path, m, 'gyro_nodes.nodes.instrument', m, *ros, '-p', 'diagnostics_hz:=2.0'
        )
        for m in MODELS
    ]
    procs.append(
        start_process(
            tmp_path, 'est', 'gyro_nodes.nodes.error_estimator', *ros, '-p', 'publish_hz:=4.0',
            '-p', 'stale_s:=1000.0',
        )
    )  # fmt: skip
    try:
        listener, latest, inputs = _listen(ros_context, ros_executor, ns)
        # the roll starts once the estimator and the instruments see each other's output
        # topics: the outputs are volatile, and an estimator still starting would miss the
        # first ones (the roll generator waits only for the instruments, its subscribers)
        outputs = [f'{ns}/{m}/output' for m in MODELS]

        def linked():
            _alive(procs)
            return all(
                listener.count_publishers(t) >= 1 and listener.count_subscribers(t) >= 1
                for t in outputs
            )

        assert spin_until(ros_executor, linked, TIMEOUT), outputs
        procs.append(
            start_process(
                tmp_path, 'gen', 'gyro_nodes.nodes.roll_generator', *ros, '-p', 'rate_hz:=50.0',
                '-p', 'seed:=7', '-p', 'duration_s:=4.0', '-p', 'wait_subscribers:=4',
            )
        )  # fmt: skip
        channels = [f'{unique_topic}/{m}' for m in MODELS]

        def roll_done():  # every input status counts the 200 samples, all processed
            if any(p.poll() is not None for p in procs):
                return True
            got = [latest.get(f'{c}/input') for c in channels]
            return all(g and g[2]['processed'] == '200' for g in got)

        assert spin_until(ros_executor, roll_done, TIMEOUT), latest.keys()
        _alive(procs)
        # the estimator's eight channel statuses, named here: when the instruments have
        # counted their samples, the estimator may not have published every channel yet (on
        # a loaded machine), so the names are not taken from what has come so far
        stat_names = [f'{m}/{ch}' for m in MODELS for ch in MODEL_CLASSES[m].channels]

        def settled():  # the estimator took in every output: its statistics stay put
            return all(
                n in latest
                and latest[n][2]['samples'] == '200'
                and not math.isnan(float(latest[n][2]['std']))
                for n in stat_names
            )

        assert spin_until(ros_executor, settled, TIMEOUT), {
            n: latest[n][2]['samples'] if n in latest else None for n in stat_names
        }
        before = {n: dict(latest[n][2]) for n in stat_names}
        tap = Node('tap', context=ros_context, namespace=ns)
        ros_executor.add_node(tap)
        pub = tap.create_publisher(Imu, 'roll/imu', QOS_DATA)
        assert spin_until(ros_executor, lambda: pub.get_subscription_count() >= 4, TIMEOUT)
        seen = len(inputs)
        t_sent = time.monotonic()
        t0 = 1_800_000_000_000_000_000
        for k in range(20):
            pub.publish(roll_to_imu(t0 + k * 20_000_000, math.nan, math.nan, 'b'))

        def shown():
            names = {n for n, _, _, v, _ in inputs[seen:] if v['nonfinite'] == '20'}
            return names >= {f'{c}/input' for c in channels}

        assert spin_until(ros_executor, shown, TIMEOUT), inputs[seen:]
        for c in channels:
            after = [e for e in inputs[seen:] if e[0] == f'{c}/input']
            k, first = next((k, e) for k, e in enumerate(after) if e[3]['nonfinite'] == '20')
            _, t_seen, level, values, message = first
            # within one period of the instrument's status timer: the first status after the
            # messages were sent shows them, or the second (the first may have been on its
            # way already); the latency is printed, not asserted (the machine is shared)
            print(f'{c}: NaNs shown {t_seen - t_sent:.3f} s after sending (period {period_s})')
            assert k <= 1, (c, [(e[1] - t_sent, e[3]['nonfinite']) for e in after])
            assert level == 1 and values['last_reason'] == 'nonfinite', (c, level, values)
            assert values['rejected'] == '20' and values['processed'] == '200', values
            assert 'nonfinite +20' in message
        # two more publications of the estimator: nothing moved
        n_pub = len(inputs)
        t_now = time.monotonic()
        assert spin_until(
            ros_executor, lambda: all(latest[n][0] > t_now + 0.6 for n in stat_names), TIMEOUT
        )
        assert n_pub <= len(inputs)
        # good_age_s is the age of the last good sample at the present: it grows by design
        for n in stat_names:
            now = {k: v for k, v in latest[n][2].items() if k != 'good_age_s'}
            assert now == {k: v for k, v in before[n].items() if k != 'good_age_s'}, n
        _alive(procs)
    finally:
        codes = stop_processes(procs)
    assert all(c == 0 for c in codes.values()), codes


@pytest.mark.slow
def test_killed_instrument_goes_stale_then_resumes_and_the_bag_stays_readable(
    ros_context, ros_executor, spin_until, unique_topic, tmp_path
):
    from rosbags.rosbag2 import Reader as RosbagsReader

    from msgs_util import BagReader

    ns = f'/{unique_topic}'
    ros = ['--ros-args', '-r', f'__ns:={ns}']
    bag = tmp_path / 'bag'

    def instrument(name):
        return start_process(
            tmp_path, name, 'gyro_nodes.nodes.instrument', 'gyrostabilizer', *ros
        )

    inst = instrument('inst1')
    est = start_process(
        tmp_path, 'est', 'gyro_nodes.nodes.error_estimator', *ros,
        '-p', 'inputs:=[gyrostabilizer/output]', '-p', 'publish_hz:=4.0', '-p', 'stale_s:=1.0',
        '-p', f'bag_path:={bag}', '-p', 'bag_extra_topics:=[roll/imu]', '-p', 'bag_chunk_s:=0.5',
    )  # fmt: skip
    gen = start_process(
        tmp_path, 'gen', 'gyro_nodes.nodes.roll_generator', *ros, '-p', 'rate_hz:=50.0',
        '-p', 'seed:=8', '-p', 'wait_subscribers:=2',
    )  # fmt: skip
    procs = [inst, est, gen]
    name = 'gyrostabilizer/alpha'  # the estimator's status, by its input's relative name
    try:
        _, latest, _ = _listen(ros_context, ros_executor, ns)

        def state():
            e = latest.get(name)
            return (None, 0) if e is None else (e[1], int(e[2]['samples']))

        def running():
            if any(p.poll() is not None for p in procs):
                return True
            level, samples = state()
            return level == 0 and samples >= 100

        assert spin_until(ros_executor, running, TIMEOUT), latest.get(name)
        _alive(procs)
        inst.send_signal(signal.SIGKILL)
        inst.wait(20)
        inst.log.close()
        assert spin_until(ros_executor, lambda: state()[0] == 3, TIMEOUT), latest.get(name)
        stale = latest[name]
        assert 'stale' in stale[3] and str(ns) + '/gyrostabilizer' in stale[3]
        at_kill = state()[1]
        inst2 = instrument('inst2')
        procs[0] = inst2

        def resumed():
            if any(p.poll() is not None for p in procs):
                return True
            level, samples = state()
            return level == 0 and samples >= at_kill + 100

        assert spin_until(ros_executor, resumed, TIMEOUT), latest.get(name)
        _alive(procs)
        values = latest[name][2]
        assert int(values['restarts']) >= 1  # the stamps jumped over the dead time: a gap
    finally:
        codes = stop_processes(procs)
    assert all(c == 0 for c in codes.values()), codes
    with BagReader(bag) as r:
        counts = {t.name: t.count for t in r.topics()}
        assert r.verify() == sum(counts.values())
    # the restarted instrument published the same start record again: recorded once
    assert counts[f'{ns}/gyrostabilizer/params'] == 1
    assert counts[f'{ns}/gyrostabilizer/output'] > 200
    with RosbagsReader(bag) as r:
        assert sum(1 for _ in r.messages()) == sum(counts.values())
