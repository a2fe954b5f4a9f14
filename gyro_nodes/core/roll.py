"""Ship roll: the irregular (random) roll of MODELS.md 1.1/1.2 and regular roll of 1.3.

The irregular roll is the output of the shaping filter

    r'' + 2 mu r' + nu^2 r = sigma_w w(t),   sigma_w^2 = 4 mu nu^2 D

with ``r = theta`` in the angle form and ``r = u = theta'`` in the rate form. Its state
``(r, r')`` is generated exactly at any step (section 1.4).
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .errors import ParameterError
from .kernel import CompiledPass, standard_normals

__all__ = ['ROLL_DEFAULTS', 'RollProcess', 'RollGenerator', 'sample_roll']

#: Paper defaults by form (MODELS.md section 4).
ROLL_DEFAULTS = {
    'angle': {'variance': 0.03, 'mu': 0.1, 'nu': 0.8},
    'rate': {'variance': 22.1e-4, 'mu': 0.1, 'lam': 0.8},
    'harmonic': {'amplitude': math.radians(10.0), 'omega': 0.8, 'phase': 0.0},
}

_KEYS = {
    'angle': {'form', 'variance', 'mu', 'lam', 'nu'},
    'rate': {'form', 'variance', 'mu', 'lam', 'nu'},
    'harmonic': {'form', 'amplitude', 'omega', 'phase'},
}


def _positive(name, value):
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ParameterError(name, value, 'must be a finite number > 0')
    return value


@dataclass(frozen=True)
class RollProcess:
    """A roll model with validated parameters.

    Parameters
    ----------
    form : {'angle', 'rate', 'harmonic'}
    variance : float
        ``D_theta`` (angle form, rad^2) or ``D_u`` (rate form, rad^2/s^2).
    mu : float
        Irregularity coefficient, 1/s, > 0.
    lam : float
        Dominant roll frequency, 1/s; ``nu^2 = lam^2 + mu^2``.
    amplitude, omega, phase : float
        Harmonic roll ``theta = amplitude sin(omega t + phase)``.

    Use :meth:`from_params` to build one from the names of MODELS.md section 4 (``lam`` or
    ``nu``, never both).
    """

    form: str = 'angle'
    variance: float = 0.03
    mu: float = 0.1
    lam: float = math.sqrt(0.8**2 - 0.1**2)
    amplitude: float = math.radians(10.0)
    omega: float = 0.8
    phase: float = 0.0

    @classmethod
    def from_params(cls, params=None, **kwargs):
        """Build from a mapping of section-4 names; unspecified ones take the form's default.

        Raises
        ------
        ParameterError
            Unknown key, both ``lam`` and ``nu``, or an impossible value.
        """
        p = dict(params or {})
        p.update(kwargs)
        form = str(p.get('form', 'angle'))
        if form not in _KEYS:
            raise ParameterError('form', form, "must be 'angle', 'rate' or 'harmonic'")
        unknown = sorted(set(p) - _KEYS[form])
        if unknown:
            raise ParameterError(
                unknown[0], p[unknown[0]],
                f'is not a parameter of the {form} roll (known: {sorted(_KEYS[form])})')
        if form == 'harmonic':
            d = dict(ROLL_DEFAULTS['harmonic'])
            d.update({k: v for k, v in p.items() if k != 'form'})
            amp = float(d['amplitude'])
            if not math.isfinite(amp) or amp < 0.0:
                raise ParameterError('amplitude', amp, 'must be a finite number >= 0')
            phase = float(d['phase'])
            if not math.isfinite(phase):
                raise ParameterError('phase', phase, 'must be finite')
            return cls(form='harmonic', variance=0.0, mu=0.0, lam=0.0, amplitude=amp,
                       omega=_positive('omega', d['omega']), phase=phase)
        if 'lam' in p and 'nu' in p:
            raise ParameterError('nu', p['nu'], 'give lam or nu, not both')
        d = dict(ROLL_DEFAULTS[form])
        if 'lam' in p or 'nu' in p:
            d.pop('lam', None)
            d.pop('nu', None)
        d.update({k: v for k, v in p.items() if k != 'form'})
        variance = float(d['variance'])
        if not math.isfinite(variance) or variance < 0.0:
            raise ParameterError('variance', variance, 'must be a finite number >= 0')
        mu = _positive('mu', d['mu'])
        if 'nu' in d:
            nu = _positive('nu', d['nu'])
            if nu <= mu:
                raise ParameterError(
                    'nu', nu, f'must exceed mu = {mu} (lam = sqrt(nu^2 - mu^2) > 0)')
            lam = math.sqrt(nu * nu - mu * mu)
        else:
            lam = _positive('lam', d['lam'])
        return cls(form=form, variance=variance, mu=mu, lam=lam, amplitude=0.0,
                   omega=0.0, phase=0.0)

    # -- derived ---------------------------------------------------------------
    @property
    def nu(self):
        return math.hypot(self.lam, self.mu)

    @property
    def is_random(self):
        return self.form != 'harmonic'

    @property
    def sigma_w(self):
        """Intensity of the white noise driving the shaping filter."""
        return math.sqrt(4.0 * self.mu * self.nu**2 * self.variance)

    def shaping_filter(self):
        """``(F, G)`` of ``x' = F x + G w`` for the state ``x = (r, r')``.

        For harmonic roll ``G = 0`` and ``F`` is the undamped oscillator at ``omega``.
        """
        if self.is_random:
            F = np.array([[0.0, 1.0], [-self.nu**2, -2.0 * self.mu]])
            G = np.array([0.0, self.sigma_w])
        else:
            F = np.array([[0.0, 1.0], [-self.omega**2, 0.0]])
            G = np.zeros(2)
        return F, G

    def stationary_covariance(self):
        """``P = diag(D, nu^2 D)`` of the state ``(r, r')`` (section 1.4)."""
        if not self.is_random:
            raise ParameterError('form', self.form, 'harmonic roll has no covariance')
        return np.diag([self.variance, self.nu**2 * self.variance])

    def correlation(self, tau):
        """``K_r(tau) = D exp(-mu|tau|) (cos(lam tau) + (mu/lam) sin(lam|tau|))``."""
        tau = np.abs(np.asarray(tau, dtype=float))
        return self.variance * np.exp(-self.mu * tau) * (
            np.cos(self.lam * tau) + (self.mu / self.lam) * np.sin(self.lam * tau))

    def rate_correlation(self, tau):
        """Correlation of ``r'``.

        ``D nu^2 exp(-mu|tau|)(cos(lam tau) - (mu/lam) sin(lam|tau|))`` (Rivkin 4.15/4.16).
        """
        tau = np.abs(np.asarray(tau, dtype=float))
        return self.variance * self.nu**2 * np.exp(-self.mu * tau) * (
            np.cos(self.lam * tau) - (self.mu / self.lam) * np.sin(self.lam * tau))

    def spectral_density(self, w):
        """Spectrum of ``r`` in the (1/2pi) convention: ``D = (1/2pi) Int S dw``."""
        w = np.asarray(w, dtype=float)
        nu2 = self.nu**2
        den = (w * w - nu2) ** 2 + 4.0 * self.mu**2 * w * w
        return self.variance * 4.0 * self.mu * nu2 / den

    def harmonic_state(self, t):
        """``(theta, theta')`` of the regular roll at times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        ph = self.omega * t + self.phase
        return np.stack([self.amplitude * np.sin(ph),
                         self.amplitude * self.omega * np.cos(ph)], axis=-1)

    def as_dict(self):
        """Resolved parameters by section-4 names, with derived quantities."""
        if self.is_random:
            return {'form': self.form, 'variance': self.variance, 'mu': self.mu,
                    'lam': self.lam, 'nu': self.nu, 'std': math.sqrt(self.variance),
                    'sigma_w': self.sigma_w}
        return {'form': 'harmonic', 'amplitude': self.amplitude, 'omega': self.omega,
                'phase': self.phase, 'period_s': 2.0 * math.pi / self.omega}


def exact_noise_discretization(F, G, dt):
    """``(Phi, Qd)`` of ``x' = F x + G w`` over a step ``dt`` (Van Loan's method).

    ``Qd = Int_0^dt expm(F s) G G' expm(F' s) ds`` is computed from one matrix exponential,
    which keeps its accuracy at small ``dt`` where ``P - Phi P Phi'`` would cancel. That
    exponential holds ``expm(-F dt)``, which for a step much longer than the fastest time
    constant (a gyrotachometer's 8 ms at a 1 s step: ``e^120``) swamps ``Qd`` in rounding;
    so for ``||F dt|| > 1`` it is taken over ``h = dt / 2^s`` with ``||F h|| <= 1`` and
    doubled, ``Qd(2h) = Qd(h) + Phi(h) Qd(h) Phi(h)'``, a sum of positive terms.
    """
    n = F.shape[0]
    norm = np.max(np.sum(np.abs(F), axis=0)) * dt if n else 0.0
    s = max(0, int(np.ceil(np.log2(norm)))) if norm > 1.0 else 0
    h = dt / 2.0**s
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = np.outer(G, G)
    M[n:, n:] = F.T
    E = expm(M * h)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    Qd = 0.5 * (Qd + Qd.T)
    if s == 0:
        return Phi, Qd
    for _ in range(s):
        Qd = Qd + Phi @ Qd @ Phi.T
        Qd = 0.5 * (Qd + Qd.T)
        Phi = Phi @ Phi
    return expm(F * dt), Qd


def scaled_eigh(Q):
    """``(d, w, V)`` with ``Q = D V diag(w) V' D``, ``D = diag(d)`` the square roots of
    ``Q``'s diagonal: the decomposition is done on the states divided by their sizes, so
    that its rounding is relative to each state's own (a small instrument error beside the
    roll keeps its digits), and ``w`` is clipped at 0."""
    d = np.sqrt(np.clip(np.diag(Q), 0.0, None))
    d[d == 0] = 1.0
    Qs = Q / np.outer(d, d)
    w, V = np.linalg.eigh(0.5 * (Qs + Qs.T))
    return d, np.clip(w, 0.0, None), V


def scaled_sqrt(Q):
    """A factor ``L`` with ``L L' = Q`` (symmetric positive semidefinite), rounded relative
    to each state's size (:func:`scaled_eigh`)."""
    d, w, V = scaled_eigh(Q)
    return d[:, None] * (V * np.sqrt(w))


