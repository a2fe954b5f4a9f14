"""Instrument errors forecast from a sea state (issue 20): the roll of one condition (sea,
ship, heading, speed), its fitted ``spectrum`` form, and every instrument channel's
predicted std by two theories.

1. **Lyapunov** on the fitted form: :func:`~gyro_nodes.core.theory.stationary_stats` of the
   K-component roll (:mod:`.sea_fit`) and the instrument, what ``gyro-errors identify``
   predicts from an identified roll (:func:`~gyro_nodes.core.identify.predict` calls the
   same function). This is the number given as ``std``.
2. **Direct quadrature** on the unfitted roll spectrum, ``Int |H(j w_e)|^2 S_phi(w_e) dw_e``,
   by the wave-frequency rule of :mod:`.sea` (``sum m |H(|w_e|)|^2``), ``H`` the channel's
   response to the roll angle (the instrument's state space through its eigenvectors, checked
   against :meth:`~gyro_nodes.core.statespace.InputDerivativeSystem.frequency_response`).
   For the gyrocompass deviation the product term of MODELS.md 2.4 is added by its
   convolution (Isserlis in the frequency domain, as :mod:`.product_spectrum` does for a
   rational roll): ``S_f(w) = (1/2pi) Int [S_aa(v) S_gg(w - v) + S_ag(v) S_ga(w - v)] dv``
   on a uniform two-sided grid of ``S_phi``, then ``Var_f = sum_m h_m S_f(m dv)`` with
   ``h_m = (1/2pi) Int_bin m |H_f|^2 dw``. Where a long-crested following sea puts the
   encounter singularity ``1/sqrt`` inside the wave energy, ``S_phi^2`` is not integrable
   and the product term of the unfitted spectrum is infinite: it is then None with the
   reason.

**Agreement.** ``relative_difference = std_lyapunov / std_quadrature - 1`` per channel; a
linear channel agrees when it is within :data:`AGREEMENT` (1 %); the compass deviation (not
linear in the roll) is reported with its linear and product parts and held to no
tolerance. A channel that misses is marked (``agrees: false``), never hidden.

**Measured** (benchmarks/bench_forecast.py: config/ship.yaml's ship and sea, 24 headings by
6 speeds from 0 to 20 kn, short-crested ``s = 2``, ``K <= 6``; the fit of :mod:`.sea_fit`
holding the variance, the rate variance and the angle- and rate-like channels' moments): the
two numbers agree within 1 % on every angle- and rate-like channel at every condition
(largest differences: gyrostabilizer ``beta`` 0.53 %, gyrotachometer ``reading`` 0.38 %,
gyropendulum ``beta`` 0.38 %, gyropendulum ``alpha`` 0.35 %; part 1's fit, without the
moments, missed them by up to 4.5 % at 80 to 95 of the 144 conditions). The channels that
weigh the roll acceleration, whose spectrum is flat above the roll band in the fitted form
(``w^-4`` angle tail) and falls like ``w^-1`` in the sea's (``w^-5``), are over-predicted by
the Lyapunov number at every condition and marked (gyrotachometer ``error`` up to 424 %,
gyrostabilizer ``alpha`` 75 %, gyrocompass ``gamma`` 218 %; the compass deviation, whose
product term convolves two acceleration-like spectra, 41 %; its mean, the intercardinal
deviation, weighs ``E[theta'' gamma]``, an acceleration moment too). No sum of oscillator
spectra can hold those: their tails' coefficients are sums of positive terms (module notes
of :mod:`.sea_fit`).

**Which number to trust.** ``std_quadrature`` (the unfitted spectrum) is what the sea state
supports, for every channel. On the angle- and rate-like channels ``std`` (the fitted form's
Lyapunov value) equals it within 1 %; on the acceleration-like ones and the compass deviation
``std`` is the fitted form's, the roll that ``roll_generator``'s ``source: sea`` and
``design --roll-from-sea`` use, and it over-predicts. Every miss is in the document
(``agrees: false``, ``relative_difference``).

**The compass's course.** The gyrocompass's ``psi_deg`` (its course) is the ship's heading of
the condition unless the caller fixes it in the parameters.

The document's keys follow ``gyro-errors identify --json``: ``predicted{model:{channel:{mean,
variance, std, std_ci95_low, std_ci95_high, mean_ci95_low, mean_ci95_high}}}`` (the
intervals are None: a forecast carries no sampling uncertainty), plus ``variance_quadrature``,
``std_quadrature``, ``relative_difference``, ``agrees``, ``linear``.
"""

