"""The compass's product-forcing variance by a second route: spectra and convolution.

The deviation of the gyrocompass is driven, besides linearly by the roll, by the product
``f = theta'' gamma`` (MODELS.md 2.4). Its fluctuation adds almost all of the deviation's
variance (99.9 % for the paper example), and :mod:`gyro_nodes.core.theory` computes that
part in the time domain (``theory._quadratic_forcing_variance``: Isserlis, then integrals of
products of three matrix exponentials of the instrument's state space, as one Kronecker-sum
linear system). This module computes the same number in the frequency domain from the
equations of MODELS.md 2.4 alone, sharing neither the state space nor the method:

1. transfer functions written from the equations: the roll
   ``theta = sigma_w w / P(s)``, ``P(s) = s^2 + 2 mu s + nu^2``; ``a = theta'' = s^2 theta``;
   ``gamma = -c_r G(s) a`` with ``G(s) = (zeta s + n^2) / (s^2 + zeta s + n^2)``,
   ``c_r = r cos(psi) / g``; the deviation's response to ``f`` (eliminating ``y`` and ``z``
   from the first three equations)
   ``H_f(s) = K1 kappa (s + rho F) / (s^3 + F s^2 + k^2 s + rho k^2 F)``,
   ``kappa = k^2 / (U cos phi)``, ``K1 = kappa r sin(psi) / g``;
2. the spectrum of the fluctuation of the product of the jointly Gaussian ``a`` and
   ``gamma`` (Isserlis in the frequency domain: a convolution of their auto- and
   cross-spectra),
   ``S_f(w) = (1/2pi) Int [S_aa(v) S_gg(w - v) + S_ag(v) S_ga(w - v)] dv``
   ``       = (c_r^2/2pi) Int S_a(v) S_a(w - v) [|G(w - v)|^2 + Re(G(w - v) conj G(v))] dv``,
   ``S_a(v) = sigma_w^2 v^4 / |P(jv)|^2`` (its white part, ``S_a -> sigma_w^2``, is in the
   integral);
3. ``Var = (1/2pi) Int |H_f(jw)|^2 S_f(w) dw``, by adaptive quadrature of both integrals.

The linear (Gaussian) part and the product part are uncorrelated (a third moment of a
Gaussian), so the deviation's variance is their sum. The product's mean (the
intercardinal deviation ``x*``) is not part of ``S_f``.

Hand-written because no library computes the spectrum of a product of correlated
Gaussian processes through a rational filter. The integrals are composite Gauss-Legendre
rules (numpy's nodes) rather than ``scipy.integrate.quad``: the inner convolution is
needed at every node of the outer integral, and a vectorized fixed rule on graded pieces
is two orders of magnitude faster than nested adaptive quadrature, with an error estimate
from the same rule at half the points.
"""

import math

import numpy as np

from .errors import ParameterError

__all__ = ['product_forcing_spectrum', 'product_forcing_variance_spectral']

#: Gauss-Legendre rule on every piece; the error estimate compares it with half as many
#: points.
_NODES = 32


class _Compass:
    """The transfer functions of MODELS.md 2.4 for one roll and one compass."""

    def __init__(self, roll, instrument):
        if getattr(instrument, 'name', None) != 'gyrocompass':
            raise ParameterError('model', getattr(instrument, 'name', instrument),
                                 'the product forcing is only the gyrocompass one')
        if roll.form != 'angle':
            raise ParameterError('form', roll.form, 'the compass is driven by the roll '
                                 'angle (angle-form roll)')
        p = instrument.params
        if p['zeta'] <= 0.0:
            raise ParameterError('zeta', p['zeta'], 'the gyrosphere oscillation must be '
                                 'damped for a stationary variance')
        self.mu, self.nu = float(roll.mu), float(roll.nu)
        self.sw2 = 4.0 * self.mu * self.nu**2 * float(roll.variance)
        psi = math.radians(p['psi_deg'])
        ucos = p['U'] * math.cos(math.radians(p['lat_deg']))
        self.kappa = p['k'] ** 2 / ucos
        self.K1 = self.kappa * p['r'] * math.sin(psi) / p['g']
        self.cr = p['r'] * math.cos(psi) / p['g']
        self.n, self.zeta = p['n'], p['zeta']
        self.F, self.rho, self.k = p['F'], p['rho'], p['k']

    def S_a(self, v):
        """Spectrum of ``theta''``: ``sigma_w^2 v^4 / |P(jv)|^2``."""
        v2 = v * v
        return self.sw2 * v2 * v2 / ((self.nu**2 - v2) ** 2 + 4.0 * self.mu**2 * v2)

    def H2(self, w):
        """``|H_f(jw)|^2``, the deviation's response to ``f``."""
        s = 1j * w
        num = self.K1 * self.kappa * (s + self.rho * self.F)
        den = s**3 + self.F * s**2 + self.k**2 * s + self.rho * self.k**2 * self.F
        return abs(num / den) ** 2

    def features(self):
        """Frequencies at which the roll, ``G`` and ``H_f`` have their features."""
        pts = {self.nu, math.sqrt(max(self.nu**2 - self.mu**2, 0.0)), self.n, self.zeta,
               self.k, self.F, self.mu}
        return sorted(v for v in pts if v > 0.0)


def _rule(npts):
    x, w = np.polynomial.legendre.leggauss(npts)
    return x, w


def _graded_edges(centres, widths, span):
    """Edges that grade geometrically (ratio 2) away from each centre, out to ``span``;
    edges closer than a fifth of the smallest width to a kept one are merged."""
    edges = set()
    for c in centres:
        edges.add(c)
        for w in widths:
            d = w
            while d < span:
                edges.update((c - d, c + d))
                d *= 2.0
    merge = 0.2 * min(widths)
    kept = []
    for e in sorted(edges):
        if not kept or e - kept[-1] >= merge:
            kept.append(e)
    return np.array(kept)


