"""The per-sample logic of the instrument and estimator nodes, without ROS (gyro_nodes.pipeline).

A block of samples must give what the same samples give one at a time: the same decisions,
counts and restarts, bitwise the same instrument outputs (the recursion does not depend on
how its input is cut), and the same statistics to rounding.
"""

import math

import numpy as np
import pytest

from gyro_nodes.core.errors import ParameterError
from gyro_nodes.core.instruments import make_instrument
from gyro_nodes.core.roll import RollGenerator, RollProcess
from gyro_nodes.core.simulate import SampledSimulation
from gyro_nodes.pipeline import (
    INSTRUMENT_COUNTS,
    EstimatorInput,
    EstimatorPipeline,
    InstrumentPipeline,
    RollInfo,
    parse_limits,
    parse_roll_info,
    roll_info_json,
)
from ros_helpers import run_python

T0 = 1_700_000_000_000_000_000


def test_importing_the_pipeline_does_not_import_rclpy():
    code = ('import sys, gyro_nodes.pipeline, gyro_nodes.offline.replay; '
            "print(sorted(m for m in sys.modules if 'rclpy' in m))")
    res = run_python('-c', code)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == '[]'


def _roll_samples(form, n, dt, seed):
    roll = RollProcess.from_params(form=form)
    _, x = RollGenerator(roll, dt, np.random.default_rng(seed)).next(n)
    t = T0 + np.arange(n, dtype=np.int64) * int(round(dt * 1e9))
    if form == 'rate':
        return roll, t, None, x[:, 0].copy()
    return roll, t, x[:, 0].copy(), x[:, 1].copy()


def _corrupt(t, a, r, dt_ns):
    """A gap, a lost sample, non-finite values, a duplicate and an out-of-order stamp."""
    t = t.copy()
    t[1000:] += 10_000_000_000
    t[2000:] += dt_ns
    if a is not None:
        a = a.copy()
        a[500] = math.nan
    r = r.copy()
    r[600] = math.inf
    t[700] = t[699]
    t[800] = t[799] - 5
    return t, a, r


def _one_by_one(pipe, t, a, r, rate_only=None):
    out = []
    for i in range(t.size):
        angle = None if a is None or (rate_only is not None and rate_only[i]) else float(a[i])
        pipe.process_sample(int(t[i]), angle, float(r[i]), lambda t_ns, tag, y: out.append(
            (tag, y)), i)
    idx = np.array([o[0] for o in out], dtype=np.int64)
    return idx, np.array([o[1] for o in out]).reshape(len(out), -1)


def _by_blocks(pipe, t, a, r, size, rate_only=None):
    idx, ys = [], []
    for s in range(0, t.size, size):
        k, y = pipe.process_block(t[s:s + size], r[s:s + size],
                                  None if a is None else a[s:s + size],
                                  None if rate_only is None else rate_only[s:s + size])
        idx.append(k + s)
        ys.append(y)
    return np.concatenate(idx), np.concatenate(ys)


CASES = [('gyrostabilizer', 'angle'), ('gyropendulum', 'harmonic'), ('gyrocompass', 'angle'),
         ('gyrotachometer', 'rate'), ('gyrotachometer', 'angle')]


@pytest.mark.numerics
@pytest.mark.parametrize('model,form', CASES)
@pytest.mark.parametrize('with_roll', [True, False], ids=['roll_params', 'stamps'])
def test_instrument_blocks_equal_samples_bitwise(model, form, with_roll):
    dt = 0.02
    roll, t, a, r = _roll_samples(form, 3000, dt, seed=3)
    t, a, r = _corrupt(t, a, r, int(dt * 1e9))
    inst = make_instrument(model)
    one, blk = InstrumentPipeline(inst, 0.5), InstrumentPipeline(inst, 0.5)
    if with_roll:
        one.set_roll(roll, dt)
        blk.set_roll(roll, dt)
    i1, y1 = _one_by_one(one, t, a, r)
    i2, y2 = _by_blocks(blk, t, a, r, 700)
    assert one.counts == blk.counts
    c = one.counts
    assert (c['gap'], c['duplicate'], c['out_of_order']) == (1, 1, 1)
    assert c['nonfinite'] == (1 if form == 'rate' else 2)
    assert c['processed'] + c['nonfinite'] + 3 == c['received'] == 3000
    assert c['restarts'] == c['missed'] + c['gap'] and c['missed'] >= 1
    np.testing.assert_array_equal(i1, i2)
    np.testing.assert_array_equal(y1, y2)                 # bitwise