import functools
import math

import numpy as np

from .instruments import MODELS, make_instrument
from .sea import KNOT, RollSpectrum, relative_heading_deg, roll_spectrum
from .sea_fit import K_MAX, fit_spectrum_form, quantile_band
from .theory import lyapunov, stationary_stats

__all__ = [
    'AGREEMENT',
    'ChannelResponse',
    'forecast_condition',
    'fit_condition',
    'channel_weights',
    'forecast_sweep',
    'agreement_table',
    'channel_quadrature',
    'product_quadrature',
    'product_mean_quadrature',
]

#: Largest relative difference of the two theories' stds on a linear channel.
AGREEMENT = 0.01
_MODELS = tuple(MODELS)


class ChannelResponse:
    """``H(j w)`` of every channel of an instrument to the roll angle, by the eigenvectors of
    its state matrix: ``H(s) = C V (s - Lambda)^-1 V^-1 sum_i B_i s^i + sum_i D_i s^i``.

    Checked against ``frequency_response`` (batched LU) at a few frequencies on construction;
    when they disagree by more than 1e-8 relative (an ill-conditioned eigenbasis) the LU path
    is used throughout.
    """

    def __init__(self, instrument):
        sys = instrument.system_for('angle')
        self.sys = sys
        lam, V = np.linalg.eig(sys.A)
        self.lam = lam
        self.CV = sys.C @ V
        self.VB = np.linalg.solve(V, sys.B.astype(complex))
        self.D = sys.D
        self.channels = instrument.channels
        probe = np.geomspace(1e-4, 1e3, 15)
        ref = sys.frequency_response(probe)
        fast = self._eig(probe)
        scale = np.maximum(np.abs(ref), 1e-300)
        self.exact = not bool(np.max(np.abs(fast - ref) / scale) < 1e-8)

    def _eig(self, w):
        s = 1j * np.asarray(w, dtype=float)
        m = max(self.VB.shape[1], self.D.shape[1])
        sp = np.ones((s.size, m), dtype=complex)  # s^i by products (complex ** is slow)
        for i in range(1, m):
            sp[:, i] = sp[:, i - 1] * s
        u = sp[:, : self.VB.shape[1]] @ self.VB.T  # (K, n)
        x = u / (s[:, None] - self.lam[None, :])
        return x @ self.CV.T + sp[:, : self.D.shape[1]] @ self.D.T

    def __call__(self, w):
        """(len(w), p) complex responses; the last few arrays asked are remembered (by
        identity: the fit, the quadrature and the product terms ask for the roll
        spectrum's points several times)."""
        cache = self.__dict__.setdefault('_cache', [])
        for a, H in cache:
            if a is w:
                return H
        arr = np.asarray(w, dtype=float).ravel()
        H = self.sys.frequency_response(arr) if self.exact else self._eig(arr)
        if isinstance(w, np.ndarray) and w.size > 64:
            cache.append((w, H))
            del cache[:-3]
        return H


def channel_quadrature(rs, instrument, channel, response=None):
    """``Int |H|^2 S_phi dw_e`` of a linear channel (or the linear part of the compass
    deviation) on the unfitted spectrum (module notes)."""
    resp = response or ChannelResponse(instrument)
    i = instrument.channel_index(channel)
    return rs.expectation(lambda we: np.abs(resp(we)[:, i]) ** 2)


