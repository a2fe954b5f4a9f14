"""A channel the roll's sampling does not resolve is marked beside its std.

An instrument driven by the roll's samples (the nodes, the replay) sees the roll
reconstructed between them; the gyrotachometer (natural frequency 119 rad/s) under an
angle-form roll sampled at 10 Hz gives an error of 0.68 of the continuous theory's std.
:func:`gyro_nodes.core.simulate.sampling_check` says so from the exact variance of the
sampled path, the estimator puts it on ``/diagnostics`` (WARN, ``sampled_theory_std``,
``sampling_note``), and the replay's table, the report page and the fleet table show it.
"""

import math

import pytest

from gyro_nodes.cli import main as cli_main
from gyro_nodes.core.instruments import make_instrument
from gyro_nodes.core.roll import RollProcess
from gyro_nodes.core.simulate import SAMPLING_TOLERANCE, sampled_path_variance, sampling_check
from gyro_nodes.core.theory import stationary_stats
from gyro_nodes.offline.records import write_roll_bag
from gyro_nodes.offline.replay import replay_bag
from gyro_nodes.pipeline.channels import channel_theory

ANGLE = RollProcess.from_params(form='angle', variance=0.02, mu=0.1, lam=0.8)
RIVKIN = RollProcess.from_params(form='rate', variance=22.1e-4, mu=0.1, lam=0.8)
#: z of the two-sided 99.9 % and 95 % normal intervals: a single-seed interval is held at
#: 99.9 % (its 95 % half-width widened by 3.29 / 1.96), as elsewhere in the suite
Z999, Z95 = 3.290526731491926, 1.959963984540054


def _theory_std(roll, inst):
    st = stationary_stats(roll, inst)
    return {ch: st[ch].get('std') for ch in inst.channels}


def test_sampling_check_is_the_sampled_path_against_theory():
    inst = make_instrument('gyrotachometer')
    th = _theory_std(ANGLE, inst)
    got = sampling_check(ANGLE, inst, 0.1, th)
    sp = sampled_path_variance(ANGLE, inst, 0.1)
    assert set(got) == {'error', 'reading'}
    for ch in got:
        assert got[ch]['sampled_std'] == sp[ch]['std']
        assert got[ch]['ratio'] == sp[ch]['std'] / th[ch]
    assert got['error']['ratio'] == pytest.approx(0.6756, abs=1e-4)
    assert not got['error']['resolved'] and got['error']['needed_hz'] == 40.0
    assert got['reading']['resolved'] and got['reading']['needed_hz'] is None
    # needed_hz is the first doubling within the tolerance: 40 Hz is, 20 Hz is not
    at = {hz: sampling_check(ANGLE, inst, 1.0 / hz, th)['error'] for hz in (20.0, 40.0)}
    assert not at[20.0]['resolved'] and abs(at[20.0]['ratio'] - 1) > SAMPLING_TOLERANCE
    assert at[40.0]['resolved']
    # Rivkin's rate-form roll at the demo's 20 Hz: 0.3 %, resolved
    rv = sampling_check(RIVKIN, inst, 0.05, _theory_std(RIVKIN, inst))
    assert rv['error']['resolved'] and rv['error']['ratio'] == pytest.approx(1.0032, abs=1e-4)


def test_a_channel_without_a_std_is_left_out():
    inst = make_instrument('gyrocompass')
    got = sampling_check(ANGLE, inst, 0.1, _theory_std(ANGLE, inst))
    assert set(got) == {'gamma'}  # the deviation has only its mean (product forcing)
    with pytest.raises(Exception, match='irregular roll'):
        sampling_check(
            RollProcess.from_params(form='harmonic', amplitude=0.1, omega=0.8), inst, 0.1, {}
        )


def test_channel_theory_says_it_only_where_the_sampling_is_too_slow():
    inst = make_instrument('gyrotachometer')
    plain = channel_theory(ANGLE, inst)
    assert 'sampled_std' not in plain['error']
    th = channel_theory(ANGLE, inst, dt_s=0.1)
    note = th['error']['sampling_note']
    assert note == (
        'sampled at 10 Hz the output has std 0.004559, -32.4 % from the theory: '
        'the sampling does not resolve this channel (sample at 40 Hz or faster '
        'for 1 %)'
    )
    assert th['reading']['sampling_note'] == '' and th['reading']['sampled_std'] > 0
    assert channel_theory(ANGLE, inst, dt_s=1 / 40)['error']['sampling_note'] == ''


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('sampling')
    out = {}
    for hz, duration in ((10.0, 2400.0), (40.0, 600.0)):  # 24 000 samples each
        path = d / f'roll_{hz:g}hz'
        write_roll_bag(path, ANGLE, hz, duration, seed=11, namespace='/ship')
        out[hz] = path
    return out


