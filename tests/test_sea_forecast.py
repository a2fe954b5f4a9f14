"""The forecast from a sea state (gyro_nodes.core.forecast, core/sea_fit.py, report/forecast.py):
the two theory numbers per channel, the fit, the document and the polar diagram."""

import json
import math

import numpy as np
import pytest

from gyro_nodes.core.forecast import (
    AGREEMENT,
    agreement_table,
    forecast_condition,
    forecast_sweep,
    product_mean_quadrature,
    product_quadrature,
)
from gyro_nodes.core.instruments import make_instrument
from gyro_nodes.core.sea import OneDofRollRAO, RollSpectrum, Sea
from gyro_nodes.core.sea_fit import component_density, fit_spectrum_form
from gyro_nodes.core.theory import stationary_stats

SHIP = OneDofRollRAO(T_phi=14.0, zeta_phi=0.08, slope_coefficient=0.6, name='example')
SEA = Sea.from_mapping(
    {
        'components': [
            {'kind': 'jonswap', 'hs': 4.0, 'tp': 10.0, 'gamma': 3.3, 'from_deg': 315, 's': 2}
        ]
    }
)
#: identify --json's per-channel keys (gyro_nodes.core.identify.predict)
HEADINGS, SPEEDS = [45.0, 135.0, 300.0], [0.0, 12.0]
IDENTIFY_KEYS = {
    'mean',
    'variance',
    'std',
    'std_ci95_low',
    'std_ci95_high',
    'mean_ci95_low',
    'mean_ci95_high',
}


class RationalRoll(RollSpectrum):
    """A roll spectrum that is exactly a spectrum form (so the two theories must agree to
    the quadrature's precision): point masses of ``S_K`` on a Gauss-Legendre rule in
    ``ln w`` from 1e-5 to 1e9 rad/s, and ``S_K`` as the density."""

    def __init__(self, D, mu, lam):
        x, wq = np.polynomial.legendre.leggauss(8)
        e = np.linspace(math.log(1e-5), math.log(1e9), 24 * 32 + 1)
        h = 0.5 * np.diff(e)
        u = (0.5 * (e[:-1] + e[1:]))[:, None] + h[:, None] * x
        w = np.exp(u).ravel()
        q = (h[:, None] * wq).ravel() * w
        super().__init__(None, None, 0.0, 0.0, w, component_density(w, D, mu, lam) * q)
        self.params = (D, mu, lam)

    def density(self, w_e):
        return component_density(w_e, *self.params)

    def singular_fold(self):
        return None


def test_quadrature_equals_lyapunov_on_a_rational_roll():
    D, mu, lam = [2e-4, 5e-4, 1e-4], [0.02, 0.03, 0.15], [0.45, 0.6, 0.9]
    rr = RationalRoll(D, mu, lam)
    from gyro_nodes.core.identify import ComponentEstimate, roll_of

    fit_roll = roll_of([ComponentEstimate(a, b, c) for a, b, c in zip(D, mu, lam, strict=True)])
    from gyro_nodes.core.forecast import ChannelResponse

    for model in ('gyrotachometer', 'gyrostabilizer', 'gyropendulum', 'gyrocompass'):
        inst = make_instrument(model, {'psi_deg': 30.0} if model == 'gyrocompass' else {})
        st = stationary_stats(fit_roll, inst)
        resp = ChannelResponse(inst)
        for ch in inst.channels:
            i = inst.channel_index(ch)
            vq = rr.expectation(lambda we, i=i: np.abs(resp(we)[:, i]) ** 2)
            ref = st[ch].get('variance_gaussian', st[ch]['variance'])
            # the rule ends at 1e9 rad/s: beyond 1/T = 119 rad/s the gyrotachometer error's
            # integrand falls like w^-2, so 119 / 1e9 = 1.2e-7 of that part is cut off
            assert vq == pytest.approx(ref, rel=2e-6), (model, ch)
        if model == 'gyrocompass':
            # the intercardinal deviation: one quadrature of the cross-spectrum, as the
            # linear channels (2e-6)
            assert product_mean_quadrature(rr, inst) == pytest.approx(
                st['deviation']['mean'], rel=2e-6
            )
            vp, reason = product_quadrature(rr, inst, 'deviation', resp)
            assert reason is None
            # the convolution on a uniform grid of step 0.004 rad/s (the roll's narrowest
            # half-width is 0.02) to 100 rad/s: measured 5e-5 below the time-domain value
            # (3e-3 with the grid cut at 30 rad/s, 3e-3 again with a step 4 times finer: the
            # cut, not the step, is the error; the product integrand of this w^-4 roll falls
            # like v^-2 beyond the gyrosphere's n = 12.6 rad/s)
            assert vp == pytest.approx(st['deviation']['variance_product'], rel=1e-3)