def _h_bins(instrument, channel, dv, n_bins):
    """``h_m = (1/2pi) Int_{bin m} |H_f|^2 dw`` (two-sided bins of width ``dv`` centred on
    ``m dv``; ``h_0`` is the whole of the centre bin)."""
    Bf, _ = instrument.product_forcing()
    pr = instrument.system_for('angle').proper()
    c = pr.C[instrument.channel_index(channel)]
    A = pr.A
    W = lyapunov(A, np.outer(Bf, Bf))
    total = float(c @ W @ c)  # (1/2pi) Int over the line
    # cumulative (1/pi) Int_0^x |H_f|^2 on a log grid, Gauss-Legendre pieces
    poles = np.abs(np.linalg.eigvals(A))
    lo = 1e-3 * float(np.min(poles[poles > 0]))
    edges = np.concatenate([[0.0], np.geomspace(lo, (n_bins + 0.5) * dv, 600)])
    x, wq = np.polynomial.legendre.leggauss(8)
    a, b = edges[:-1], edges[1:]
    h = 0.5 * (b - a)
    nodes = (0.5 * (a + b))[:, None] + h[:, None] * x[None, :]
    Mx = 1j * nodes.ravel()[:, None, None] * np.eye(A.shape[0]) - A
    Hf = np.linalg.solve(Mx, np.broadcast_to(Bf, (nodes.size, Bf.size))[:, :, None])[:, :, 0] @ c
    piece = np.sum((np.abs(Hf) ** 2).reshape(nodes.shape) * h[:, None] * wq[None, :], 1)
    cum = np.concatenate([[0.0], np.cumsum(piece)]) / math.pi
    at = np.interp((np.arange(n_bins) + 0.5) * dv, edges, cum)
    hm = np.empty(n_bins)
    hm[0] = at[0]
    hm[1:] = 0.5 * np.diff(at)  # each of +-m
    return hm, total


def product_quadrature(rs, instrument, channel='deviation', response=None, dv=None, vmax=None):
    """The compass deviation's product-term variance on the unfitted roll spectrum, by the
    Isserlis convolution (module notes). Returns ``(variance, reason)``; ``variance`` is None
    where it is infinite."""
    fold = rs.singular_fold()
    if fold is not None:
        return None, (
            f'the long-crested following sea has its encounter singularity at '
            f'w_e = {fold[0]:.4g} rad/s inside the wave energy: the square of the '
            'roll spectrum is not integrable there, the product term of the '
            'unfitted spectrum is infinite'
        )
    resp = response or ChannelResponse(instrument)
    gi = instrument.channel_index(instrument.product_forcing()[1])
    lo, hi = quantile_band(rs.w_e, rs.mass)
    if dv is None:
        dv = 0.004
    vmax = vmax or max(100.0, 4.0 * hi)
    n = int(math.ceil(vmax / dv))
    v = dv * np.arange(1, n + 1)
    S1 = rs.density(v)
    # two-sided, (1/2pi) convention: S2(v) = pi S1(|v|); index k <-> v = k dv, k = -n..n
    S2 = np.concatenate([S1[::-1], [0.0], S1]) * math.pi
    vv = dv * np.arange(-n, n + 1)
    Hg = resp(np.abs(vv))[:, gi]
    Hg = np.where(vv < 0, np.conj(Hg), Hg)
    Ha = -vv * vv
    alpha = Ha * Ha * S2
    beta = np.abs(Hg) ** 2 * S2
    gam = Ha * np.conj(Hg) * S2
    # the bins reach 0.25 rad/s, 100 times the compass's own frequencies (k, F)
    hm, _ = _h_bins(instrument, channel, dv, max(64, int(math.ceil(0.25 / dv))))
    k = dv / (2.0 * math.pi)
    # S_f(m dv) = k sum_v [alpha(v) beta(m dv - v) + gam(v) conj(gam)(m dv - v)]: on the
    # grid -n..n the partners j, j' of lag m have j + j' = m + 2n; only the lags of the bins
    # (tens, against 2n + 1 = 50001 points) are needed: a dot product each, not a full
    # convolution
    br, gr = beta[::-1], np.conj(gam)[::-1]
    N = 2 * n + 1
    sf = k * np.array(
        [
            float(np.dot(alpha[m:], br[: N - m]) + np.dot(gam[m:], gr[: N - m]).real)
            for m in range(hm.size)
        ]
    )
    total = float(hm[0] * sf[0] + 2.0 * np.sum(hm[1:] * sf[1:]))
    return total, None


