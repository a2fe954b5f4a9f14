"""Ship roll: the irregular (random) roll of MODELS.md 1.1/1.2 and regular roll of 1.3.

The irregular roll is the output of the shaping filter

    r'' + 2 mu r' + nu^2 r = sigma_w w(t),   sigma_w^2 = 4 mu nu^2 D

with ``r = theta`` in the angle form and ``r = u = theta'`` in the rate form. Its state
``(r, r')`` is generated exactly at any step (section 1.4).

The ``spectrum`` form is a real sea: ``theta = sum_i theta_i``, a sum of K >= 1 independent
angle-form components (each the filter above with its own ``D_i, mu_i, lam_i`` and its own
white noise ``w_i``), so that

    K_theta(tau) = sum_i D_i exp(-mu_i|tau|) (cos lam_i tau + (mu_i/lam_i) sin lam_i|tau|)

Its state is ``(theta_1, theta_1', ..., theta_K, theta_K')`` (2K), the angle is the sum of
the first states and the rate the sum of the second (:meth:`RollProcess.output_rows`).
Optionally it carries ``noise_variance``, the variance of a white measurement noise on the
angle. That noise is a property of the IMU that measures the roll, not of the ship's
motion: the theory, the simulations and every instrument computation here use the motion
only; :meth:`RollGenerator.next_measured` adds it to the angle a roll generator publishes
(from a random stream of its own, so the motion's samples do not depend on it), and the
identification fits it.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .errors import ParameterError
from .kernel import MAX_DIM, CompiledPass, standard_normals

__all__ = ['ROLL_DEFAULTS', 'ROLL_FORMS', 'RollProcess', 'RollGenerator', 'sample_roll',
           'noise_gram']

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
    'spectrum': {'form', 'variance', 'mu', 'lam', 'nu', 'noise_variance'},
}

#: The roll forms :meth:`RollProcess.from_params` accepts.
ROLL_FORMS = ('angle', 'rate', 'harmonic', 'spectrum')


def noise_gram(G):
    """``G G'`` of a noise input: ``G`` (n,) drives the state with one unit white noise,
    ``G`` (n, m) with ``m`` independent ones (the spectrum form's components)."""
    G = np.asarray(G, dtype=float)
    return np.outer(G, G) if G.ndim == 1 else G @ G.T


def _component_values(name, value):
    """A per-component parameter as a tuple of floats (a scalar is one component)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, value, 'must be a number or a sequence of numbers, one '
                             'per component') from None
    if arr.ndim > 1:
        raise ParameterError(name, value, f'must be a flat sequence (one value per '
                             f'component), got shape {arr.shape}')
    return tuple(float(v) for v in np.atleast_1d(arr))


def _spectrum_components(p):
    """The angle-form components of a ``spectrum`` roll from the mapping ``p``."""
    if 'lam' in p and 'nu' in p:
        raise ParameterError('nu', p['nu'], 'give lam or nu, not both')
    freq = 'lam' if 'lam' in p else 'nu'
    for name in ('variance', 'mu', freq):
        if name not in p:
            raise ParameterError(name, None, 'is required by the spectrum roll (one value per '
                                 'component; lam or nu)' if name == freq else
                                 'is required by the spectrum roll (one value per component)')
    values = {n: _component_values(n, p[n]) for n in ('variance', 'mu', freq)}
    K = len(values['variance'])
    if K == 0:
        raise ParameterError('variance', p['variance'], 'the spectrum roll needs at least one '
                             'component (K >= 1)')
    for n in ('mu', freq):
        if len(values[n]) != K:
            raise ParameterError(n, p[n], f'has {len(values[n])} components, variance has {K} '
                                 '(give one value per component)')
    comps = []
    for i in range(K):
        sub = {'form': 'angle', 'variance': values['variance'][i], 'mu': values['mu'][i],
               freq: values[freq][i]}
        try:
            comps.append(RollProcess.from_params(sub))
        except ParameterError as e:
            raise ParameterError(f'{e.name}[{i}]', e.value,
                                 f'{e.reason} (component {i} of the spectrum)') from None
    return tuple(comps)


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
    components : tuple of RollProcess
        Spectrum form: its K >= 1 independent angle-form components (empty otherwise).
        ``variance`` is then their sum, and ``mu = lam = 0`` (per component only).
    noise_variance : float
        Spectrum form: variance (rad^2) of a white measurement noise on the angle, a
        property of the IMU, excluded from every motion quantity (module notes).

    Use :meth:`from_params` to build one from the names of MODELS.md section 4 (``lam`` or
    ``nu``, never both); the spectrum form takes one value per component of ``variance``,
    ``mu``, ``lam`` (or ``nu``) and an optional ``noise_variance`` (default 0).
    """

    form: str = 'angle'
    variance: float = 0.03
    mu: float = 0.1
    lam: float = math.sqrt(0.8**2 - 0.1**2)
    amplitude: float = math.radians(10.0)
    omega: float = 0.8
    phase: float = 0.0
    components: tuple = ()
    noise_variance: float = 0.0

    @classmethod
    def from_params(cls, params=None, **kwargs):
        """Build from a mapping of section-4 names; unspecified ones take the form's default.

        Raises
        ------
        ParameterError
            Unknown key, both ``lam`` and ``nu``, or an impossible value. For the
            spectrum form the name carries the component index (``mu[1]``); its
            ``variance``, ``mu`` and ``lam``/``nu`` have no default and must have one value
            per component each.
        """
        p = dict(params or {})
        p.update(kwargs)
        form = str(p.get('form', 'angle'))
        if form not in _KEYS:
            raise ParameterError('form', form,
                                 "must be 'angle', 'rate', 'harmonic' or 'spectrum'")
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
        if form == 'spectrum':
            comps = _spectrum_components(p)
            nv = p.get('noise_variance', 0.0)
            try:
                nv = float(nv)
            except (TypeError, ValueError):
                raise ParameterError('noise_variance', nv, 'must be a number') from None
            if not math.isfinite(nv) or nv < 0.0:
                raise ParameterError('noise_variance', nv, 'must be a finite number >= 0')
            return cls(form='spectrum', variance=math.fsum(c.variance for c in comps),
                       mu=0.0, lam=0.0, amplitude=0.0, omega=0.0, phase=0.0,
                       components=comps, noise_variance=nv)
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
    def base(self):
        """What drives the instruments: ``'rate'`` (u) in the rate form, else ``'angle'``
        (theta, theta'; the spectrum form's sums of its components)."""
        return 'rate' if self.form == 'rate' else 'angle'

    @property
    def K(self):
        """Number of independent components (1 for the angle and rate forms)."""
        return len(self.components) if self.form == 'spectrum' else 1

    @property
    def state_dim(self):
        """Size of the shaping filter's state: 2 per component."""
        return 2 * len(self.components) if self.form == 'spectrum' else 2

    def output_rows(self):
        """``R`` (2, state_dim) with ``(r, r') = R x``: the identity, or for the spectrum
        form the sums of the components' first and second states."""
        if self.form != 'spectrum':
            return np.eye(2)
        R = np.zeros((2, self.state_dim))
        R[0, 0::2] = 1.0
        R[1, 1::2] = 1.0
        return R

    @property
    def sigma_w(self):
        """Intensity of the white noise driving the shaping filter (spectrum form: see
        :meth:`shaping_filter`, one per component)."""
        if self.form == 'spectrum':
            raise ParameterError('form', 'spectrum', 'has one sigma_w per component '
                                 '(components[i].sigma_w)')
        return math.sqrt(4.0 * self.mu * self.nu**2 * self.variance)

    def shaping_filter(self):
        """``(F, G)`` of ``x' = F x + G w`` for the state ``x = (r, r')``.

        For harmonic roll ``G = 0`` and ``F`` is the undamped oscillator at ``omega``. For
        the spectrum form ``F`` (2K, 2K) is block diagonal, one block per component, and
        ``G`` (2K, K) has a column per component: K independent unit white noises, so
        ``G G'`` (:func:`noise_gram`) is block diagonal too and ``G[:, i]`` is
        ``sigma_w,i`` on component i's second state.
        """
        if self.form == 'spectrum':
            K = len(self.components)
            F = np.zeros((2 * K, 2 * K))
            G = np.zeros((2 * K, K))
            for i, c in enumerate(self.components):
                Fi, Gi = c.shaping_filter()
                F[2 * i:2 * i + 2, 2 * i:2 * i + 2] = Fi
                G[2 * i:2 * i + 2, i] = Gi
            return F, G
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
        if self.form == 'spectrum':
            return _block_diag([c.stationary_covariance() for c in self.components])
        return np.diag([self.variance, self.nu**2 * self.variance])

    def discretization(self, dt):
        """``(Phi, Qd)`` of the exact step ``dt`` of the state (MODELS.md 1.4), by Van
        Loan's method; the spectrum form's per component (block diagonal)."""
        if self.form == 'spectrum':
            parts = [c.discretization(dt) for c in self.components]
            return (_block_diag([a for a, _ in parts]), _block_diag([q for _, q in parts]))
        F, G = self.shaping_filter()
        return exact_noise_discretization(F, G, dt)

    def correlation(self, tau):
        """``K_r(tau) = D exp(-mu|tau|) (cos(lam tau) + (mu/lam) sin(lam|tau|))`` (spectrum
        form: the sum over the components)."""
        if self.form == 'spectrum':
            return sum(c.correlation(tau) for c in self.components)
        tau = np.abs(np.asarray(tau, dtype=float))
        return self.variance * np.exp(-self.mu * tau) * (
            np.cos(self.lam * tau) + (self.mu / self.lam) * np.sin(self.lam * tau))

    def rate_correlation(self, tau):
        """Correlation of ``r'``.

        ``D nu^2 exp(-mu|tau|)(cos(lam tau) - (mu/lam) sin(lam|tau|))`` (Rivkin 4.15/4.16);
        spectrum form: the sum over the components.
        """
        if self.form == 'spectrum':
            return sum(c.rate_correlation(tau) for c in self.components)
        tau = np.abs(np.asarray(tau, dtype=float))
        return self.variance * self.nu**2 * np.exp(-self.mu * tau) * (
            np.cos(self.lam * tau) - (self.mu / self.lam) * np.sin(self.lam * tau))

    def spectral_density(self, w):
        """Spectrum of ``r`` in the (1/2pi) convention: ``D = (1/2pi) Int S dw`` (spectrum
        form: the sum over the components; the measurement noise is not in it)."""
        if self.form == 'spectrum':
            return sum(c.spectral_density(w) for c in self.components)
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
        """Resolved parameters by section-4 names, with derived quantities.

        The spectrum form gives lists, one value per component, of ``variance``, ``mu``,
        ``lam``, ``nu``, ``period_s`` (``2 pi / lam``) and ``sigma_w``, with ``form``,
        ``K``, ``noise_variance``, ``variance_total`` and ``std`` (of the sum).
        """
        if self.form == 'spectrum':
            cs = self.components
            return {'form': 'spectrum', 'K': len(cs),
                    'variance': [c.variance for c in cs], 'mu': [c.mu for c in cs],
                    'lam': [c.lam for c in cs], 'nu': [c.nu for c in cs],
                    'period_s': [2.0 * math.pi / c.lam for c in cs],
                    'sigma_w': [c.sigma_w for c in cs],
                    'noise_variance': self.noise_variance, 'variance_total': self.variance,
                    'std': math.sqrt(self.variance)}
        if self.is_random:
            return {'form': self.form, 'variance': self.variance, 'mu': self.mu,
                    'lam': self.lam, 'nu': self.nu, 'std': math.sqrt(self.variance),
                    'sigma_w': self.sigma_w}
        return {'form': 'harmonic', 'amplitude': self.amplitude, 'omega': self.omega,
                'phase': self.phase, 'period_s': 2.0 * math.pi / self.omega}


def check_simulable(roll, n_other=0):
    """Refuse a spectrum roll whose 2K states (with ``n_other`` instrument states) exceed
    what the compiled pass takes (:data:`~gyro_nodes.core.kernel.MAX_DIM`)."""
    if roll.is_random and roll.state_dim + n_other > MAX_DIM:
        raise ParameterError('variance', roll.K, f'a spectrum of {roll.K} components takes '
                             f'{roll.state_dim} states (and the instrument {n_other}): more '
                             f'than the {MAX_DIM} the simulation takes')


def _block_diag(blocks):
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        k = b.shape[0]
        out[i:i + k, i:i + k] = b
        i += k
    return out


def exact_noise_discretization(F, G, dt):
    """``(Phi, Qd)`` of ``x' = F x + G w`` over a step ``dt`` (Van Loan's method).

    ``G`` is (n,) for one white noise or (n, m) for m independent ones.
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
    M[:n, n:] = noise_gram(G)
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
        self._noise_rng = None
        if roll.is_random:
            check_simulable(roll)
            self.Phi, Qd = roll.discretization(self.dt)
            self._Lq = scaled_sqrt(Qd)
            self._L0 = scaled_sqrt(roll.stationary_covariance())
            # x[k] = Phi x[k-1] + Lq z[k], z[k] standard normals (two per component) from the
            # ziggurat, in one compiled pass (gyro_nodes.core.kernel) that carries x across
            # calls: the split of the samples into calls changes no bit; its outputs are
            # (r, r'), the sums of the components' states in the spectrum form
            self._rec = CompiledPass(self.Phi, self._Lq, roll.output_rows())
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
            self._x = self._L0 @ standard_normals(self.rng, self._rec.order)
            x[0] = self._rec.C @ self._x
            start = 1
        if n > start:
            self._rec.run_noise(self.rng, self._x, n - start, ((x[start:], 0, 2),))
        self._k += n
        return t, x

    def next_measured(self, n):
        """As :meth:`next`, and the angle an IMU would publish: ``(t, x, theta_meas)``.

        ``theta_meas = theta + e``, ``e ~ N(0, noise_variance)`` independent from sample to
        sample (the spectrum form's measurement noise; ``theta_meas`` is ``x[:, 0]`` itself
        when there is none, and ``None`` in the rate form, which has no angle). The noise
        comes from a stream spawned from ``rng`` at the first call, so ``x`` is the same
        with or without it.
        """
        t, x = self.next(n)
        if self.roll.form == 'rate':
            return t, x, None
        nv = self.roll.noise_variance
        if nv <= 0.0:
            return t, x, x[:, 0].copy()
        if self._noise_rng is None:
            self._noise_rng = self.rng.spawn(1)[0]
        return t, x, x[:, 0] + math.sqrt(nv) * self._noise_rng.standard_normal(x.shape[0])


def sample_roll(roll, n, dt, rng):
    """Convenience: ``n`` exact samples ``(t, x)`` of ``roll`` at step ``dt``."""
    return RollGenerator(roll, dt, rng).next(n)
