"""Model-free cross-check of a channel's std: the record's own Welch spectrum through the
instrument's frequency response.

For a measured roll record and an instrument channel, the std that the roll gives the channel
can be had three ways: replaying the record through the instrument (empirical), from the
roll model identified from the record (:mod:`gyro_nodes.core.identify`), and, with no model,

    Var = Int_0^{f_N} |H(j 2 pi f)|^2 P(f) df                                        (1)

with ``P`` the record's one-sided Welch spectrum (per Hz) and ``H`` the channel's response to
the roll angle. This module computes (1) with a 95 % interval from the Welch estimate's
degrees of freedom, the part of each channel that the record cannot resolve (above its
Nyquist frequency ``f_N``), and the agreement of the three numbers.

**The spectrum on the record's own stamps.** A record is cut at its gaps (a step longer than
``gap_factor`` median steps, as in :func:`~gyro_nodes.core.identify.prepare_record`) and each
piece into segments of ``N`` median steps (``N`` a power of two, by default the largest
with at least 8 segments, never fewer than 64 samples), overlapping by half, Hann-windowed
(periodic), mean removed, as ``scipy.signal.welch`` does. Irregular stamps are used as they
are: each segment's transform is the direct sum
``X_k = sum_n w(tau_n) (x_n - m) exp(-2 pi j k tau_n) dt_n`` over its samples
(``tau_n = (t_n - t_start) / T_seg``, ``dt_n`` the trapezoid weight of the stamp, ``m`` the
``dt``-weighted mean), normalized by ``sum_n w(tau_n)^2 dt_n``; on uniform stamps this is
``scipy.signal.welch`` to rounding (tested), which is what is used there (FFT). No sample is
interpolated (a linear interpolation onto a grid low-passes the record: the uniform tank
file's roll std is 4 % below the original's).

**Interval** (issue 8: "from the Welch estimate's degrees of freedom"). Under the usual
local-whiteness assumption (the spectrum smooth over the window's bandwidth) the
periodograms ``Q`` of segments ``s, s'`` (lag ``j = s' - s``) at bins ``k, l`` have
``Cov = E Q_k E Q_l (|r_j(k - l)|^2 + |r_j(k + l)|^2)``, ``r_j(m)`` the normalized transform
of the product of the window with itself shifted by ``j`` segment steps. At one bin this is
Welch's formula, ``nu = 2 K / (1 + 2 sum_j (K - j)/K rho_j)``, ``rho_j = r_j(0)^2`` (reported
as ``dof_bin``). For the integral ``I = sum_k g_k P_k`` (``g_k`` its gradient in the Welch
ordinates: ``|H|^2 df`` for (1)) the same covariances give
``Var[I] = K^-2 sum_j c_j sum_{k,l} v_k v_l (|r_j(k-l)|^2 + |r_j(k+l)|^2)``, ``v_k = g_k P_k``,
``c_j`` the number of segment pairs at lag ``j``; ``I`` is then taken as a scaled chi-square
with Satterthwaite's ``nu_I = 2 I^2 / Var[I]`` degrees of freedom, and the 95 % interval of
the true value is ``[nu_I I / chi2_0.975, nu_I I / chi2_0.025]`` (its square root for the std).
Segments in different pieces (across a gap) are taken as independent.

**The gyrocompass deviation** is not a linear filter of the roll: besides its linear
response it is driven by the product ``f = theta'' gamma`` (MODELS.md 2.4), whose
fluctuation is most of its variance. Its model-free counterpart is the Isserlis
convolution of :mod:`gyro_nodes.core.product_spectrum`, here on the Welch ordinates:
``S_f(w) = (1/2pi) Int [S_aa(v) S_gg(w-v) + S_ag(v) S_ga(w-v)] dv`` with
``S_xy = H_x conj(H_y) S`` (``a = theta''``, ``gamma`` the compass channel, both linear in the
roll), then ``Var_f = (1/2pi) Int |H_f|^2 S_f dw`` with ``H_f`` the deviation's response to
``f`` (built from the instrument's state space, so any compass parameters work). The mean of
a product of two Welch ordinates is biased by their covariance; ``S_f`` at lag ``m`` bins is
divided by ``1 + C(m)``, ``C(m) = K^-2 sum_j c_j |r_j(m)|^2`` (exact at ``m = 0``, where the
compass's narrow ``H_f`` takes almost all of it). Its interval is the same chi-square with
the gradient of this quadratic functional (delta method).

**Not resolved by the record.** A channel is marked ``resolved = False`` when more than
:data:`UNRESOLVED_FRACTION` (1 %) of its variance lies above ``f_N`` under the identified
roll (the only extrapolation there is, ``model_above_nyquist``: lost above ``f_N`` plus
folded into the band by the sampling, which a record's spectrum cannot tell apart), or
when the Welch integrand has not decayed at ``f_N``: more than 1 % of (1) in the top tenth
of the band (``welch_top_band``; this needs no model, and catches a noise floor that a
response rising with frequency amplifies). At the other end, a channel slower than the
segments resolve (more than 1 % of (1) in the two lowest bins, ``welch_bottom_band``: the
compass deviation, whose response to its product forcing is hours wide) is marked in the
same way. Such a channel's numbers are shown with the mark, never as a verdict.

**Agreement.** Two numbers ``a, b`` with 95 % intervals agree when
``|ln a - ln b| <= sqrt(h_a^2 + h_b^2)``, ``h`` the half-width of each interval in ``ln``
on the side facing the other: a 95 % test of equality for independent estimates, and
conservative for the empirical and Welch numbers, which come from the same samples.

Hand-written because no library computes a Welch estimate on irregular stamps or the
degrees of freedom of a weighted integral of one (``scipy.signal.welch`` gives neither);
the transforms, convolutions and chi-square quantiles are numpy's and scipy's.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import quad
from scipy.signal import fftconvolve, get_window, welch
from scipy.stats import chi2

from .errors import ParameterError

__all__ = ['WelchEstimate', 'welch_on_stamps', 'chi2_interval', 'welch_functional',
           'channel_response', 'spectral_channel', 'model_above_nyquist', 'agree',
           'cross_check', 'UNRESOLVED_FRACTION', 'TOP_BAND']

#: Share of a channel's variance above the Nyquist frequency (or in the top band of (1))
#: beyond which the record does not resolve it.
UNRESOLVED_FRACTION = 0.01
#: Images of the band summed for the aliased share (the roll spectra fall like w^-4).
_FOLDS = 64
#: The top band of the record's spectrum, as a fraction of the Nyquist frequency.
TOP_BAND = 0.1
_Z = 0.95
#: Largest relative step deviation taken as uniform stamps (the FFT path).
_UNIFORM_JITTER = 1e-6


@dataclass
class WelchEstimate:
    """A Welch spectrum on the record's stamps and what its interval needs.

    Attributes
    ----------
    f_hz, psd : ndarray (M,)
        Bin frequencies and the one-sided spectrum (x^2/Hz): ``variance ~ sum(psd) df``.
    df_hz, nyquist_hz, step_s, segment_s : float
    nperseg, n_segments : int
    uniform : bool
        The stamps were uniform (FFT path).
    jitter : float
        Largest relative deviation of a step from the median step.
    pair_counts : dict
        Lag ``j`` (segments) -> number of ordered segment pairs at that lag in one piece.
    r2 : dict
        Lag ``j`` -> ``|r_j(m)|^2`` for ``m = 0..N-1`` (FFT order).
    pieces : int
    n_used : int
    """

    f_hz: np.ndarray
    psd: np.ndarray
    df_hz: float
    nyquist_hz: float
    step_s: float
    segment_s: float
    nperseg: int
    n_segments: int
    uniform: bool
    jitter: float
    pair_counts: dict
    r2: dict
    pieces: int
    n_used: int
    notes: list = field(default_factory=list)

    @property
    def variance(self):
        return float(np.sum(self.psd) * self.df_hz)

    @property
    def dof_bin(self):
        """Welch's equivalent degrees of freedom of one ordinate (away from 0 and f_N)."""
        s = sum(c * self.r2[j][0] for j, c in self.pair_counts.items())
        return 2.0 * self.n_segments**2 / s

    def bin_covariance_factor(self, m):
        """``C(m) = K^-2 sum_j c_j |r_j(m)|^2``: relative covariance of two ordinates ``m`` bins
        apart (away from 0 and f_N)."""
        m = np.asarray(m) % self.nperseg
        return sum(c * self.r2[j][m] for j, c in self.pair_counts.items()) / self.n_segments**2

    def as_dict(self):
        return {'n_segments': self.n_segments, 'nperseg': self.nperseg,
                'segment_s': self.segment_s, 'df_hz': self.df_hz,
                'nyquist_hz': self.nyquist_hz, 'nyquist_rad_s': 2 * math.pi * self.nyquist_hz,
                'step_s': self.step_s, 'uniform_stamps': self.uniform,
                'jitter': self.jitter, 'dof_bin': self.dof_bin, 'pieces': self.pieces,
                'n_used': self.n_used, 'variance': self.variance, 'notes': list(self.notes)}