def product_mean_quadrature(rs, instrument, channel='deviation', H_gamma=None):
    """The compass deviation's mean (the intercardinal deviation ``x*``) on the unfitted
    spectrum: ``E[theta'' gamma] = Int Re(H_a conj H_gamma) S_phi dw_e`` with
    ``H_a = (j w)^2`` (the smooth-roll sense the spectral theory computes, MODELS.md 2.4),
    then ``x* = c (-A)^-1 B_f E`` through the proper realization."""
    Bf, gch = instrument.product_forcing()
    if H_gamma is None:
        H_gamma = ChannelResponse(instrument)(rs.w_e)[:, instrument.channel_index(gch)]
    Ef = float(np.sum(rs.mass * (-rs.w_e * rs.w_e) * H_gamma.real))
    pr = instrument.system_for('angle').proper()
    c = pr.C[instrument.channel_index(channel)]
    return float(c @ -np.linalg.solve(pr.A, Bf * Ef))


def _instrument_for(model, params, heading_deg):
    p = dict(params or {})
    if model == 'gyrocompass' and 'psi_deg' not in p:
        p['psi_deg'] = float(heading_deg)
    return make_instrument(model, p)


def _stats(fit_roll, inst):
    """``stationary_stats``, channel by channel where the instrument has a channel that is
    identically 0 (the compass at course 0 or 180: ``K1 = 0``), whose variance the theory
    refuses to compute in double precision."""
    try:
        return stationary_stats(fit_roll, inst)
    except ArithmeticError:
        out = {}
        for ch in inst.channels:
            try:
                out[ch] = stationary_stats(fit_roll, inst, [ch])[ch]
            except ArithmeticError as e:
                out[ch] = {'mean': None, 'variance': None, 'std': None, 'reason': str(e)}
        return out


def _product_gain(inst):
    pf = inst.product_forcing()
    return 0.0 if pf is None else float(np.max(np.abs(pf[0])))


def _predict_model(rs, fit_roll, inst, resp=None):
    st = _stats(fit_roll, inst)
    resp = resp or ChannelResponse(inst)
    H = resp(rs.w_e)  # every channel at every point, once
    H2 = np.abs(H) ** 2
    pf = inst.product_forcing()
    gi = None if pf is None else inst.channel_index(pf[1])
    out = {}
    for ch in inst.channels:
        s = st[ch]
        row = {
            'mean': s['mean'],
            'variance': s['variance'],
            'std': s['std'],
            'std_ci95_low': None,
            'std_ci95_high': None,
            'mean_ci95_low': None,
            'mean_ci95_high': None,
        }
        if s.get('reason'):
            row['reason'] = s['reason']
        linear = pf is None or ch == pf[1]
        row['linear'] = linear
        vq = float(np.sum(rs.mass * H2[:, inst.channel_index(ch)]))
        linear_only = pf is None or ch == pf[1] or _product_gain(inst) == 0.0
        lyap = row['variance']
        if (
            vq <= 1e-24 * rs.variance
            and linear_only
            and (lyap is None or lyap <= 1e-24 * rs.variance)
        ):
            # a channel the roll does not reach (the compass at course 0 or 180: K1 = 0, or
            # sin(pi) of it; its gamma at 90 and 270), whose zero variance the theory gives
            # as nothing or as rounding (1e-37 against a roll variance of 1e-2): zero by both
            # methods, not a relative difference of two rounding errors
            row.update(mean=0.0, variance=0.0, std=0.0)
            row['reason'] = 'the roll does not reach this channel at this course'
            vq = 0.0
        if not linear:
            row['variance_linear'] = s.get('variance_gaussian')
            row['variance_product'] = s.get('variance_product')
            row['variance_linear_quadrature'] = vq
            mq = product_mean_quadrature(rs, inst, ch, H_gamma=H[:, gi])
            row['mean_quadrature'] = mq
            m = row['mean']
            row['mean_relative_difference'] = None if m is None or mq == 0.0 else m / mq - 1.0
            vp, reason = product_quadrature(rs, inst, ch, resp)
            row['variance_product_quadrature'] = None if vp is None else float(vp)
            if vp is None:
                row['quadrature_reason'] = reason
                vq = None
            else:
                vq = vq + vp
        row['variance_quadrature'] = None if vq is None else float(vq)
        row['std_quadrature'] = None if vq is None else math.sqrt(max(vq, 0.0))
        if vq is None or s['variance'] is None or vq <= 0:
            row['relative_difference'] = None
            row['agrees'] = None
        else:
            d = math.sqrt(s['variance'] / vq) - 1.0
            row['relative_difference'] = d
            row['agrees'] = bool(abs(d) <= AGREEMENT) if linear else None
        out[ch] = row
    return out