def _line_integral(f, edges, npts):
    """``Int f`` over the real line: Gauss-Legendre on each piece, the tails mapped by
    ``v = edge (1 + (1 - t) / t)`` onto ``t in (0, 1]`` (the integrand decays like
    ``1/v^2`` there)."""
    x, w = _rule(npts)
    a, b = edges[:-1], edges[1:]
    h = 0.5 * (b - a)
    nodes = (0.5 * (a + b))[:, None] + h[:, None] * x[None, :]
    total = float(np.sum(f(nodes.ravel()).reshape(nodes.shape) * (h[:, None] * w[None, :])))
    t = 0.5 * (x + 1.0)                    # (0, 1)
    wt = 0.5 * w
    for edge in (edges[-1], edges[0]):
        v = edge / t
        total += float(np.sum(f(v) * wt * abs(edge) / (t * t)))
    return total


def _spectrum(c, w, npts=_NODES):
    """``S_f(w)`` by the convolution integral (module docstring)."""
    n2, zeta = c.n**2, c.zeta

    def G(v):
        return (n2 + 1j * zeta * v) / (n2 - v * v + 1j * zeta * v)

    def f(v):
        u = w - v
        gu = G(u)
        return c.S_a(v) * c.S_a(u) * (np.abs(gu) ** 2 + (gu * np.conj(G(v))).real)

    lam = math.sqrt(max(c.nu**2 - c.mu**2, 0.0))
    centres = sorted({0.0, w, lam, -lam, w + lam, w - lam, c.n, -c.n, w + c.n, w - c.n})
    span = 8.0 * (abs(w) + c.n + c.nu + c.zeta)
    edges = _graded_edges(centres, (c.mu, c.zeta), span)
    return c.cr**2 / (2.0 * math.pi) * _line_integral(f, edges, npts)


def product_forcing_spectrum(roll, instrument, w):
    """Spectrum of the fluctuation of ``theta'' gamma`` at frequency ``w`` (1/2pi convention).

    Parameters
    ----------
    roll : RollProcess
        Angle-form roll.
    instrument : Gyrocompass
        Damped (``zeta > 0``).
    w : float
        Frequency (rad/s).

    Returns
    -------
    float
        ``S_f(w)``: ``Var[f]`` would be ``(1/2pi) Int S_f`` (infinite: ``S_f`` tends to the
        white level ``sigma_w^2 Var[gamma]``).

    Notes
    -----
    ``S_f(w) = (c_r^2/2pi) Int S_a(v) S_a(w - v) [|G(w - v)|^2 + Re(G(w - v) conj G(v))] dv``
    (module docstring).
    """
    return _spectrum(_Compass(roll, instrument), float(w))


def _variance(c, npts):
    def g(ws):
        return np.array([c.H2(w) * _spectrum(c, w, npts) for w in ws])

    feats = c.features()
    # the half-line, graded geometrically from well below the compass's slowest feature to
    # the roll's scale; beyond it |H_f|^2 falls like w^-4 and the tail is mapped
    lo, hi = 0.01 * min(feats), 10.0 * c.mu
    edges = [0.0]
    e = lo
    while e < hi:
        edges.append(e)
        e *= 2.0
    edges = np.array(edges + [hi])
    x, w = _rule(npts)
    a, b = edges[:-1], edges[1:]
    h = 0.5 * (b - a)
    nodes = (0.5 * (a + b))[:, None] + h[:, None] * x[None, :]
    total = float(np.sum(g(nodes.ravel()).reshape(nodes.shape) * (h[:, None] * w[None, :])))
    t = 0.5 * (x + 1.0)
    total += float(np.sum(g(hi / t) * 0.5 * w * hi / (t * t)))
    return total / math.pi                # (1/2pi) Int over the line = (1/pi) Int_0^inf


def product_forcing_variance_spectral(roll, instrument):
    """Variance added to the compass deviation by the product forcing, in the frequency domain.

    Parameters
    ----------
    roll : RollProcess
        Angle-form roll (MODELS.md 1.1).
    instrument : Gyrocompass
        Damped gyrosphere oscillation (``zeta > 0``).

    Returns
    -------
    dict
        ``variance``: ``(1/2pi) Int |H_f(jw)|^2 S_f(w) dw`` (rad^2); ``error``: the change
        when both integrals use half as many points on every piece (an estimate of the
        error of the coarser rule, so a bound for this one); ``S_f0``: ``S_f(0)``.

    Raises
    ------
    ParameterError
        Not a gyrocompass, not an angle-form roll, or ``zeta = 0``.

    Notes
    -----
    Both integrals are composite Gauss-Legendre rules (32 points a piece) on pieces that
    grade geometrically (ratio 2) away from every feature of the integrand (the roll's
    peaks at ``+-lam``, the gyrosphere's at ``+-n``, shifted by ``w`` in the convolution;
    the compass's poles near ``k``), so that each piece is no longer than its distance to
    the nearest pole and the rule converges geometrically; the tails are mapped onto
    ``(0, 1]``. Agrees with ``stationary_stats(...)['deviation']['variance_product']``
    (time domain, Kronecker sums) to about 1e-12 relative.

    References
    ----------
    Roitenberg 1960, eqs. 3.4, 3.12-3.14 (the spectra); MODELS.md 2.4.
    """
    c = _Compass(roll, instrument)
    fine = _variance(c, _NODES)
    coarse = _variance(c, _NODES // 2)
    return {'variance': fine, 'error': abs(fine - coarse), 'S_f0': _spectrum(c, 0.0)}
