"""The gyrocompass's measured error (core.heading_error) on a known latency and noise, and
on the shared Nathaniel B. Palmer logs (skipped where absent).

Cost: 20 000 samples, two cubic splines and two running statistics: about 0.2 s; the
shared logs' report about 10 s (one identification, one replay of 625 samples).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from gyro_nodes.cli import main
from gyro_nodes.core.errors import ParameterError
from gyro_nodes.core.heading_error import heading_error

REPO = Path(__file__).resolve().parents[1]
NBP = REPO / '..' / 'shared' / 'data' / 'nbp1406'
S330 = NBP / 'NBP1406_s330-2014-08-01'
GYR1 = NBP / 'NBP1406_gyr1-2014-08-01'
DEG = math.pi / 180.0


def _heading(t):
    """A heading swinging 3 deg at 10.7 s and 1 deg at 40 s about 359.5 deg (across 0)."""
    return (
        359.5 * DEG
        + 3.0 * DEG * np.sin(2 * np.pi * t / 10.7)
        + 1.0 * DEG * np.sin(2 * np.pi * t / 40.0 + 1.0)
    )


def _rate(t):
    return 3.0 * DEG * 2 * np.pi / 10.7 * np.cos(
        2 * np.pi * t / 10.7
    ) + 1.0 * DEG * 2 * np.pi / 40.0 * np.cos(2 * np.pi * t / 40.0 + 1.0)


def test_latency_offset_and_noise_are_recovered():
    rng = np.random.default_rng(18)
    tau, offset, sigma = 0.9, 0.1 * DEG, 0.05 * DEG
    tg = np.arange(20_000) * 0.2  # the gyrocompass at 5 Hz
    tr = np.arange(4_000) * 1.0 + 0.37  # the reference at 1 Hz, offset stamps
    noise = rng.normal(0.0, sigma, tg.size)
    hg = np.mod(_heading(tg - tau) + offset + noise, 2 * np.pi)  # wrapped, as sent
    hr = np.mod(_heading(tr), 2 * np.pi)
    he = heading_error(tg, hg, tr, hr)
    inside = (tg >= tr[0]) & (tg <= tr[-1])
    n = int(np.count_nonzero(inside))
    assert he['raw']['samples'] == n
    # the latency: the slope of white noise on the rate has se = sigma / (std(rate)
    # sqrt(n)); 4 se is a 6e-5 chance to fail. The cubic spline of the 1 Hz reference
    # misses the 10.7 s swing by at most (w dt)^4 / 384 of its 3 deg (9e-4 deg), which over
    # the rate's 1.8 deg/s std can move the slope by 5e-4 s: added to the tolerance.
    se = sigma / (np.std(_rate(tg[inside])) * math.sqrt(n))
    assert abs(he['latency_s'] - tau) < 4 * se + 5e-4
    assert he['latency_ci95_low'] < tau < he['latency_ci95_high']
    # corrected (the reference shifted by the latency): the offset and the noise; the std
    # of a Gaussian sample std is std / sqrt(2 n): 4 of them
    cor = he['latency_corrected']
    assert cor['mean'] == pytest.approx(offset, abs=4 * sigma / math.sqrt(n))
    assert cor['std'] == pytest.approx(sigma, rel=4 / math.sqrt(2 * n))
    assert he['raw']['std'] > 5 * cor['std']
    assert he['raw']['std_ci95_low'] < he['raw']['std'] < he['raw']['std_ci95_high']
    assert he['peak_period_s'] == pytest.approx(10.7, rel=0.05)


def test_too_little_overlap_is_refused():
    t = np.arange(10.0)
    with pytest.raises(ParameterError, match='at least 20 are needed'):
        heading_error(t, t * 0.0, t + 100.0, t * 0.0)


def test_shared_logs_report_the_gyrocompass_error(tmp_path, capsys):
    if not (S330.is_file() and GYR1.is_file()):
        pytest.skip(f'{NBP} is absent')
    assert main(['report', str(S330), str(GYR1), '--out', str(tmp_path / 'r'), '--json']) == 0
    rep = json.loads(capsys.readouterr().out)
    rows = {r['name']: r for r in rep['verdict']}
    assert {
        f'{m}/{c}'
        for m, c in (
            ('gyrotachometer', 'error'),
            ('gyrotachometer', 'reading'),
            ('gyrostabilizer', 'alpha'),
            ('gyrostabilizer', 'beta'),
            ('gyropendulum', 'alpha'),
            ('gyropendulum', 'beta'),
            ('gyrocompass', 'deviation'),
            ('gyrocompass', 'gamma'),
        )
    } <= set(rows)
    for name, r in rows.items():
        assert r['predicted'] is not None and r['predicted_low'] < r['predicted'], name
        assert r['std'] is not None, name
    m = rows['measured/gyrocompass/heading_error']
    # the description of these logs: raw std about 0.30 deg; measured here 0.305
    # deg [0.28, 0.338] over the 624 s the two logs share, the gyrocompass 1.17 s
    # [1.08, 1.26] late (the first regression: 0.94 s), 0.146 deg once shifted by it
    assert math.degrees(m['std']) == pytest.approx(0.30, abs=0.02)
    assert math.degrees(m['ci_low']) < 0.30 < math.degrees(m['ci_high'])
    assert 'relative latency 1.17 s [1.08, 1.26]' in m['verdict']
    assert 'corrected for it, std 0.146 deg' in m['verdict']
    note = next(n for n in rep['notes'] if n.startswith('gyrocompass:'))
    assert '0.48 with the roll' in note and "the paper's defaults" in note
    # the logs read as import reads them: the stamps the report's numbers stand on
    assert rep['sensors']['/motion_sensor']['stamps'] == 'receive time minus latency_s 0 s'


def test_the_estimator_keeps_the_measured_channel_live(
    ros_context, events_executor, spin_until, unique_topic
):
    """The error estimator on ``heading/gyrocompass`` and ``heading/reference`` (as the
    motion sensor publishes them): the running std, the latency and the std without it.
    A slow swing (60 s). Cost: 3 000 + 600 messages, about 1 s."""
    from rclpy.node import Node
    from sensor_msgs.msg import Imu

    from gyro_nodes.nodes._common import QOS_DATA
    from gyro_nodes.nodes.error_estimator import ErrorEstimatorNode
    from gyro_nodes.pipeline.heading_error import MEASURED_GYROCOMPASS
    from gyro_nodes.sensors.imu import heading_imu_values
    from gyro_nodes.sensors.reader import HeadingSample
    from msgs_util.cdr import ImuCodec

    ns = f'/{unique_topic}'
    est = ErrorEstimatorNode(context=ros_context, namespace=ns)
    pub_node = Node('heads', context=ros_context, namespace=ns)
    gyro = pub_node.create_publisher(Imu, 'heading/gyrocompass', QOS_DATA)
    ref = pub_node.create_publisher(Imu, 'heading/reference', QOS_DATA)
    for n in (est, pub_node):
        events_executor.add_node(n)
    assert spin_until(
        events_executor,
        lambda: gyro.get_subscription_count() >= 1 and ref.get_subscription_count() >= 1,
        10.0,
    )
    rng = np.random.default_rng(5)
    tau, sigma = 0.5, 0.05 * DEG
    codec = ImuCodec('base_link')

    def heading(t):
        return 90.0 * DEG + 5.0 * DEG * np.sin(2 * np.pi * t / 60.0)

    def msg(t_s, h):
        s = HeadingSample(0, None, math.pi / 2 - h, 0.0, math.nan, 0, 'HE', 'HDT', True)
        return codec.encode(int(round(t_s * 1e9)) + 1_700_000_000 * 10**9, heading_imu_values(s))

    events = [(k * 1.0, ref, heading(k * 1.0)) for k in range(600)]
    events += [(k * 0.2, gyro, heading(k * 0.2 - tau) + rng.normal(0, sigma)) for k in range(3000)]
    events.sort(key=lambda e: e[0])
    for i, (t, pub, h) in enumerate(events):
        pub.publish(msg(t, h))
        if i % 50 == 49:  # the estimator takes each batch in before the next (no loss)
            assert spin_until(events_executor, lambda i=i: est._heading.received > i, 5.0)

    def aligned():
        st = est.heading_status()
        return st is not None and st[4]['samples'] >= 2980

    assert spin_until(events_executor, aligned, 20.0), est.heading_status()
    name, level, message, _, d = est.heading_status()
    assert name == MEASURED_GYROCOMPASS and level == 0
    n = d['samples']
    rate_std = 5.0 * DEG * 2 * np.pi / 60.0 / math.sqrt(2)
    # the slope of white noise on the rate: se = sigma / (rate_std sqrt(n)), 4 of them; the
    # spline of the 1 Hz reference misses the swing by (w dt)^4/384 of 5 deg, 1e-5 deg
    assert d['latency_s'] == pytest.approx(tau, abs=4 * sigma / (rate_std * math.sqrt(n)))
    # the std without the latency: sigma within 4 / sqrt(2 n)
    assert d['corrected_std'] == pytest.approx(sigma, rel=4 / math.sqrt(2 * n))
    assert d['std'] > 2 * d['corrected_std']
    assert d['std_ci95_low'] < d['std'] < d['std_ci95_high']
    assert d['latency_ci95_low'] < tau < d['latency_ci95_high']
    assert f'latency {d["latency_s"]:.3g} s [' in message


def test_a_gyrocompass_late_behind_its_reference_is_still_aligned():
    """The two headings come on two topics, whose callbacks run in no fixed order: a whole
    batch of one topic (here 20 s of it) may be taken in before the other's samples of the
    same span, the gyrocompass's before the first reference too. Each sample is still
    aligned (none counted as unaligned), and a gyrocompass sample waits for a reference
    ``lag_s`` at most. Cost: ~1 ms."""
    from gyro_nodes.pipeline.heading_error import RunningHeadingError

    def yaw(t_s):  # REP-103 yaw of a heading swinging 5 deg at 60 s about 90 deg
        return math.pi / 2 - (90.0 + 5.0 * math.sin(2 * math.pi * t_s / 60.0)) * DEG

    he = RunningHeadingError(lag_s=30.0)
    for batch in range(4):  # batch 0: gyro first; then the references first, as may come
        refs = [(t, t * 10**9) for t in range(batch * 20, batch * 20 + 20)]
        gyros = [(t, round(t * 1e9)) for t in np.arange(100) * 0.2 + batch * 20]
        first, second = (gyros, refs) if batch == 0 else (refs, gyros)
        for t, t_ns in first:
            (he.add_gyro if first is gyros else he.add_reference)(t_ns, yaw(t))
        for t, t_ns in second:
            (he.add_gyro if second is gyros else he.add_reference)(t_ns, yaw(t))
    # every sample aligned but those of the last reference interval (waiting for the next)
    assert he.unaligned == 0
    assert he.summary()['samples'] == 400 - 10
    # with no reference at all, a gyrocompass sample waits lag_s, then is counted
    lone = RunningHeadingError(lag_s=30.0)
    for t in range(40):
        lone.add_gyro(t * 10**9, yaw(t))
    assert lone.unaligned == 40 - 31  # 0..8 s are more than 30 s behind 39 s


def _feed(live, t_gyro_ns, yaw_gyro, t_ref_ns, yaw_ref):
    """Both headings into a live channel in stamp order (the reference first at a tie)."""
    events = [(int(t), 1, float(y)) for t, y in zip(t_ref_ns, yaw_ref, strict=True)]
    events += [(int(t), 2, float(y)) for t, y in zip(t_gyro_ns, yaw_gyro, strict=True)]
    events.sort(key=lambda e: e[:2])
    for t, which, y in events:
        (live.add_reference if which == 1 else live.add_gyro)(t, y)


def test_the_live_channel_gives_the_offline_latency_on_the_shared_logs():
    """The shared logs' two headings through :class:`RunningHeadingError`, as the error
    estimator takes them: the final latency, its interval and the corrected std are those of
    the offline analysis (``gyro-errors report``, :func:`gyrocompass_check`), not the first
    regression's 0.94 s. Cost: reading the logs, 5 600 samples and one fit, about 1 s."""
    if not (S330.is_file() and GYR1.is_file()):
        pytest.skip(f'{NBP} is absent')
    from gyro_nodes.offline.gyrocompass import gyrocompass_check
    from gyro_nodes.offline.nmea_log import read_log_headings, read_logs
    from gyro_nodes.pipeline.heading_error import RunningHeadingError

    headings = read_log_headings(read_logs([S330, GYR1]))
    off = gyrocompass_check(headings)
    live = RunningHeadingError()  # the error estimator's: max_gap_s 5, window_s 600
    _feed(live, *headings['heading/gyrocompass'], *headings['heading/reference'])
    d = live.summary()
    # the same samples: every gyrocompass sample inside the reference (625 s < the one hour
    # the live channel holds)
    assert d['latency_samples'] == off['raw']['samples'] == 3120
    # the same samples through the same code (core.heading_error.heading_latency) on the
    # same arrays agree to the last bit on one machine; between machines the 2-column least
    # squares can differ in its last digits, which moves the iteration's stop by at most one
    # step, below 1e-9 s by its rule (|step| < 1e-9 s): that is the tolerance, and the
    # corrected std, stationary in tau at the least-squares optimum, moves by far less
    assert d['latency_s'] == pytest.approx(off['latency_s'], abs=1e-9)
    assert d['latency_ci95_low'] == pytest.approx(off['latency_ci95_low'], abs=1e-9)
    assert d['latency_ci95_high'] == pytest.approx(off['latency_ci95_high'], abs=1e-9)
    assert d['corrected_std'] == pytest.approx(off['latency_corrected']['std'], rel=1e-9)
    assert d['corr_rate'] == pytest.approx(off['corr_rate'], rel=1e-9)
    # the numbers of docs/sensors.md: 1.17 s [1.08, 1.26], 0.146 deg; the first regression
    # (0.94 s) is 0.23 s short, outside the interval
    assert f'{d["latency_s"]:.3g} [{d["latency_ci95_low"]:.3g}, {d["latency_ci95_high"]:.3g}]' == (
        '1.17 [1.08, 1.26]'
    )
    assert math.degrees(d['corrected_std']) == pytest.approx(0.146, abs=5e-4)
    assert off['latency_first_regression_s'] < d['latency_ci95_low']