def forecast_condition(
    sea,
    rao,
    heading_deg,
    speed_kn,
    *,
    models=_MODELS,
    params=None,
    k_max=K_MAX,
    roll=None,
    start=None,
    return_fit=False,
):
    """Forecast of one condition.

    Parameters
    ----------
    sea : Sea
    rao : OneDofRollRAO or TabulatedRAO
    heading_deg, speed_kn : float
        The ship's heading (clockwise from north) and speed through the water.
    models : sequence of str
        Instruments (default: the four).
    params : dict, optional
        model -> instrument parameters (defaults: the paper examples; the compass's
        ``psi_deg`` defaults to the heading).
    roll : RollSpectrum, optional
        A roll spectrum already computed for this condition.

    Returns
    -------
    dict
        JSON-able: ``heading_deg``, ``speed_kn``, ``beta_deg`` of each wave system, ``roll``
        (``std``, ``variance``, ``period_s`` of the dominant fitted component,
        ``peak_period_s`` of the spectrum, ``components``, ``fit`` with its error), and
        ``predicted{model:{channel:{...}}}`` (module notes).
    """
    rs, fit, insts, responses = _fit_condition(
        sea,
        rao,
        heading_deg,
        speed_kn,
        models=models,
        params=params,
        k_max=k_max,
        roll=roll,
        start=start,
    )
    fr = fit.roll()
    comps = fit.components()
    dom = comps[fit.dominant]
    wpk = fit.w_grid[int(np.argmax(fit.target))]
    doc = {
        'heading_deg': float(heading_deg),
        'speed_kn': float(speed_kn),
        'beta_deg': [float(relative_heading_deg(c.from_deg, heading_deg)) for c in sea.components],
        'roll': {
            'variance': rs.variance,
            'std': math.sqrt(rs.variance),
            'std_deg': math.degrees(math.sqrt(rs.variance)),
            'period_s': dom['period_s'],
            'peak_period_s': 2.0 * math.pi / wpk,
            'components': comps,
            'K': fit.K,
            'error_l1': fit.error_l1,
            'variance_ratio': fit.variance_ratio,
            'fit': fit.as_dict(),
        },
        'predicted': {},
    }
    for model, inst in insts.items():
        doc['predicted'][model] = _predict_model(rs, fr, inst, responses.get(model))
    if return_fit:
        return doc, fit
    return doc


def fit_condition(sea, rao, heading_deg, speed_kn, **kw):
    """The roll spectrum of one condition and its fit, holding the moments of the ``models``'
    channels (:func:`channel_weights`): ``(roll_spectrum, SpectrumFit, {model: instrument})``.
    The fit :func:`forecast_condition` reports and the roll generator's ``source: sea``
    generates. Keywords: ``models``, ``params``, ``k_max``, ``roll``, ``start`` as
    :func:`forecast_condition`'s."""
    return _fit_condition(sea, rao, heading_deg, speed_kn, **kw)[:3]