@pytest.fixture(scope='module')
def sweep():
    # 3 headings (beam, following quarter, bow quarter for waves from 315) x 2 speeds, up to
    # 6 components (a few seconds; benchmarks/bench_forecast.py runs the full sweep)
    return forecast_sweep(SEA, SHIP, HEADINGS, SPEEDS)


def test_sweep_document(sweep):
    json.dumps(sweep, allow_nan=False)
    assert len(sweep['conditions']) == 6
    for c in sweep['conditions']:
        roll = c['roll']
        assert roll['std'] == pytest.approx(math.sqrt(roll['variance']), rel=1e-15)
        # the fitted form carries the roll variance exactly (one scale factor)
        assert sum(x['variance'] for x in roll['components']) == pytest.approx(
            roll['variance'], rel=1e-12
        )
        assert roll['K'] == len(roll['components']) >= 1
        assert roll['fit']['table'][-1]['K'] >= 1
        for model, chans in c['predicted'].items():
            for ch, row in chans.items():
                assert IDENTIFY_KEYS <= set(row), (model, ch)


def test_lyapunov_against_quadrature_over_the_sweep(sweep, capsys):
    """Every linear channel either agrees within 1 % or is marked with its measured
    difference; the table of the largest differences is printed (pytest -s)."""
    table = agreement_table(sweep)
    for c in sweep['conditions']:
        for model, chans in c['predicted'].items():
            for ch, row in chans.items():
                if row['std'] is None or row['std_quadrature'] in (None, 0.0):
                    assert row['agrees'] is None
                    continue
                d = row['std'] / row['std_quadrature'] - 1.0
                assert row['relative_difference'] == pytest.approx(d, rel=1e-12, abs=1e-15)
                if row['linear']:
                    assert row['agrees'] is (abs(d) <= AGREEMENT), (model, ch, d)
                else:
                    assert row['agrees'] is None
    with capsys.disabled():
        print('\nLyapunov (fitted form) vs quadrature (unfitted), largest |std ratio - 1|:')
        for key, t in table.items():
            print(f'  {key:26s} {t["max_abs_difference"]:8.3%}  misses {t["misses"]}')
    # the channels whose moments the fit held (angle- and rate-like) agree within 1 %
    # wherever the fit met its criterion (moments within 0.5 %: the grid's trapezoid rule,
    # exact to ~1e-6 on a Lorentzian two steps wide, is what separates the two); the
    # fitted form's w^-4 tail against the sea's w^-5 is what the acceleration-weighted
    # channels miss by (module notes of core/sea_fit.py), and they are not held
    accepted = 0
    for c in sweep['conditions']:
        fit = c['roll']['fit']
        assert {'gyrotachometer/error', 'gyrocompass/gamma'} <= set(fit['not_held'])
        if fit['notes']:
            continue
        accepted += 1
        for key in fit['moment_errors']:
            if key in ('variance', 'rate'):
                continue
            model, ch = key.split('/')
            row = c['predicted'][model][ch]
            if row['linear']:
                assert row['agrees'] is True, (key, row['relative_difference'])
            else:  # the compass deviation's linear part
                d = math.sqrt(row['variance_linear'] / row['variance_linear_quadrature']) - 1
                assert abs(d) <= AGREEMENT, (key, d)
    assert accepted >= 2  # measured: 2 of the 6 meet the fit's criterion at K <= 6
    assert table['gyropendulum/alpha']['max_abs_difference'] <= AGREEMENT