def _interval_999(d):
    """The 99.9 % variance interval from the reported 95 % one (the batch interval
    ``s2 / (1 +- t r)`` of core/stats.py, ``t`` scaled by Z999 / Z95)."""
    s2, lo = d['variance'], d['ci95_variance_low']
    w = (s2 / lo - 1.0) * Z999 / Z95
    return s2 / (1.0 + w), s2 / (1.0 - w)


def test_the_replay_measures_the_sampled_path_and_says_so(bags, tmp_path, capsys):
    res = replay_bag(bags[10.0], tmp_path / 'out10', models=['gyrotachometer'])
    d = res.summaries['ship/gyrotachometer/error']
    inst = make_instrument('gyrotachometer')
    want = sampling_check(ANGLE, inst, 0.1, _theory_std(ANGLE, inst))['error']
    assert d['sampled_theory_std'] == want['sampled_std']
    assert d['level'] == 1 and d['sampling_note'] in d['message']
    # the statistics estimate the sampled path: its theory inside the 99.9 % interval of
    # this one seed (24 batches), the continuous theory far outside it
    lo, hi = _interval_999(d)
    assert lo < d['sampled_theory_std'] ** 2 < hi
    assert not lo < d['theory_std'] ** 2 < hi
    reading = res.summaries['ship/gyrotachometer/reading']
    assert reading['sampling_note'] == '' and 'sampling' not in reading['message']
    # the table marks it
    assert (
        cli_main(
            [
                'replay',
                str(bags[10.0]),
                '--out',
                str(tmp_path / 'cli10'),
                '--models',
                'gyrotachometer',
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    row = next(ln for ln in text.splitlines() if ln.startswith('ship/gyrotachometer/error'))
    assert f' {d["std_ratio"]:.3g} * ' in row
    assert f'  ship/gyrotachometer/error: {d["sampling_note"]}' in text
    # sampled fast enough: no mark
    fast = replay_bag(bags[40.0], tmp_path / 'out40', models=['gyrotachometer'])
    e = fast.summaries['ship/gyrotachometer/error']
    assert e['sampling_note'] == '' and 'sampling' not in e['message']
    assert math.isclose(e['sampled_theory_std'], e['theory_std'], rel_tol=SAMPLING_TOLERANCE)


@pytest.mark.numerics
def test_the_sampled_path_of_a_derived_rate_is_what_the_pipeline_gives():
    """An input without its rate: the instruments derive it from the angles
    (pipeline/instrument.py), and the sampled path is another one, which
    ``sampled_path_variance(..., 'derived')`` gives exactly. Checked by simulation: the
    gyrostabilizer's alpha at 2 Hz, 100 000 samples in 50 batches of 1000 s (100
    correlation times of the roll each, so the batch variances are independent): the
    mean of the batch variances is within 3.29 standard errors (99.9 %) of the derived
    path's variance, and more than 10 from the path with the rate given (67 % apart)."""
    import numpy as np

    from gyro_nodes.core.roll import RollGenerator
    from gyro_nodes.pipeline import InstrumentPipeline

    dt, n, batches = 0.5, 100_000, 50
    inst = make_instrument('gyrostabilizer')
    derived = sampled_path_variance(ANGLE, inst, dt, 'derived')['alpha']['variance']
    given = sampled_path_variance(ANGLE, inst, dt)['alpha']['variance']
    assert derived / given > 1.5
    _, x = RollGenerator(ANGLE, dt, np.random.default_rng(3)).next(n + 3)
    t = np.arange(n + 3, dtype=np.int64) * int(dt * 1e9)
    pipe = InstrumentPipeline(inst, 10.0)
    pipe.set_roll(ANGLE, dt)
    _, y = pipe.process_block(
        t, np.full(n + 3, math.nan), x[:, 0], None, np.ones(n + 3, dtype=bool)
    )
    alpha = y[:, inst.channels.index('alpha')].reshape(batches, -1)
    s2 = alpha.var(axis=1)
    mean, se = s2.mean(), s2.std(ddof=1) / math.sqrt(batches)
    assert abs(mean - derived) < Z999 * se, (mean, derived, se)
    assert abs(mean - given) > 10 * se
    # the compass's mean deviation too (its only exact moment), where the rate matters most
    comp = make_instrument('gyrocompass')
    pc = InstrumentPipeline(comp, 10.0)
    pc.set_roll(ANGLE, dt)
    _, yc = pc.process_block(
        t, np.full(n + 3, math.nan), x[:, 0], None, np.ones(n + 3, dtype=bool)
    )
    dev = yc[:, comp.channels.index('deviation')].reshape(batches, -1).mean(axis=1)
    want = sampled_path_variance(ANGLE, comp, dt, 'derived')['deviation']['mean']
    assert abs(dev.mean() - want) < Z999 * dev.std(ddof=1) / math.sqrt(batches)


def test_the_replay_compares_a_derived_rate_with_its_own_sampled_path(tmp_path):
    """A bag of angles without their rate (an imported Seapath log without PSXN,24): the
    estimator's sampled_theory_std and note are those of the derived rate's path, and the
    statistics are not restarted when the estimator learns it."""
    import numpy as np

    from gyro_nodes.core.roll import RollGenerator
    from msgs_util import BagWriter
    from msgs_util.convert import encode_imu_batch

    dt, n = 0.1, 6000
    _, x = RollGenerator(ANGLE, dt, np.random.default_rng(5)).next(n)
    t = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * int(dt * 1e9)
    bag = tmp_path / 'angles'
    q = np.zeros((n, 4))
    q[:, 0], q[:, 3] = np.sin(0.5 * x[:, 0]), np.cos(0.5 * x[:, 0])
    not_provided = np.zeros(9)
    not_provided[0] = -1.0  # REP-145: the rate (and the acceleration) not provided
    rows = encode_imu_batch(
        t,
        'base_link',
        orientation=q,
        orientation_covariance=np.zeros(9),
        angular_velocity=np.zeros((n, 3)),
        angular_velocity_covariance=not_provided,
        linear_acceleration_covariance=not_provided,
    )
    with BagWriter(bag, fsync=False) as w:
        w.add_topic('/ship/roll/imu', 'sensor_msgs/msg/Imu')
        w.write_many([('/ship/roll/imu', t, rows)])
    roll = {'form': 'angle', 'variance': 0.02, 'mu': 0.1, 'lam': 0.8, 'rate_hz': 1 / dt}
    res = replay_bag(bag, tmp_path / 'out', models=['gyrostabilizer'], roll=roll)
    d = res.summaries['ship/gyrostabilizer/alpha']
    inst = make_instrument('gyrostabilizer')
    want = sampling_check(ANGLE, inst, dt, _theory_std(ANGLE, inst), reconstruction='derived')
    assert d['sampled_theory_std'] == want['alpha']['sampled_std']
    assert d['samples'] == n - 3 and d['restarts'] == 0
    assert '(the rate derived from the angles)' in d['sampling_note']


def test_learning_that_the_rate_is_derived_keeps_the_statistics():
    """The live estimator learns it from the instrument's input status (``rate_derived``),
    after samples have come: the sampled path it compares with changes, the statistics
    and their batches stay."""
    import numpy as np

    from gyro_nodes.pipeline.estimator import EstimatorInput
    from gyro_nodes.pipeline.roll_info import RollInfo

    inp = EstimatorInput('ship/gyrostabilizer')
    inp.set_roll(RollInfo(ANGLE, 10.0, 0.1, 0, 0, {}))
    inp.set_model('gyrostabilizer', {})  # the paper's parameters
    t = np.arange(200, dtype=np.int64) * 100_000_000
    inp.process_block(t, np.full((200, 2), 1e-3) * np.sin(t * 1e-9)[:, None])
    before = inp.summaries([])['ship/gyrostabilizer/alpha']
    resets = inp.resets
    inp.set_rate_derived(True)
    after = inp.summaries([])['ship/gyrostabilizer/alpha']
    assert inp.resets == resets and after['samples'] == before['samples'] == 200
    assert after['sampled_theory_std'] != before['sampled_theory_std']
    inst = make_instrument('gyrostabilizer')
    want = sampling_check(ANGLE, inst, 0.1, _theory_std(ANGLE, inst), reconstruction='derived')
    assert after['sampled_theory_std'] == want['alpha']['sampled_std']
    assert after['sampling_note'].startswith('sampled at 10 Hz (the rate derived')