@pytest.mark.numerics
@pytest.mark.parametrize('model', ['gyrostabilizer', 'gyrocompass'])
def test_instrument_equals_the_core_simulation_on_each_run(model, monkeypatch):
    # each run after a gap starts as a new core simulator would, bit for bit, though the
    # pipeline builds its simulator once and resets it (counted: one build for three runs)
    from gyro_nodes.pipeline import instrument as instrument_module

    dt = 0.05
    roll, t, a, r = _roll_samples('angle', 600, dt, seed=5)
    t = t.copy()
    t[300:] += 5_000_000_000                               # a gap: sample 300 is skipped
    t[451:] += 5_000_000_000                               # and 451
    inst = make_instrument(model)
    built = []

    class Counted(SampledSimulation):
        def __init__(self, *args, **kwargs):
            built.append(1)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(instrument_module, 'SampledSimulation', Counted)
    pipe = InstrumentPipeline(inst, 1.0)
    pipe.set_roll(roll, dt)
    idx, y = pipe.process_block(t[:400], r[:400], a[:400])
    idx2, y2 = pipe.process_block(t[400:], r[400:], a[400:])
    expected = []
    runs = (range(0, 300), range(301, 451), range(452, 600))
    for run in runs:
        sim = SampledSimulation(inst, dt, base='angle', roll=roll)
        expected.append(sim.process(a[list(run)], r[list(run)]))
    np.testing.assert_array_equal(np.r_[idx, idx2 + 400], np.concatenate([list(x) for x in runs]))
    np.testing.assert_array_equal(np.vstack([y, y2]), np.vstack(expected))  # bitwise
    assert pipe.counts['restarts'] == 2 and pipe.counts['gap'] == 2
    assert len(built) == 1
    pipe.set_roll(roll, dt)  # a new stream: built again (its law may differ)
    pipe.process_block(t[:10], r[:10], a[:10])
    assert len(built) == 2


@pytest.mark.numerics
def test_mixed_rate_only_samples_switch_the_base():
    dt = 0.02
    roll, t, a, r = _roll_samples('angle', 400, dt, seed=1)
    only = np.zeros(400, dtype=bool)
    only[150:250] = True                      # orientation not provided for a while
    inst = make_instrument('gyrotachometer')
    one, blk = InstrumentPipeline(inst), InstrumentPipeline(inst)
    for p in (one, blk):
        p.set_roll(roll, dt)
    i1, y1 = _one_by_one(one, t, a, r, only)
    i2, y2 = _by_blocks(blk, t, a, r, 128, only)
    assert one.counts == blk.counts and one.counts['restarts'] == 2
    np.testing.assert_array_equal(i1, i2)
    np.testing.assert_array_equal(y1, y2)


@pytest.mark.numerics
@pytest.mark.parametrize('model', ['gyrostabilizer', 'gyrocompass', 'gyrotachometer'])
@pytest.mark.parametrize('with_roll', [True, False], ids=['roll_params', 'stamps'])
def test_a_rate_not_provided_is_derived_alike_in_blocks_and_samples(model, with_roll):
    """Angles without their rate (REP-145), with a gap, a lost sample, a non-finite angle,
    a duplicate and an out-of-order stamp, and a stretch where the rate is provided: every
    block cut gives the outputs of the samples one by one, bit for bit, with the same
    counts; each run starts with three priming samples."""
    dt = 0.02
    roll, t, a, r = _roll_samples('angle', 3000, dt, seed=4)
    t, a, _ = _corrupt(t, a, r, int(dt * 1e9))
    unknown = np.ones(t.size, dtype=bool)
    unknown[1500:1700] = False                      # a while with the rate provided
    r_in = np.where(unknown, math.nan, r)
    inst = make_instrument(model)
    pipes = [InstrumentPipeline(inst, 0.5) for _ in range(4)]
    if with_roll:
        for p in pipes:
            p.set_roll(roll, dt)
    out = []
    for i in range(t.size):
        angle = float(a[i])
        pipes[0].process_sample(int(t[i]), angle, float(r_in[i]),
                                lambda t_ns, tag, y: out.append((tag, y)), i,
                                rate_given=not unknown[i])
    i1 = np.array([o[0] for o in out], dtype=np.int64)
    y1 = np.array([o[1] for o in out])
    for pipe, size in zip(pipes[1:], (700, 97, 1)):
        idx, ys = [], []
        for s0 in range(0, t.size, size):
            sl = slice(s0, s0 + size)
            k, y = pipe.process_block(t[sl], r_in[sl], a[sl], None, unknown[sl])
            idx.append(k + s0)
            ys.append(y)
        assert pipe.counts == pipes[0].counts, size
        np.testing.assert_array_equal(np.concatenate(idx), i1)
        np.testing.assert_array_equal(np.concatenate(ys), y1)           # bitwise
    c = pipes[0].counts
    # restarts + 1 runs (the start, the gap, the lost samples, the switch to the provided
    # rate and back), of which one has its rate provided: the others start with 3 priming
    # samples each; every output but the 200 with a provided rate has a derived one
    assert c['restarts'] == 7 and c['priming'] == 3 * c['restarts']
    assert c['rate_derived'] == c['processed'] - 200
    assert c['processed'] + c['priming'] + c['nonfinite'] + 3 == c['received'] == 3000