def test_polar_figure_plots_the_document(sweep):
    from gyro_nodes.report.forecast import polar_figure

    limit = 2e-4
    f = polar_figure(sweep, 'gyrocompass', 'deviation', limit=limit)
    ax = f.fig.axes[0]
    mesh = ax.collections[0]
    vals = np.asarray(mesh.get_array()).reshape(2, 3)  # speeds x headings
    for c in sweep['conditions']:
        i = SPEEDS.index(c['speed_kn'])
        j = HEADINGS.index(c['heading_deg'])
        assert vals[i, j] == c['predicted']['gyrocompass']['deviation']['std']
    # the cell of each condition holds its heading (north up, clockwise) and its speed
    coords = mesh.get_coordinates()  # (speeds + 1, headings + 1, 2)
    for j, h in enumerate(HEADINGS):
        assert coords[0, j, 0] < math.radians(h) < coords[0, j + 1, 0]
    for i, sp in enumerate(SPEEDS):
        assert coords[i, 0, 1] <= sp < coords[i + 1, 0, 1]
    assert ax.get_theta_direction() == -1
    stds = [c['predicted']['gyrocompass']['deviation']['std'] for c in sweep['conditions']]
    inside = sum(s <= limit for s in stds)
    assert ('conditions within the limit', f'{inside} of 6') in f.numbers


def test_spectra_figure_plots_the_fit():
    from gyro_nodes.core.sea import roll_spectrum
    from gyro_nodes.report.forecast import spectra_figure

    rs = roll_spectrum(SEA, SHIP, 45.0, 12.0)
    fit = fit_spectrum_form(rs)
    f = spectra_figure(rs, fit)
    ax = f.fig.axes[2]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    roll = lines['roll S_phi(w_e)']
    np.testing.assert_array_equal(roll.get_ydata(), fit.target)
    fitted = next(v for k, v in lines.items() if k.startswith(f'K = {fit.K} fit'))
    np.testing.assert_array_equal(fitted.get_ydata(), fit.density(fit.w_grid))
    # no component hides between the grid's points: the fitted density on the grid holds
    # its sum D (a component narrower than the grid once carried 3.9 times the variance
    # unseen); 5 % for the flanks beyond the grid's ends (its 1e-5 quantiles / 1.5)
    w = fit.w_grid
    assert np.trapezoid(fit.density(w), w) == pytest.approx(fit.variance.sum(), rel=0.05)
    assert abs(fit.variance_ratio - 1.0) < 0.05


def test_forecast_refuses_a_roll_without_variance():
    from gyro_nodes.core.errors import ParameterError

    head = Sea.from_mapping({'kind': 'jonswap', 'hs': 3.0, 'tp': 9.0, 'from_deg': 0.0})
    with pytest.raises(ParameterError, match='no variance'):
        forecast_condition(head, SHIP, 0.0, 10.0)


@pytest.mark.numerics
def test_triple_exp_integral_by_eigenvectors_equals_the_kronecker_solve():
    # the compass's product term (theory._quadratic_forcing_variance) by the eigenvectors
    # (the forecast's speed) against the Kronecker-sum solve it replaced: both are exact, so
    # rounding level (the eigenbases here have condition numbers below 1e3)
    from gyro_nodes.core import theory

    rng = np.random.default_rng(20)
    for n1, n3 in ((2, 3), (7, 5), (17, 5)):
        A1 = rng.normal(size=(n1, n1)) - 3.0 * np.sqrt(n1) * np.eye(n1)
        A3 = rng.normal(size=(n3, n3)) - 3.0 * np.sqrt(n3) * np.eye(n3)
        u1, v1, u2, v2 = rng.normal(size=(4, n1))
        u3, v3 = rng.normal(size=(2, n3))
        args = (A1, u1, v1, A1, u2, v2, A3, u3, v3)
        ref = theory._triple_exp_integral_kron(*args)
        assert theory._triple_exp_integral(*args) == pytest.approx(ref, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize('heading', [90.0, 270.0])
def test_a_channel_the_roll_does_not_reach_is_zero_by_both_methods(heading):
    """The compass's gamma at a course of 90 or 270 deg: both theories give rounding
    (1e-37 against a roll variance of 1e-2), which is zero, not two numbers 70 % apart; the
    row says why and counts as undefined, not as a miss."""
    c = forecast_condition(SEA, SHIP, heading, 12.0)
    row = c['predicted']['gyrocompass']['gamma']
    assert (row['std'], row['variance'], row['std_quadrature']) == (0.0, 0.0, 0.0)
    assert row['reason'] == 'the roll does not reach this channel at this course'
    assert row['relative_difference'] is None and row['agrees'] is None
    t = agreement_table({'conditions': [c]})['gyrocompass/gamma']
    assert (t['misses'], t['undefined']) == (0, 1)
    # a course off the zero is reached: a real std, compared
    near = forecast_condition(SEA, SHIP, heading + 15.0, 12.0)['predicted']['gyrocompass']
    assert near['gamma']['std'] > 1e-4 and near['gamma']['relative_difference'] is not None