def _fit_condition(
    sea,
    rao,
    heading_deg,
    speed_kn,
    *,
    models=_MODELS,
    params=None,
    k_max=K_MAX,
    roll=None,
    start=None,
):
    """:func:`fit_condition` and the instruments' :class:`ChannelResponse` (model ->)."""
    rs = roll if isinstance(roll, RollSpectrum) else roll_spectrum(sea, rao, heading_deg, speed_kn)
    params = params or {}
    insts = {m: _instrument_for(m, params.get(m), heading_deg) for m in models}
    responses = {m: ChannelResponse(i) for m, i in insts.items()}
    fit = fit_spectrum_form(
        rs, k_max=k_max, weights=channel_weights(insts, responses), start=start
    )
    return rs, fit, insts, responses


def channel_weights(instruments, responses=None):
    """``(model/channel, |H(j w)|^2)`` of every channel of ``instruments`` (model ->
    instrument), the weights that :func:`~gyro_nodes.core.sea_fit.fit_spectrum_form` holds
    the fit's moments to (for the compass deviation its linear part)."""
    out = []
    for model, inst in instruments.items():
        resp = responses[model] if responses is not None else ChannelResponse(inst)
        last = {}  # every channel of the instrument at once, for the last array asked

        def g(w, i, resp=resp, last=last):
            if last.get('w') is not w:
                last['w'], last['H2'] = w, np.abs(resp(w)) ** 2
            return last['H2'][:, i]

        for ch in inst.channels:
            out.append((f'{model}/{ch}', functools.partial(g, i=inst.channel_index(ch))))
    return out


def forecast_sweep(sea, rao, headings_deg, speeds_kn, *, return_fits=False, **kw):
    """Forecasts of every ``(heading, speed)`` pair: ``{'conditions': [...], 'sea', 'ship'}``,
    headings in the outer loop; with ``return_fits`` also the list of the conditions'
    :class:`~gyro_nodes.core.sea_fit.SpectrumFit`."""
    # threadpoolctl: only when a sweep runs
    from threadpoolctl import threadpool_limits

    conds, fits = [], []
    # one BLAS thread: the theory's and the fit's BLAS calls are on matrices of tens of
    # elements, which several threads on a shared machine only make slower (as identify)
    with threadpool_limits(limits=1, user_api='blas'):
        for h in headings_deg:
            fit = None
            for s in speeds_kn:
                # the fit of the previous speed at this heading is the next one's start
                # (core/sea_fit.py, Warm start)
                doc, fit = forecast_condition(
                    sea, rao, float(h), float(s), start=fit, return_fit=True, **kw
                )
                conds.append(doc)
                fits.append(fit)
    doc = {
        'sea': sea.as_dict(),
        'ship': rao.as_dict(),
        'agreement_tolerance': AGREEMENT,
        'speed_unit_m_s': KNOT,
        'conditions': conds,
    }
    return (doc, fits) if return_fits else doc


def agreement_table(doc):
    """Per ``model/channel`` the largest ``|relative_difference|`` over a sweep's conditions
    and how many linear-channel conditions miss :data:`AGREEMENT`."""
    out = {}
    for c in doc['conditions']:
        for model, chans in c['predicted'].items():
            for ch, row in chans.items():
                key = f'{model}/{ch}'
                d = row['relative_difference']
                t = out.setdefault(
                    key,
                    {
                        'max_abs_difference': 0.0,
                        'misses': 0,
                        'undefined': 0,
                        'linear': row['linear'],
                    },
                )
                if d is None:
                    t['undefined'] += 1
                    continue
                t['max_abs_difference'] = max(t['max_abs_difference'], abs(d))
                if row['linear'] and abs(d) > AGREEMENT:
                    t['misses'] += 1
    return out