@pytest.mark.numerics
def test_the_derived_rate_is_the_slope_of_the_lagrange_cubic():
    """On a sinusoid, the derived rate's relative error is (w dt)^3 / 4 to leading order
    (the one-sided four-point derivative); the outputs follow the ones driven by the true
    rate within what that error moves them."""
    from gyro_nodes.pipeline.instrument import _derived_rate

    w, dt = 0.63, 0.1                                  # a 10 s roll at 10 Hz: w dt = 0.063
    k = np.arange(200)
    a = np.sin(w * dt * k)
    est = _derived_rate(a[3:], a[2:-1], a[1:-2], a[:-3], dt)
    true = w * np.cos(w * dt * k[3:])
    amp = np.max(np.abs(est - true)) / w
    assert amp == pytest.approx((w * dt) ** 3 / 4, rel=0.05)
    # the instrument under the roll's angles alone, against the same angles with their rate
    roll, t, ang, rate = _roll_samples('angle', 4000, 0.01, seed=8)
    inst = make_instrument('gyrostabilizer')
    given, derived = InstrumentPipeline(inst), InstrumentPipeline(inst)
    for p in (given, derived):
        p.set_roll(roll, 0.01)
    i1, y1 = given.process_block(t, rate, ang)
    i2, y2 = derived.process_block(t, np.full(t.size, math.nan), ang, None,
                                   np.ones(t.size, dtype=bool))
    np.testing.assert_array_equal(i2, i1[3:])
    # at 100 Hz (w dt <= 0.01 over the roll's band) the rate's error is ~1e-7 relative:
    # the channel's std agrees to 1e-3 once the start-up transient (the first 10 s) is over
    ref, got = y1[3:][1000:], y2[1000:]
    assert np.std(got, axis=0) == pytest.approx(np.std(ref, axis=0), rel=1e-3)
    assert derived.counts['rate_derived'] == 3997 and derived.counts['priming'] == 3


def test_angle_driven_model_under_rate_roll_is_unsupported():
    roll, t, a, r = _roll_samples('rate', 50, 0.02, seed=1)
    pipe = InstrumentPipeline(make_instrument('gyrostabilizer'))
    pipe.set_roll(roll, 0.02)
    idx, y = pipe.process_block(t, r)
    assert idx.size == 0 and y.shape == (0, 2)
    assert pipe.counts['unsupported'] == 50 and 'angle' in pipe.unsupported_reason


def test_instrument_refusals():
    inst = make_instrument('gyrostabilizer')
    with pytest.raises(ParameterError, match='max_gap_s'):
        InstrumentPipeline(inst, 0.0)
    with pytest.raises(ParameterError, match='max_gap_s'):
        InstrumentPipeline.validate(inst, math.inf)
    with pytest.raises(ParameterError, match='zeta'):
        InstrumentPipeline.validate(make_instrument('gyrocompass', {'zeta': 0.0}), 1.0)
    pipe = InstrumentPipeline(inst)
    with pytest.raises(ValueError, match='t_ns should be'):
        pipe.process_block(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=r'rate should be \(3,\)'):
        pipe.process_block(np.zeros(3, dtype=np.int64), np.zeros(2))
    assert set(pipe.counts) == set(INSTRUMENT_COUNTS)


def _outputs(n=40_000, dt=0.05, seed=3):
    roll = RollProcess.from_params(form='angle')
    _, x = RollGenerator(roll, dt, np.random.default_rng(seed)).next(n)
    t = T0 + np.arange(n, dtype=np.int64) * int(dt * 1e9)
    pipe = InstrumentPipeline(make_instrument('gyrostabilizer'))
    pipe.set_roll(roll, dt)
    idx, y = pipe.process_block(t, x[:, 1], x[:, 0])
    return RollInfo(roll, 1 / dt, dt, 0, T0, {}), t[idx], y


