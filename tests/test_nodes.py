"""Each node alone: fed known samples, its output equals the science core's.

The nodes are created on the fresh context of the ``ros_context`` fixture and spun by the
``ros_executor`` fixture; tests wait by spinning with a deadline (``spin_until``) and use
topic names under ``unique_topic``.
"""

import json
import math

import numpy as np
import pytest

from gyro_nodes.core import RollGenerator, RollProcess, make_instrument
from gyro_nodes.core.simulate import SampledSimulation
from gyro_nodes.core.stats import ChannelStatistics
from ros_helpers import DIAGNOSTIC_KEYS, param

TIMEOUT = 20.0


# ------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------
def _add(executor, *nodes):
    for node in nodes:
        executor.add_node(node)
    return nodes


class _Tap:
    """A test node: publishers and subscribers on the nodes under test."""

    def __init__(self, context, executor, ns):
        from rclpy.node import Node

        self.node = Node('tap', namespace=ns, context=context)
        executor.add_node(self.node)
        self.got = {}

    def listen(self, msg_type, topic, qos=None):
        from gyro_nodes.nodes._common import QOS_DATA

        self.got[topic] = []
        self.node.create_subscription(msg_type, topic, self.got[topic].append, qos or QOS_DATA)
        return self.got[topic]

    def publisher(self, msg_type, topic, qos=None):
        from gyro_nodes.nodes._common import QOS_DATA

        return self.node.create_publisher(msg_type, topic, qos or QOS_DATA)


def _roll_params_pub(tap, roll, rate_hz, t0_ns=0, epoch=0):
    from std_msgs.msg import String

    from gyro_nodes.nodes._common import QOS_LATCHED, roll_info_json

    pub = tap.publisher(String, 'roll/params', QOS_LATCHED)
    pub.publish(
        String(data=roll_info_json(roll, rate_hz, 1, epoch, t0_ns, 'base', False, '/test'))
    )
    return pub


def _imu_samples(roll, dt, n, seed, t0_ns=1_000_000_000):
    """Stamps (int ns) and (angle or None, rate) of exact roll samples."""
    gen = RollGenerator(roll, dt, np.random.default_rng(seed))
    _, x = gen.next(n)
    stamps = [t0_ns + int(round(k * dt * 1e9)) for k in range(n)]
    if roll.form == 'rate':
        return stamps, [None] * n, x[:, 0].tolist()
    return stamps, x[:, 0].tolist(), x[:, 1].tolist()


def _decoded_angle(angle):
    """The angle as the node reads it back from the quaternion of msgs_util.roll_to_imu."""
    from msgs_util.convert import euler_angle

    return euler_angle((math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2)), 'x')