class RollGenerator:
    """Exact streaming sampler of the roll state at a fixed step.

    ``x[k+1] = Phi x[k] + q[k]``, ``q ~ N(0, Qd)``, ``x[0] ~ N(0, P)`` (section 1.4): the samples
    are stationary from the first one and have the exact correlation at every lag. Samples
    are produced in order from ``rng``, so ``next(a); next(b)`` gives the same samples as
    ``next(a + b)``.

    Parameters
    ----------
    roll : RollProcess
    dt : float
        Sample step, s.
    rng : numpy.random.Generator
        Source of randomness (unused for harmonic roll).
    t0 : float
        Time of the first sample, s.
    """

    def __init__(self, roll, dt, rng=None, t0=0.0):
        self.roll = roll
        self.dt = _positive('dt', dt)
        self.rng = rng if rng is not None else np.random.default_rng()
        self._k = 0
        self.t0 = float(t0)
        if roll.is_random:
            F, G = roll.shaping_filter()
            self.Phi, Qd = exact_noise_discretization(F, G, self.dt)
            self._Lq = scaled_sqrt(Qd)
            self._L0 = scaled_sqrt(roll.stationary_covariance())
            # x[k] = Phi x[k-1] + Lq z[k], z[k] two standard normals from the ziggurat, in
            # one compiled pass (gyro_nodes.core.kernel) that carries x across calls: the
            # split of the samples into calls changes no bit
            self._rec = CompiledPass(self.Phi, self._Lq, np.eye(2))
            self._x = None

    @property
    def samples_produced(self):
        return self._k

    def next(self, n):
        """Times (n,) and states ``(r, r')`` (n, 2) of the next ``n`` samples, as ``(t, x)``."""
        n = int(n)
        if n < 0:
            raise ValueError(f'n should be >= 0, got {n}')
        t = self.t0 + self.dt * np.arange(self._k, self._k + n)
        if not self.roll.is_random:
            self._k += n
            return t, self.roll.harmonic_state(t)
        x = np.empty((n, 2))
        if n == 0:
            return t, x
        start = 0
        if self._x is None:
            self._x = self._L0 @ standard_normals(self.rng, 2)
            x[0] = self._x
            start = 1
        if n > start:
            self._rec.run_noise(self.rng, self._x, n - start, ((x[start:], 0, 2),))
        self._k += n
        return t, x


def sample_roll(roll, n, dt, rng):
    """Convenience: ``n`` exact samples ``(t, x)`` of ``roll`` at step ``dt``."""
    return RollGenerator(roll, dt, rng).next(n)
