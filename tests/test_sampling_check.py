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