# ------------------------------------------------------------------------------------------
# roll generator
# ------------------------------------------------------------------------------------------
@pytest.mark.numerics
@pytest.mark.parametrize('form', ['angle', 'rate', 'harmonic'])
def test_roll_generator_matches_core(ros_context, ros_executor, spin_until, unique_topic, form):
    from sensor_msgs.msg import Imu
    from std_msgs.msg import String

    from gyro_nodes.nodes._common import QOS_LATCHED, parse_roll_info
    from gyro_nodes.nodes.roll_generator import RollGeneratorNode
    from msgs_util.convert import euler_angle, stamp_to_ns

    params = {'form': form, 'rate_hz': 50.0, 'seed': 7, 'realtime': False, 'frame_id': 'deck'}
    if form == 'rate':
        params.update(variance=22.1e-4, lam=0.8)
    gen = RollGeneratorNode(
        context=ros_context,
        namespace=unique_topic,
        autostart=False,
        parameter_overrides=[param(k, v) for k, v in params.items()],
    )
    tap = _Tap(ros_context, ros_executor, unique_topic)
    _add(ros_executor, gen)
    got = tap.listen(Imu, 'roll/imu')
    assert spin_until(ros_executor, lambda: gen._pub.get_subscription_count() > 0, TIMEOUT)
    n = 200
    assert gen.publish_next(n) == n
    assert spin_until(ros_executor, lambda: len(got) == n, TIMEOUT), f'{len(got)} of {n}'
    # roll/params is latched: a subscriber created afterwards still gets it
    params_got = tap.listen(String, 'roll/params', QOS_LATCHED)
    assert spin_until(ros_executor, lambda: params_got, TIMEOUT), 'no roll/params'
    info = parse_roll_info(params_got[-1].data)
    rec = json.loads(params_got[-1].data)
    assert rec['seed'] == 7 and rec['epoch'] == 0 and rec['dt_s'] == 0.02
    expected_roll = RollProcess.from_params(
        form=form, **({'variance': 22.1e-4, 'lam': 0.8} if form == 'rate' else {})
    )
    assert info.roll == expected_roll
    _, x = RollGenerator(expected_roll, 0.02, np.random.default_rng(7)).next(n)
    stamps = np.array([stamp_to_ns(m.header.stamp) for m in got])
    assert np.all(stamps - stamps[0] == np.arange(n) * 20_000_000)
    assert stamps[0] == rec['t0_ns']
    rate = np.array([m.angular_velocity.x for m in got])
    assert all(m.header.frame_id == 'deck' for m in got)
    assert all(m.linear_acceleration_covariance[0] == -1.0 for m in got)
    if form == 'rate':
        assert all(m.orientation_covariance[0] == -1.0 for m in got)
        np.testing.assert_allclose(rate, x[:, 0], rtol=0, atol=1e-12)
    else:
        assert all(m.orientation_covariance[0] != -1.0 for m in got)
        q = np.array(
            [[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w] for m in got]
        )
        np.testing.assert_allclose(euler_angle(q, 'x'), x[:, 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(rate, x[:, 1], rtol=0, atol=1e-12)


def test_roll_generator_publishes_clock(ros_context, ros_executor, spin_until, unique_topic):
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu

    from gyro_nodes.nodes._common import QOS_CLOCK
    from gyro_nodes.nodes.roll_generator import RollGeneratorNode
    from msgs_util.convert import stamp_to_ns

    gen = RollGeneratorNode(
        context=ros_context,
        namespace=unique_topic,
        autostart=False,
        parameter_overrides=[
            param('realtime', False),
            param('publish_clock', True),
            param('rate_hz', 100.0),
            param('clock_hz', 10.0),
        ],
    )
    tap = _Tap(ros_context, ros_executor, unique_topic)
    _add(ros_executor, gen)
    imu = tap.listen(Imu, 'roll/imu')
    clock = tap.listen(Clock, '/clock', QOS_CLOCK)
    assert spin_until(
        ros_executor,
        lambda: (
            gen._clock_pub.get_subscription_count() > 0 and gen._pub.get_subscription_count() > 0
        ),
        TIMEOUT,
    )
    for _ in range(10):  # one clock per 10 samples; best effort, depth 1
        gen.publish_next(10)
        assert spin_until(ros_executor, lambda: len(imu) % 10 == 0 and clock, TIMEOUT)
    assert spin_until(ros_executor, lambda: len(imu) == 100, TIMEOUT)
    stamps = [stamp_to_ns(m.header.stamp) for m in imu]
    ticks = [stamp_to_ns(c.clock) for c in clock]
    assert ticks == sorted(ticks) and set(ticks) <= set(stamps[::10])
    assert ticks[-1] == stamps[90]


def test_roll_generator_realtime(ros_context, ros_executor, spin_until, unique_topic):
    from sensor_msgs.msg import Imu

    from gyro_nodes.nodes.roll_generator import RollGeneratorNode
    from msgs_util.convert import stamp_to_ns

    gen = RollGeneratorNode(
        context=ros_context,
        namespace=unique_topic,
        parameter_overrides=[param('rate_hz', 200.0), param('seed', 3)],
    )
    tap = _Tap(ros_context, ros_executor, unique_topic)
    got = tap.listen(Imu, 'roll/imu')
    _add(ros_executor, gen)
    assert spin_until(ros_executor, lambda: len(got) >= 100, TIMEOUT)
    stamps = np.array([stamp_to_ns(m.header.stamp) for m in got])
    assert np.all(np.diff(stamps) == 5_000_000)
    now = gen.get_clock().now().nanoseconds
    assert 0 <= now - stamps[-1] < 2e9  # stamps on the node clock, in real time


def test_roll_generator_follows_sim_time(ros_context, ros_executor, spin_until, unique_topic):
    """``realtime: true`` with ``use_sim_time``: samples are due on ``/clock``."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu

    from gyro_nodes.nodes._common import QOS_CLOCK
    from gyro_nodes.nodes.roll_generator import RollGeneratorNode
    from msgs_util.convert import ns_to_stamp, stamp_to_ns

    gen = RollGeneratorNode(
        context=ros_context,
        namespace=unique_topic,
        parameter_overrides=[param('use_sim_time', True), param('rate_hz', 10.0)],
    )
    tap = _Tap(ros_context, ros_executor, unique_topic)
    got = tap.listen(Imu, 'roll/imu')
    clock = tap.publisher(Clock, '/clock', QOS_CLOCK)
    _add(ros_executor, gen)
    assert spin_until(ros_executor, lambda: clock.get_subscription_count() > 0, TIMEOUT)
    for t_s in (100, 101, 102):
        clock.publish(Clock(clock=ns_to_stamp(t_s * 10**9)))
        want = (t_s - 100) * 10 + 1
        assert spin_until(ros_executor, lambda w=want: len(got) >= w, TIMEOUT), (t_s, len(got))
    stamps = [stamp_to_ns(m.header.stamp) for m in got]
    assert stamps == [100 * 10**9 + k * 10**8 for k in range(21)]


def test_roll_generator_parameter_change_starts_a_stream(
    ros_context, ros_executor, spin_until, unique_topic
):
    from std_msgs.msg import String

    from gyro_nodes.nodes._common import QOS_LATCHED
    from gyro_nodes.nodes.roll_generator import RollGeneratorNode

    gen = RollGeneratorNode(
        context=ros_context,
        namespace=unique_topic,
        autostart=False,
        parameter_overrides=[param('realtime', False)],
    )
    tap = _Tap(ros_context, ros_executor, unique_topic)
    _add(ros_executor, gen)
    got = tap.listen(String, 'roll/params', QOS_LATCHED)
    gen.publish_next(5)
    assert spin_until(ros_executor, lambda: got, TIMEOUT)
    res = gen.set_parameters([param('lam', 0.7)])[0]
    assert res.successful, res.reason
    assert math.isnan(gen.get_parameter('nu').value)  # the alternative is no longer given
    gen.publish_next(5)
    assert spin_until(ros_executor, lambda: len(got) >= 2, TIMEOUT)
    rec = json.loads(got[-1].data)
    assert (
        rec['epoch'] == 1
        and rec['lam'] == 0.7
        and rec['nu'] == pytest.approx(math.hypot(0.7, 0.1))
    )
    first = json.loads(got[0].data)
    assert rec['t0_ns'] == first['t0_ns'] + 5 * 10_000_000  # the grid goes on


# ------------------------------------------------------------------------------------------
# instruments
# ------------------------------------------------------------------------------------------
CASES = [
    ('gyrotachometer', 'angle'),
    ('gyrostabilizer', 'angle'),
    ('gyropendulum', 'angle'),
    ('gyrocompass', 'angle'),
    ('gyrotachometer', 'rate'),
    ('gyrostabilizer', 'harmonic'),
]


def _instrument_rig(ros_context, ros_executor, spin_until, ns, model, params=None):
    from sensor_msgs.msg import Imu, JointState

    from gyro_nodes.nodes.instrument import InstrumentNode

    node = InstrumentNode(
        model,
        context=ros_context,
        namespace=ns,
        parameter_overrides=[param(k, v) for k, v in (params or {}).items()],
    )
    tap = _Tap(ros_context, ros_executor, ns)
    _add(ros_executor, node)
    out = tap.listen(JointState, f'{model}/output')
    imu = tap.listen(Imu, f'{model}/imu') if model == 'gyrotachometer' else None
    pub = tap.publisher(Imu, 'roll/imu')
    assert spin_until(
        ros_executor,
        lambda: pub.get_subscription_count() > 0 and node._out.get_subscription_count() > 0,
        TIMEOUT,
    )
    return node, tap, pub, out, imu


def _publish_samples(pub, stamps, angles, rates, frame='base'):
    from msgs_util.convert import roll_to_imu

    for t, a, r in zip(stamps, angles, rates, strict=True):
        pub.publish(roll_to_imu(t, a, r, frame))


def _values(out):
    return np.array([list(m.position) for m in out])


@pytest.mark.numerics
@pytest.mark.parametrize('model,form', CASES)
def test_instrument_matches_core(ros_context, ros_executor, spin_until, unique_topic, model, form):
    from msgs_util.convert import stamp_to_ns

    roll = RollProcess.from_params(
        form=form, **({'variance': 22.1e-4, 'lam': 0.8} if form == 'rate' else {})
    )
    rate_hz = 50.0
    dt = 1.0 / rate_hz
    node, tap, pub, out, imu = _instrument_rig(
        ros_context, ros_executor, spin_until, unique_topic, model
    )
    _roll_params_pub(tap, roll, rate_hz)
    assert spin_until(ros_executor, lambda: node.roll_info is not None, TIMEOUT)
    n = 300
    stamps, angles, rates = _imu_samples(roll, dt, n, seed=11)
    _publish_samples(pub, stamps, angles, rates)
    assert spin_until(ros_executor, lambda: len(out) == n, TIMEOUT), f'{len(out)} of {n}'
    base = 'rate' if form == 'rate' else 'angle'
    sim = SampledSimulation(make_instrument(model), dt, base=base, roll=roll)
    if base == 'rate':
        expected = np.vstack([sim.process([r]) for r in rates])
    else:
        expected = np.vstack(
            [sim.process([_decoded_angle(a)], [r]) for a, r in zip(angles, rates, strict=True)]
        )
    assert [list(m.name) for m in out] == [list(node.channels)] * n
    assert [stamp_to_ns(m.header.stamp) for m in out] == stamps
    assert all(m.header.frame_id == 'base' and not m.velocity for m in out)
    np.testing.assert_allclose(_values(out), expected, rtol=0, atol=1e-12)
    if model == 'gyrotachometer':
        assert spin_until(ros_executor, lambda: len(imu) == n, TIMEOUT)
        reading = np.array([m.angular_velocity.x for m in imu])
        np.testing.assert_allclose(reading, expected[:, 1], rtol=0, atol=1e-12)
        assert all(
            m.orientation_covariance[0] == -1.0 and m.linear_acceleration_covariance[0] == -1.0
            for m in imu
        )
    assert node.counts['processed'] == n and node.counts['restarts'] == 0


@pytest.mark.numerics
def test_instrument_without_roll_params_takes_the_step_from_stamps(
    ros_context, ros_executor, spin_until, unique_topic
):
    roll = RollProcess.from_params(form='angle')
    node, tap, pub, out, _ = _instrument_rig(
        ros_context, ros_executor, spin_until, unique_topic, 'gyrostabilizer'
    )
    stamps, angles, rates = _imu_samples(roll, 0.04, 100, seed=5)
    _publish_samples(pub, stamps, angles, rates)
    assert spin_until(ros_executor, lambda: len(out) == 100, TIMEOUT)
    sim = SampledSimulation(make_instrument('gyrostabilizer'), 0.04, base='angle')
    expected = np.vstack([sim.process([_decoded_angle(a)], [r]) for a, r in zip(angles, rates)])
    np.testing.assert_allclose(_values(out), expected, rtol=0, atol=1e-12)


@pytest.mark.numerics
def test_instrument_counts_and_skips_bad_samples(
    ros_context, ros_executor, spin_until, unique_topic
):
    roll = RollProcess.from_params(form='angle')
    dt = 0.02
    node, tap, pub, out, _ = _instrument_rig(
        ros_context, ros_executor, spin_until, unique_topic, 'gyropendulum', {'max_gap_s': 0.5}
    )
    _roll_params_pub(tap, roll, 1 / dt)
    assert spin_until(ros_executor, lambda: node.roll_info is not None, TIMEOUT)
    stamps, angles, rates = _imu_samples(roll, dt, 120, seed=2)
    # runs of good samples: 0..39, 40..79 after a gap (stamps +10 s), 80..119 after a lost
    # sample (one step of 2 dt, below the gap limit: the simulator restarts there)
    stamps = (
        stamps[:40]
        + [t + 10_000_000_000 for t in stamps[40:80]]
        + [t + 10_000_000_000 + int(dt * 1e9) for t in stamps[80:]]
    )
    seq = []
    for i in range(120):
        seq.append((stamps[i], angles[i], rates[i]))
        if i == 10:
            seq.append((stamps[i] + 1000, math.nan, rates[i]))  # non-finite angle
            seq.append((stamps[i] + 2000, angles[i], math.inf))  # non-finite rate
        if i == 20:
            seq.append((stamps[i], angles[i], rates[i]))  # duplicate stamp
            seq.append((stamps[i] - 5_000_000, angles[i], rates[i]))  # out of order
    # the first sample after the gap is skipped too (it only restarts the instrument)
    _publish_samples(pub, *zip(*seq))
    assert spin_until(ros_executor, lambda: len(out) == 119, TIMEOUT), len(out)
    c = node.counts
    assert (c['nonfinite'], c['duplicate'], c['out_of_order'], c['gap'], c['missed']) == (
        2,
        1,
        1,
        1,
        1,
    )
    inst = make_instrument('gyropendulum')
    expected = []
    for run in (range(0, 40), range(41, 80), range(80, 120)):
        sim = SampledSimulation(inst, dt, base='angle', roll=roll)
        expected += [sim.process([_decoded_angle(angles[i])], [rates[i]])[0] for i in run]
    np.testing.assert_allclose(_values(out), np.array(expected), rtol=0, atol=1e-12)
    assert np.isfinite(_values(out)).all()
    # still alive: one more good sample is processed
    _publish_samples(pub, [stamps[-1] + int(dt * 1e9)], [angles[-1]], [rates[-1]])
    assert spin_until(ros_executor, lambda: len(out) == 120, TIMEOUT)


def test_instrument_refuses_rate_form_for_an_angle_driven_model(
    ros_context, ros_executor, spin_until, unique_topic
):
    roll = RollProcess.from_params(form='rate')
    node, tap, pub, out, _ = _instrument_rig(
        ros_context, ros_executor, spin_until, unique_topic, 'gyrostabilizer'
    )
    _roll_params_pub(tap, roll, 50.0)
    assert spin_until(ros_executor, lambda: node.roll_info is not None, TIMEOUT)
    stamps, angles, rates = _imu_samples(roll, 0.02, 20, seed=1)
    _publish_samples(pub, stamps, angles, rates)
    assert spin_until(ros_executor, lambda: node.counts['unsupported'] == 20, TIMEOUT)
    assert not out and 'angle' in node.unsupported_reason


@pytest.mark.numerics
def test_angle_from_quaternion_matches_msgs_util():
    from gyro_nodes.nodes.instrument import _ANGLES
    from msgs_util.convert import euler_angle

    rng = np.random.default_rng(0)
    for axis, angle in _ANGLES.items():
        for q in rng.normal(size=(200, 4)):
            assert angle(*q) == pytest.approx(euler_angle(q, axis), abs=1e-15), axis


# ------------------------------------------------------------------------------------------
# error estimator
# ------------------------------------------------------------------------------------------
def _estimator_rig(ros_context, ros_executor, spin_until, ns, params=None, instrument=True):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from gyro_nodes.nodes.error_estimator import ErrorEstimatorNode
    from gyro_nodes.nodes.instrument import InstrumentNode

    nodes = []
    if instrument:  # supplies the model and parameters; the test feeds its output topic
        nodes.append(InstrumentNode('gyrostabilizer', context=ros_context, namespace=ns))
    p = {'inputs': ['gyrostabilizer/output'], 'publish_hz': 20.0}
    p.update(params or {})
    est = ErrorEstimatorNode(
        context=ros_context, namespace=ns, parameter_overrides=[param(k, v) for k, v in p.items()]
    )
    _add(ros_executor, est, *nodes)
    tap = _Tap(ros_context, ros_executor, ns)
    diag = tap.listen(DiagnosticArray, '/diagnostics', 10)
    pub = tap.publisher(JointState, 'gyrostabilizer/output')
    assert spin_until(ros_executor, lambda: pub.get_subscription_count() > 0, TIMEOUT)
    return est, tap, pub, diag


def _joint_states(pub, stamps, values, names=('alpha', 'beta')):
    from msgs_util.convert import arrays_to_joint_state

    for t, v in zip(stamps, values, strict=True):
        pub.publish(arrays_to_joint_state(t, list(names), v))


def _status(diag, name):
    for arr in reversed(diag):
        for st in arr.status:
            if st.name.endswith(name):
                return st, {kv.key: kv.value for kv in st.values}
    return None, None


@pytest.mark.numerics
def test_estimator_statistics_equal_the_core(ros_context, ros_executor, spin_until, unique_topic):
    """Known samples with bad ones among them: the statistics are those of the good ones."""
    roll = RollProcess.from_params(form='angle')
    est, tap, pub, diag = _estimator_rig(ros_context, ros_executor, spin_until, unique_topic)
    _roll_params_pub(tap, roll, 20.0)
    inp = est.inputs['gyrostabilizer/output']
    assert spin_until(ros_executor, lambda: inp.theory, TIMEOUT), 'no theory'
    rng = np.random.default_rng(4)
    n = 400
    good_t = [10**9 + k * 50_000_000 for k in range(n)]
    good_t = good_t[:200] + [t + 5 * 10**9 for t in good_t[200:]]  # a gap at 200
    good_v = rng.normal(size=(n, 2)) * [1e-3, 0.3]
    seq_t, seq_v = [], []
    for i in range(n):
        seq_t.append(good_t[i])
        seq_v.append(good_v[i])
        if i == 50:
            seq_t += [good_t[i] + 1, good_t[i] + 2, good_t[i], good_t[i] - 10]
            seq_v += [[math.nan, 0.0], [0.0, math.inf], good_v[i], good_v[i]]
    _joint_states(pub, seq_t, seq_v)
    _joint_states(pub, [good_t[-1] + 1000], [[0.0]], names=('alpha',))  # wrong names
    assert spin_until(ros_executor, lambda: inp.counts['received'] == len(seq_t) + 1, TIMEOUT)
    assert (
        inp.counts['nonfinite'],
        inp.counts['duplicate'],
        inp.counts['out_of_order'],
        inp.counts['gap'],
        inp.counts['malformed'],
    ) == (2, 1, 1, 1, 1)
    assert inp.rejected == 6 and inp.restarts == 1
    keep = [i for i in range(n) if i != 200]  # the gap sample: not a statistic
    th = inp.theory
    for j, ch in enumerate(('alpha', 'beta')):
        ref = ChannelStatistics(600.0, batch_s=th[ch]['batch_s'], dt_s=0.05)
        for i in keep:
            ref.update((good_t[i] - good_t[0]) * 1e-9, float(good_v[i, j]))
        want = ref.summary()
        got = est.summaries()[f'gyrostabilizer/{ch}']
        assert got['samples'] == want['samples'] == n - 1
        # equal to rounding: summary() (called by the node's timer) closes Welford leaves
        assert got['mean'] == pytest.approx(want['mean'], rel=1e-12, abs=1e-18)
        assert got['variance'] == pytest.approx(want['variance'], rel=1e-12)
        assert got['rejected'] == 6
    assert spin_until(
        ros_executor,
        lambda: (
            _status(diag, 'gyrostabilizer/alpha')[0] is not None
            and _status(diag, 'alpha')[1]['samples'] == str(n - 1)
        ),
        TIMEOUT,
    )


@pytest.mark.numerics
def test_estimator_theory_follows_the_instrument(
    ros_context, ros_executor, spin_until, unique_topic
):
    from gyro_nodes.core import stationary_stats

    roll = RollProcess.from_params(form='angle')
    est, tap, pub, diag = _estimator_rig(ros_context, ros_executor, spin_until, unique_topic)
    _roll_params_pub(tap, roll, 20.0)
    inp = est.inputs['gyrostabilizer/output']
    assert spin_until(ros_executor, lambda: inp.theory, TIMEOUT)
    want = stationary_stats(roll, make_instrument('gyrostabilizer'))
    assert inp.theory['alpha']['variance'] == pytest.approx(want['alpha']['variance'], rel=1e-12)
    inst_node = next(n for n in ros_executor.get_nodes() if n.get_name() == 'gyrostabilizer')
    assert inst_node.set_parameters([param('A', 60.0)])[0].successful
    want = stationary_stats(roll, make_instrument('gyrostabilizer', {'A': 60.0}))
    assert spin_until(ros_executor, lambda: inp.values['A'] == 60.0, TIMEOUT)
    assert inp.theory['alpha']['variance'] == pytest.approx(want['alpha']['variance'], rel=1e-12)
    # a new roll: the theory follows it too
    roll2 = RollProcess.from_params(form='angle', variance=0.05)
    _roll_params_pub(tap, roll2, 20.0, epoch=1)
    want = stationary_stats(roll2, make_instrument('gyrostabilizer', {'A': 60.0}))
    assert spin_until(
        ros_executor,
        lambda: (
            inp.theory['alpha']['variance'] == pytest.approx(want['alpha']['variance'], rel=1e-12)
        ),
        TIMEOUT,
    )


def test_estimator_diagnostics_keys_and_levels(
    ros_context, ros_executor, spin_until, unique_topic
):
    from diagnostic_msgs.msg import DiagnosticStatus
    from std_msgs.msg import Float64MultiArray

    from gyro_nodes.nodes.error_estimator import STAT_FIELDS

    roll = RollProcess.from_params(form='angle')
    est, tap, pub, diag = _estimator_rig(ros_context, ros_executor, spin_until, unique_topic)
    plot = tap.listen(Float64MultiArray, 'estimator/gyrostabilizer/alpha', 10)
    _roll_params_pub(tap, roll, 20.0)
    inp = est.inputs['gyrostabilizer/output']
    assert spin_until(ros_executor, lambda: inp.theory, TIMEOUT)
    st, kv = None, None
    assert spin_until(ros_executor, lambda: _status(diag, 'alpha')[0] is not None, TIMEOUT)
    st, kv = _status(diag, 'gyrostabilizer/alpha')
    assert st.level == DiagnosticStatus.STALE and kv['samples'] == '0'
    rng = np.random.default_rng(1)
    t = [10**9 + k * 50_000_000 for k in range(100)]
    _joint_states(pub, t, rng.normal(size=(100, 2)) * [1e-3, 0.3])
    assert spin_until(ros_executor, lambda: inp.counts['ok'] == 100, TIMEOUT)
    diag.clear()

    def counted_all():
        # a status built before the 100th sample may still be in flight after the clear
        kv_now = _status(diag, 'gyrostabilizer/alpha')[1]
        return kv_now is not None and kv_now.get('samples') == '100'

    assert spin_until(ros_executor, counted_all, TIMEOUT)
    st, kv = _status(diag, 'gyrostabilizer/alpha')
    assert DIAGNOSTIC_KEYS <= set(kv)
    assert st.level == DiagnosticStatus.OK, st.message
    assert float(kv['theory_std']) == pytest.approx(7.664e-4, rel=1e-3)
    assert kv['samples'] == '100'
    assert spin_until(ros_executor, lambda: plot, TIMEOUT)
    assert plot[-1].layout.dim[0].label.split(',') == list(STAT_FIELDS)
    assert len(plot[-1].data) == len(STAT_FIELDS)
    # tiny limits: ERROR for alpha, WARN for beta
    res = est.set_parameters(
        [
            param(
                'limits',
                ['*/alpha: error_std=1e-9', 'gyrostabilizer/beta: warn_std=1e-9, error_std=10.0'],
            )
        ]
    )[0]
    assert res.successful, res.reason
    diag.clear()
    assert spin_until(ros_executor, lambda: _status(diag, 'beta')[0] is not None, TIMEOUT)
    assert _status(diag, 'gyrostabilizer/alpha')[0].level == DiagnosticStatus.ERROR
    st, kv = _status(diag, 'gyrostabilizer/beta')
    assert st.level == DiagnosticStatus.WARN and 'warn_std' in st.message
    assert float(kv['warn_std']) == 1e-9


@pytest.mark.numerics
def test_a_long_hold_is_handed_on_in_slices_in_stamp_order(
    ros_context, ros_executor, spin_until, unique_topic, monkeypatch
):
    # 5000 samples wait for a theory; when it comes, no callback hands on more than a slice
    # (the executor is not stalled for the whole backlog), samples that arrive meanwhile
    # queue behind the held ones, and the statistics are those of every sample in order
    from gyro_nodes.nodes import error_estimator as ee

    # the samples wait for the theory however long sending them takes (a loaded machine
    # took more than the estimator's 10 s before it hands them on without one)
    monkeypatch.setattr(ee, '_THEORY_WAIT_S', math.inf)

    roll = RollProcess.from_params(form='angle')
    est, tap, pub, diag = _estimator_rig(ros_context, ros_executor, spin_until, unique_topic)
    inp = est.inputs['gyrostabilizer/output']
    rng = np.random.default_rng(9)
    n, extra = 5000, 300
    t = [10**9 + k * 50_000_000 for k in range(n + extra)]
    v = rng.normal(size=(n + extra, 2))
    for k in range(0, n, 500):  # the input queue keeps 1000 messages
        _joint_states(pub, t[k : k + 500], v[k : k + 500])
        assert spin_until(ros_executor, lambda k=k: inp.held == k + 500, TIMEOUT)
    calls = []
    process = inp.pipe.process_sample
    inp.pipe.process_sample = lambda *a: (calls.append(len(calls)), process(*a))[1]
    sliced = []
    drain = inp._drain
    inp._drain = lambda limit: (sliced.append(limit), drain(limit))[1]
    _roll_params_pub(tap, roll, 20.0)
    assert spin_until(ros_executor, lambda: inp.theory, TIMEOUT)
    _joint_states(pub, t[n:], v[n:])
    assert spin_until(ros_executor, lambda: inp.counts['ok'] == n + extra, TIMEOUT)
    assert inp.held == 0 and len(calls) == n + extra
    assert max(sliced) <= ee._RELEASE_PER_CALL and len(sliced) >= 2
    got = est.summaries()['gyrostabilizer/beta']
    assert got['samples'] == n + extra
    assert got['variance'] == pytest.approx(np.var(v[:, 1], ddof=1), rel=1e-9)


@pytest.mark.numerics
def test_estimator_keeps_the_samples_before_its_theory(
    ros_context, ros_executor, spin_until, unique_topic, monkeypatch
):
    from gyro_nodes.nodes import error_estimator as ee

    monkeypatch.setattr(ee, '_THEORY_WAIT_S', math.inf)  # held until the theory, however late
    roll = RollProcess.from_params(form='angle')
    est, tap, pub, diag = _estimator_rig(ros_context, ros_executor, spin_until, unique_topic)
    inp = est.inputs['gyrostabilizer/output']
    rng = np.random.default_rng(8)
    t = [10**9 + k * 50_000_000 for k in range(300)]
    v = rng.normal(size=(300, 2))
    _joint_states(pub, t[:150], v[:150])  # no roll/params yet: no theory
    assert spin_until(ros_executor, lambda: inp.held == 150, TIMEOUT)
    assert not inp.theory and inp.counts['ok'] == 0
    _roll_params_pub(tap, roll, 20.0)
    assert spin_until(ros_executor, lambda: inp.theory, TIMEOUT)
    assert inp.held == 0 and inp.counts['ok'] == 150
    _joint_states(pub, t[150:], v[150:])
    assert spin_until(ros_executor, lambda: inp.counts['ok'] == 300, TIMEOUT)
    got = est.summaries()['gyrostabilizer/beta']
    assert got['samples'] == 300
    assert got['variance'] == pytest.approx(np.var(v[:, 1], ddof=1), rel=1e-9)
    assert got['batch_s'] == pytest.approx(inp.theory['beta']['batch_s'])