def _assert_summaries_close(a, b, rel=1e-12):
    assert a.keys() == b.keys()
    for name in a:
        for key, v in a[name].items():
            w = b[name][key]
            if isinstance(v, float) and math.isnan(v):
                assert math.isnan(w), (name, key)
            elif isinstance(v, float):
                scale = abs(v) if 'mean' not in key else max(abs(v), a[name]['std'])
                assert abs(v - w) <= rel * scale, (name, key, v, w)
            else:
                assert v == w, (name, key, v, w)


def test_estimator_blocks_equal_samples():
    info, t, y = _outputs()
    t = t.copy()
    y = y.copy()
    t[20_000:] += 10_000_000_000
    y[500, 1] = math.nan
    t[700] = t[699]
    one, blk = (EstimatorInput('g', '/g', settle_s=5.0) for _ in range(2))
    for e in (one, blk):
        e.set_model('gyrostabilizer', {})
        e.set_roll(info)
    for k in range(t.size):
        one.process_sample(int(t[k]), tuple(y[k].tolist()))
    cuts = [0, 1, 50, 3000, 20_000, 20_001, 25_000, t.size]
    for a, b in zip(cuts[:-1], cuts[1:]):
        blk.process_block(t[a:b], y[a:b])
    assert one.counts == blk.counts
    assert (one.restarts, one.counts['gap'], one.counts['nonfinite'],
            one.counts['duplicate']) == (1, 1, 1, 1)
    assert one.counts['settling'] == 2 * 100 - 1    # 5 s at 20 Hz after each start
    _assert_summaries_close(one.summaries([]), blk.summaries([]))


def test_estimator_pipeline_summaries_and_statuses():
    info, t, y = _outputs(4000)
    est = EstimatorPipeline(limits=['g/alpha: warn_std=1.0e-9'])
    inp = est.add_input('g', '/ship/g')
    inp.set_model('gyrostabilizer', {})
    inp.set_roll(info)
    inp.process_block(t, y)
    s = est.summaries()
    assert list(s) == ['g/alpha', 'g/beta']
    assert s['g/alpha']['samples'] == 4000 and s['g/alpha']['level'] == 1
    assert s['g/beta']['theory_std'] == pytest.approx(inp.theory['beta']['std'])
    statuses = est.statuses(s)
    assert [st[0] for st in statuses] == ['g/alpha', 'g/beta']
    name, level, message, hw, values = statuses[0]
    assert (level, hw) == (1, '/ship/g') and 'warn_std' in message
    assert 'level' not in values and values['samples'] == 4000
    with pytest.raises(ValueError, match='there already'):
        est.add_input('g')
    with pytest.raises(ParameterError, match='limits'):
        EstimatorPipeline(limits=['nonsense'])
    with pytest.raises(ValueError, match=r'one column per channel'):
        inp.process_block(t[:3], y[:3, :1])


def test_limits_rules_follow_the_limits_of_each_call():
    """The first matching rule of each channel is kept between publications, only while
    the limits given are the same: other limits (or none) apply at once."""
    info, t, y = _outputs(4000)
    inp = EstimatorInput('g', '/g')
    inp.set_model('gyrostabilizer', {})
    inp.set_roll(info)
    inp.process_block(t, y)
    warn = parse_limits(['g/alpha: warn_std=1.0e-9'])
    error = parse_limits(['g/beta: warn_std=1.0e-9', 'g/*: error_std=1.0e-9'])
    for _ in range(2):
        s = inp.summaries(warn)
        assert (s['g/alpha']['level'], s['g/alpha']['warn_std']) == (1, 1e-9)
        assert s['g/beta']['level'] == 0 and math.isnan(s['g/beta']['warn_std'])
        s = inp.summaries(iter(error))          # any iterable, read once
        assert (s['g/alpha']['level'], s['g/alpha']['error_std']) == (2, 1e-9)
        assert (s['g/beta']['level'], s['g/beta']['warn_std']) == (1, 1e-9)
        assert all(d['level'] == 0 for d in inp.summaries([]).values())


def test_roll_params_round_trip():
    roll = RollProcess.from_params(form='rate', variance=22.1e-4, lam=0.8)
    info = parse_roll_info(roll_info_json(roll, 50.0, 7, 2, T0, 'base', False, '/g'))
    assert info.roll == roll and info.dt_s == 0.02 and info.epoch == 2 and info.t0_ns == T0
    assert info.base == 'rate' and info.record['seed'] == 7
    with pytest.raises(ValueError, match='unknown form'):
        parse_roll_info('{"form": "square"}')