def _pieces(t, gap_factor):
    steps = np.diff(t)
    med = float(np.median(steps))
    cuts = np.flatnonzero(steps > gap_factor * med) + 1
    b = np.concatenate([[0], cuts, [t.size]])
    return med, [(int(i), int(j)) for i, j in zip(b[:-1], b[1:], strict=True)]


def _r2_tables(nperseg, step):
    """``|r_j(m)|^2`` of the periodic Hann window for every overlapping lag ``j``."""
    w = get_window('hann', nperseg)
    norm = float(np.sum(w * w))
    out = {}
    j = 0
    while j * step < nperseg:
        prod = np.zeros(nperseg)
        prod[j * step:] = w[j * step:] * w[:nperseg - j * step]
        out[j] = np.abs(np.fft.fft(prod) / norm) ** 2
        j += 1
    return out


def welch_on_stamps(t_s, x, *, nperseg=None, gap_factor=5.0, min_segments=8):
    """Welch spectrum of a record on its own stamps (module notes).

    Parameters
    ----------
    t_s, x : array_like (n,)
        Stamps (s, increasing) and samples. Non-finite samples are dropped.
    nperseg : int, optional
        Median steps per segment (even). Default: the largest power of two that gives at
        least ``min_segments`` segments (at least 64).
    gap_factor : float
        A step longer than this many median steps is a gap.
    min_segments : int

    Returns
    -------
    WelchEstimate

    Raises
    ------
    ParameterError
        Fewer than 128 usable samples, stamps not increasing, no piece as long as a segment.
    """
    t = np.asarray(t_s, dtype=float).ravel()
    x = np.asarray(x, dtype=float).ravel()
    if t.shape != x.shape:
        raise ValueError(f'x should have the shape of t_s {t.shape}, got {x.shape}')
    ok = np.isfinite(t) & np.isfinite(x)
    t, x = t[ok], x[ok]
    if t.size < 128:
        raise ParameterError('record', int(t.size), 'fewer than 128 usable samples: no '
                             'Welch spectrum')
    if np.any(np.diff(t) <= 0):
        raise ParameterError('t_s', None, 'stamps must be strictly increasing')
    dt, pieces = _pieces(t, float(gap_factor))
    longest = max(b - a for a, b in pieces)
    if nperseg is None:
        n_total = sum(b - a for a, b in pieces)
        nperseg = 64
        while True:
            nxt = 2 * nperseg
            k = sum(max(0, ((b - a) - nxt) // (nxt // 2) + 1) for a, b in pieces)
            if nxt > longest or k < min_segments or nxt > n_total:
                break
            nperseg = nxt
    nperseg = int(nperseg)
    if nperseg < 8 or nperseg % 2:
        raise ParameterError('nperseg', nperseg, 'must be an even number >= 8')
    if nperseg > longest:
        raise ParameterError('nperseg', nperseg, f'is longer than the longest piece between '
                             f'gaps ({longest} samples)')
    step = nperseg // 2
    steps = np.diff(t)
    jitter = float(np.max(np.abs(steps[steps <= gap_factor * dt] - dt)) / dt)
    uniform = jitter < _UNIFORM_JITTER
    T = nperseg * dt
    M = nperseg // 2 + 1
    acc = np.zeros(M)
    counts = []
    for a, b in pieces:
        tp, xp = t[a:b], x[a:b]
        if uniform:
            n = xp.size
            if n < nperseg:
                counts.append(0)
                continue
            _, p = welch(xp, fs=1.0 / dt, window='hann', nperseg=nperseg, noverlap=step,
                         detrend='constant', scaling='density')
            kseg = (n - nperseg) // step + 1
            acc += p * kseg
            counts.append(kseg)
            continue
        wt = np.empty(tp.size)                      # trapezoid weights of the stamps
        wt[1:-1] = 0.5 * (tp[2:] - tp[:-2])
        wt[0] = tp[1] - tp[0]
        wt[-1] = tp[-1] - tp[-2]
        kseg = 0
        start = tp[0]
        kk = np.arange(M)
        while start + T <= tp[-1] + dt * (1 + 1e-9):
            sel = (tp >= start - 0.5 * dt) & (tp < start + T - 0.5 * dt)
            ts, xs, ws = tp[sel], xp[sel], wt[sel]
            tau = (ts - start) / T
            win = 0.5 - 0.5 * np.cos(2 * np.pi * tau)
            xd = xs - np.sum(xs * ws) / np.sum(ws)
            E = np.exp(-2j * np.pi * np.outer(kk, tau))
            X = E @ (win * xd * ws)
            p = np.abs(X) ** 2 / np.sum(win * win * ws)
            p[1:] *= 2.0
            if nperseg % 2 == 0:
                p[-1] /= 2.0
            acc += p
            kseg += 1
            start += step * dt
        counts.append(kseg)
    K = int(sum(counts))
    if K == 0:
        raise ParameterError('nperseg', nperseg, 'no piece between gaps holds a segment')
    r2 = _r2_tables(nperseg, step)
    pairs = {j: (sum(counts) if j == 0 else 2 * sum(max(c - j, 0) for c in counts))
             for j in r2}
    est = WelchEstimate(f_hz=np.arange(M) / T, psd=acc / K, df_hz=1.0 / T,
                        nyquist_hz=0.5 / dt, step_s=dt, segment_s=T, nperseg=nperseg,
                        n_segments=K, uniform=uniform, jitter=jitter, pair_counts=pairs,
                        r2=r2, pieces=len(pieces), n_used=int(t.size))
    if not uniform:
        est.notes.append(f'irregular stamps (steps within {100 * jitter:.3g} % of the median '
                         f'{dt:.6g} s): transforms on the stamps, nothing interpolated')
    return est


def chi2_interval(value, dof, level=_Z):
    """Interval of the true value of a scaled chi-square estimate with ``dof`` degrees of
    freedom: ``[dof value / chi2_{(1+level)/2}, dof value / chi2_{(1-level)/2}]``."""
    if not (dof > 0 and math.isfinite(dof)) or value <= 0:
        return None, None
    a = 0.5 * (1.0 - level)
    return (dof * value / float(chi2.ppf(1.0 - a, dof)),
            dof * value / float(chi2.ppf(a, dof)))


def welch_functional(est, grad):
    """Variance and Satterthwaite degrees of freedom of ``I = sum_k grad_k P_k``.

    Parameters
    ----------
    est : WelchEstimate
    grad : array_like (M,)
        ``dI / dP_k`` (``|H|^2 df`` for a linear channel).

    Returns
    -------
    (value, variance, dof)
        ``value = sum grad P`` (for a quadratic functional, use its own value instead),
        ``Var[I]`` from the ordinates' covariances (module notes), ``dof = 2 value^2 / Var``.
    """
    v = np.asarray(grad, dtype=float) * est.psd
    M = v.size
    N = est.nperseg
    m = np.arange(-(M - 1), M)
    cc = fftconvolve(v, v)                         # sum over k + l = n, n = 0..2M-2
    total = 0.0
    for j, c in est.pair_counts.items():
        T = est.r2[j]
        diff = fftconvolve(v, T[m % N])[M - 1:2 * M - 1]
        total += c * (float(v @ diff) + float(cc @ T[np.arange(cc.size) % N]))
    var = total / est.n_segments**2
    value = float(np.sum(v))
    dof = 2.0 * value**2 / var if var > 0 else math.inf
    return value, var, dof


# ------------------------------------------------------------------------------------------
# instrument responses
# ------------------------------------------------------------------------------------------
def channel_response(instrument, channel, w):
    """Complex response of a channel to the roll angle at ``w`` (rad/s)."""
    system = instrument.system_for('angle')
    return system.frequency_response(w)[:, instrument.channel_index(channel)]


def _product_parts(instrument, channel):
    """``(H_gamma, H_f)`` of the compass product forcing, or None for a linear channel."""
    pf = instrument.product_forcing()
    if pf is None or channel == pf[1]:
        return None
    Bf, gch = pf
    pr = instrument.system_for('angle').proper()
    c = pr.C[instrument.channel_index(channel)]
    A = pr.A

    def H_f(w):
        w = np.atleast_1d(np.asarray(w, dtype=float))
        Mx = 1j * w[:, None, None] * np.eye(A.shape[0]) - A
        return np.linalg.solve(Mx, np.broadcast_to(Bf, (w.size, Bf.size))[:, :, None])[
            :, :, 0] @ c

    def H_g(w):
        return channel_response(instrument, gch, w)

    poles = np.abs(np.linalg.eigvals(A))
    return H_g, H_f, A, Bf, c, poles[poles > 0]


def _bin_weights(H_f, poles, dw, n_bins):
    """``h_m = (1/2pi) Int_{bin m} |H_f|^2 dw`` for two-sided bins ``m = 0..n_bins-1`` of width
    ``dw`` centred at ``m dw`` (``h_m`` for ``+-m`` each); by quadrature between the edges
    split at the response's features."""
    edges = (np.arange(n_bins) + 0.5) * dw
    feats = sorted({float(p) for p in poles} | {float(0.5 * p) for p in poles}
                   | {float(2 * p) for p in poles})

    def g(w):
        return float(np.abs(H_f([w])[0]) ** 2)

    cum = np.zeros(n_bins)
    prev, acc = 0.0, 0.0
    for i, e in enumerate(edges):
        pts = [p for p in feats if prev < p < e]
        val = 0.0
        lo = prev
        for hi in pts + [e]:
            val += quad(g, lo, hi, limit=200, epsrel=1e-10)[0]
            lo = hi
        acc += val
        cum[i] = acc
        prev = e
        if i > 8 and val < 1e-14 * acc:             # the rest is negligible
            cum[i + 1:] = acc
            break
    h = np.empty(n_bins)
    h[0] = 2.0 * cum[0]
    h[1:] = np.diff(cum)
    return h / (2.0 * math.pi)


def _product_variance(psd2, w, H_a, H_g, h, corr=None):
    """``Var_f = sum_m h_m S_f(m dw)`` with ``S_f`` by the Isserlis convolution on a two-sided
    grid ``w`` (``psd2`` the two-sided spectrum there, 1/2pi convention), and its gradient
    in ``psd2``."""
    L = w.size
    dw = w[1] - w[0]
    Aaa = np.abs(H_a) ** 2
    Agg = np.abs(H_g) ** 2
    Aag = H_a * np.conj(H_g)
    alpha, beta, gam = Aaa * psd2, Agg * psd2, Aag * psd2
    delt = np.conj(gam)
    k = dw / (2.0 * math.pi)
    conv = (fftconvolve(alpha, beta) + fftconvolve(gam, delt)).real * k   # lag index i - (L-1)
    centre = L - 1
    nh = h.size
    lags = np.arange(-(nh - 1), nh)
    hh = np.concatenate([h[:0:-1], h])             # two-sided weights at lags -(nh-1)..nh-1
    if corr is not None:
        hh = hh / (1.0 + corr(lags))
    terms = hh * conv[centre + lags]
    value = float(np.sum(terms))
    low = float(np.sum(terms[np.abs(lags) <= 1]))
    # gradient: d/dS(u) = k [A_aa(u) (hh x beta)(u) + A_gg(u) (hh x alpha)(u) + ...], with
    # (hh x y)(u) = sum_m hh_m y(m - u)
    full = np.zeros(2 * L - 1)
    full[centre + lags] = hh                      # hh on lags -(L-1)..(L-1)

    def corr_with(y):
        # sum_m hh(m) y(m - u) = (hh * z)(u) with z(n) = y(-n); u at index L - 1 + q_u
        return fftconvolve(full, y[::-1])[L - 1:2 * L - 1]

    gvec = k * (Aaa * corr_with(beta) + Agg * corr_with(alpha)
                + Aag * corr_with(delt) + np.conj(Aag) * corr_with(gam)).real
    return value, gvec, low


def _two_sided(est):
    M = est.psd.size
    w = 2 * math.pi * est.df_hz * np.arange(-(M - 1), M)
    p = est.psd[np.abs(np.arange(-(M - 1), M))]
    psd2 = np.where(np.arange(-(M - 1), M) == 0, p, 0.5 * p)
    return w, psd2


def spectral_channel(est, instrument, channel):
    """The Welch prediction (1) of one channel with its 95 % interval.

    Returns
    -------
    dict
        ``variance``, ``std``, ``std_ci95_low/high``, ``dof``, ``welch_top_band`` (share of
        the integrand in the top tenth of the band), for the compass deviation also
        ``variance_linear`` and ``variance_product``.
    """
    w = 2 * math.pi * est.f_hz
    H = channel_response(instrument, channel, w)
    g = np.abs(H) ** 2 * est.df_hz
    prod = _product_parts(instrument, channel)
    out = {}
    value_lin = float(np.sum(g * est.psd))
    value = value_lin
    low = float(np.sum((g * est.psd)[:2]))
    grad = g
    if prod is not None:
        H_g, H_f, A, Bf, c, poles = prod
        w2, psd2 = _two_sided(est)
        M = est.psd.size
        h = _bin_weights(H_f, poles, w2[1] - w2[0], M)
        vp, g2, vp_low = _product_variance(psd2, w2, -w2**2, H_g(w2), h,
                                           est.bin_covariance_factor)
        # d/dP_k: S2(+-k) = P_k / 2 (k > 0), S2(0) = P_0
        gk = np.empty(M)
        gk[0] = g2[M - 1]
        gk[1:] = 0.5 * (g2[M:] + g2[M - 2::-1])
        grad = g + gk
        value = value_lin + vp
        low += vp_low
        out['variance_linear'] = value_lin
        out['variance_product'] = vp
    _, var, _ = welch_functional(est, grad)
    dof = 2.0 * value**2 / var if var > 0 else math.inf
    lo, hi = chi2_interval(value, dof)
    v = grad * est.psd
    top = est.f_hz >= (1.0 - TOP_BAND) * est.nyquist_hz
    tot = float(np.sum(v))
    out.update(variance=value, std=math.sqrt(value) if value > 0 else 0.0,
               std_ci95_low=None if lo is None else math.sqrt(lo),
               std_ci95_high=None if hi is None else math.sqrt(hi), dof=dof,
               welch_top_band=float(np.sum(v[top]) / tot) if tot > 0 else None,
               welch_bottom_band=low / value if value > 0 else None)
    return out


def model_above_nyquist(roll, instrument, channel, nyquist_rad_s, total_variance=None):
    """Share of a channel's variance that a record sampled at ``nyquist_rad_s`` misplaces,
    under a roll model: the part above ``w_N`` (lost) plus the part that the sampling folds
    into the band (``(1/pi) Int_0^{w_N} |H(w)|^2 sum_k [S(k w_s - w) + S(k w_s + w)] dw``,
    ``w_s = 2 w_N``, added where ``|H|`` is that of the band, not of the roll's true
    frequency; 64 images).

    Linear channels: ``1 - (1/pi) Int_0^{w_N} |H|^2 S dw / Var`` by adaptive quadrature
    (``Var`` the theory's, ``total_variance``, else by quadrature to 100 ``w_N``). The
    compass deviation's product part: the same Isserlis sum as :func:`spectral_channel` on
    the model spectrum, truncated at ``w_N`` against a grid reaching far beyond the roll's
    and the gyrosphere's frequencies. None for a model that is not random.
    """
    if not roll.is_random:
        return None
    wn = float(nyquist_rad_s)

    def f(w):
        h = channel_response(instrument, channel, [w])[0]
        return float(abs(h) ** 2 * roll.spectral_density(w)) / math.pi

    comps = roll.components if roll.form == 'spectrum' else (roll,)
    pts = sorted({c.nu for c in comps} | {c.lam for c in comps}
                 | {float(abs(p)) for p in instrument.system.poles() if abs(p) > 0})

    def integral(a, b):
        cut = [a] + [p for p in pts if a < p < b] + [b]
        return sum(quad(f, x, y, limit=400, epsrel=1e-9)[0] for x, y in zip(cut[:-1], cut[1:],
                                                                          strict=True))

    inband = integral(0.0, wn)
    ws = 2.0 * wn

    def folded(w):
        h = channel_response(instrument, channel, [w])[0]
        k = np.arange(1, _FOLDS + 1) * ws
        s = float(np.sum(roll.spectral_density(k - w) + roll.spectral_density(k + w)))
        return float(abs(h) ** 2) * s / math.pi

    cut = [0.0] + [p for p in pts if 0.0 < p < wn] + [wn]
    alias = sum(quad(folded, x, y, limit=400, epsrel=1e-9)[0]
                for x, y in zip(cut[:-1], cut[1:], strict=True))
    prod = _product_parts(instrument, channel)
    if total_variance is None or prod is not None:
        total = inband + integral(wn, 100.0 * max(wn, pts[-1]))
    else:
        total = float(total_variance)
    lin_above = max(total - inband, 0.0)
    if prod is None:
        return (lin_above + alias) / total if total > 0 else 0.0
    H_g, H_f, A, Bf, c, poles = prod
    top = 20.0 * max([wn] + pts)
    dw = min(c_.mu for c_ in comps) / 4.0
    n = int(min(top / dw, 2**17))
    dw = top / n
    w = dw * np.arange(-n, n + 1)
    psd2 = roll.spectral_density(w)
    h = _bin_weights(H_f, poles, dw, n + 1)
    full = _product_variance(psd2, w, -w**2, H_g(w), h)[0]
    inb = _product_variance(np.where(np.abs(w) <= wn, psd2, 0.0), w, -w**2, H_g(w), h)[0]
    return (lin_above + alias + max(full - inb, 0.0)) / (total + full)


def agree(a, b):
    """Whether two ``(value, low, high)`` agree within their combined 95 % intervals (module
    notes); None when either lacks a value or an interval."""
    (va, la, ha), (vb, lb, hb) = a, b
    if None in (va, la, ha, vb, lb, hb) or min(va, vb, la, lb) <= 0:
        return None
    if vb >= va:
        ha_, hb_ = math.log(ha / va), math.log(vb / lb)
    else:
        ha_, hb_ = math.log(va / la), math.log(hb / vb)
    d = abs(math.log(va / vb))
    return {'agree': d <= math.hypot(ha_, hb_), 'log_ratio': math.log(va / vb),
            'combined_log_halfwidth': math.hypot(ha_, hb_)}


def cross_check(est, instrument, channel, *, predicted=None, empirical=None, roll=None,
                noise_variance=0.0):
    """The three numbers of one channel side by side, with the marks and the verdicts.

    Parameters
    ----------
    est : WelchEstimate
    instrument : Instrument
    channel : str
    predicted : dict, optional
        ``{'std', 'std_ci95_low', 'std_ci95_high', 'variance'}`` from
        :func:`~gyro_nodes.core.identify.predict` (None: no identified model).
    empirical : dict, optional
        ``{'std', 'std_ci95_low', 'std_ci95_high'}`` from replaying the record.
    roll : RollProcess, optional
        The identified roll, for ``model_above_nyquist``.
    noise_variance : float
        The identified white measurement noise of the angle (rad^2): its share of the
        Welch integral (``welch_noise_share``: ``sum |H|^2 P_n df`` with the flat
        ``P_n = 2 noise_variance step_s``), which the model leaves out.

    Returns
    -------
    dict
        ``empirical``, ``predicted``, ``welch`` (each with ``std`` and its interval),
        ``model_above_nyquist``, ``welch_top_band``, ``resolved``, and ``agreement`` per
        pair (``empirical_vs_predicted`` ...), None where a number or interval is missing or
        the channel is not resolved (the raw comparison is kept under ``agreement_raw``).
    """
    sp = spectral_channel(est, instrument, channel)
    noise_share = None
    if noise_variance and sp['variance'] > 0:
        Hn = channel_response(instrument, channel, 2 * math.pi * est.f_hz)
        pn = np.full(est.f_hz.size, 2.0 * noise_variance * est.step_s)
        pn[0] /= 2.0
        pn[-1] /= 2.0
        noise_share = float(np.sum(np.abs(Hn) ** 2 * pn) * est.df_hz) / sp['variance']
    above = None
    if roll is not None and predicted is not None and predicted.get('variance'):
        above = model_above_nyquist(roll, instrument, channel, 2 * math.pi * est.nyquist_hz,
                                    None if _product_parts(instrument, channel)
                                    else predicted['variance'])
    top, bottom = sp['welch_top_band'], sp['welch_bottom_band']
    why = []
    if above is not None and above > UNRESOLVED_FRACTION:
        why.append(f'{100 * above:.3g} % of the predicted variance is above the Nyquist '
                   'frequency or folded below it')
    if top is not None and top > UNRESOLVED_FRACTION:
        why.append(f'{100 * top:.3g} % of the Welch integral is in the top '
                   f'{100 * TOP_BAND:g} % of the band (not decayed at the Nyquist frequency)')
    if bottom is not None and bottom > UNRESOLVED_FRACTION:
        why.append(f'{100 * bottom:.3g} % of the Welch integral is in its two lowest bins '
                   f'(the channel is slower than a {est.segment_s:.4g} s segment resolves)')
    resolved = not why

    def triple(d):
        if not d or d.get('std') is None:
            return (None, None, None)
        return (d['std'], d.get('std_ci95_low'), d.get('std_ci95_high'))

    nums = {'empirical': triple(empirical), 'predicted': triple(predicted),
            'welch': (sp['std'], sp['std_ci95_low'], sp['std_ci95_high'])}
    raw = {f'{a}_vs_{b}': agree(nums[a], nums[b])
           for a, b in (('empirical', 'predicted'), ('empirical', 'welch'),
                        ('predicted', 'welch'))}
    out = {k: {'std': v[0], 'std_ci95_low': v[1], 'std_ci95_high': v[2]}
           for k, v in nums.items()}
    out['welch'].update(dof=sp['dof'], variance=sp['variance'])
    for k in ('variance_linear', 'variance_product'):
        if k in sp:
            out['welch'][k] = sp[k]
    out.update(model_above_nyquist=above, welch_top_band=top, welch_bottom_band=bottom,
               welch_noise_share=noise_share,
               resolved=resolved, unresolved_reasons=why,
               agreement_raw=raw,
               agreement={k: (None if v is None or not resolved else v['agree'])
                          for k, v in raw.items()})
    return out