def test_the_live_channel_recovers_a_known_latency_within_its_interval():
    """A gyrocompass 0.9 s late behind a 1 Hz reference, the yaw swinging at 10.7 s (the
    shared logs' peak), where a single regression gives ``sin(w tau) / w``, 0.042 s short:
    the live channel's iterated estimate recovers ``tau`` within its interval and within the
    noise's bound; with a shorter ``latency_window_s`` it holds only that much.
    Cost: 6 000 samples, two fits, about 0.1 s."""
    from gyro_nodes.pipeline.heading_error import RunningHeadingError

    rng = np.random.default_rng(1806)
    tau, sigma = 0.9, 0.05 * DEG
    tg = np.arange(5_000) * 0.2  # 1000 s at 5 Hz
    tr = np.arange(1_000) * 1.0 + 0.37
    hg = _heading(tg - tau) + rng.normal(0.0, sigma, tg.size)
    to_ns = 1_700_000_000 * 10**9

    def feed(live):
        _feed(
            live,
            np.round(tg * 1e9) + to_ns,
            np.pi / 2 - hg,
            np.round(tr * 1e9) + to_ns,
            np.pi / 2 - _heading(tr),
        )
        return live.summary()

    d = feed(RunningHeadingError())
    n = d['latency_samples']
    inside = (tg >= tr[0]) & (tg <= tr[-1])
    assert n == np.count_nonzero(inside)
    # as the offline test: se = sigma / (std(rate) sqrt(n)), 4 of them (a 6e-5 chance to
    # fail), plus 5e-4 s for the 1 Hz spline's miss of the 10.7 s swing
    se = sigma / (np.std(_rate(tg[inside])) * math.sqrt(n))
    assert abs(d['latency_s'] - tau) < 4 * se + 5e-4
    first = math.sin(2 * math.pi / 10.7 * tau) / (2 * math.pi / 10.7)
    assert abs(first - tau) > 10 * (4 * se + 5e-4)  # a single regression would fail here
    assert d['latency_ci95_low'] < tau < d['latency_ci95_high']
    assert d['corrected_std'] == pytest.approx(sigma, rel=4 / math.sqrt(2 * n))
    # the last 200 s only: about 1000 gyrocompass samples, the estimate still within its
    # interval (wider: 5 times fewer samples)
    short = feed(RunningHeadingError(latency_window_s=200.0))
    assert 990 <= short['latency_samples'] <= 1001
    assert short['latency_ci95_low'] < tau < short['latency_ci95_high']
    assert short['samples'] == d['samples']  # the running statistics keep the whole run
