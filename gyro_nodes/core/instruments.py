"""Instrument models of MODELS.md section 2 as linear systems driven by the roll.

Each model turns its section-4 parameters into an :class:`InputDerivativeSystem` from its
natural input (the roll rate ``u`` for the gyrotachometer, the roll angle ``theta`` for the
others) to its output channels. The gyrocompass also has the bilinear forcing
``K1 theta'' gamma`` of 2.4, exposed by :meth:`Gyrocompass.product_forcing`.
"""

import math

import numpy as np

from .errors import ParameterError, UnstableInstrumentError, finite_number
from .statespace import InputDerivativeSystem

__all__ = ['Instrument', 'Gyrotachometer', 'Gyrostabilizer', 'Gyropendulum', 'Gyrocompass',
           'MODELS', 'make_instrument', 'EARTH_RATE']

EARTH_RATE = 7.292115e-5


_num = finite_number


class Param:
    """Declaration of one instrument parameter: default, description and admissible range."""

    def __init__(self, default, description, low=None, high=None, low_open=True,
                 high_open=True):
        self.default = default
        self.description = description
        self.low, self.high = low, high
        self.low_open, self.high_open = low_open, high_open

    def check(self, name, value):
        value = _num(name, value)
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            rel = '>' if self.low_open else '>='
            raise ParameterError(name, value, f'must be {rel} {self.low}')
        if self.high is not None and (value >= self.high if self.high_open
                                      else value > self.high):
            rel = '<' if self.high_open else '<='
            raise ParameterError(name, value, f'must be {rel} {self.high}')
        return value

    def range_text(self):
        lo = '(' if self.low_open else '['
        hi = ')' if self.high_open else ']'
        a = '-inf' if self.low is None else repr(self.low)
        b = 'inf' if self.high is None else repr(self.high)
        return f'{lo}{a}, {b}{hi}'


class Instrument:
    """Base class: validated parameters, a linear system and derived quantities.

    Subclasses define ``name``, ``channels``, ``input_kind`` (``'angle'`` or ``'rate'``),
    ``PARAMS`` (name -> :class:`Param`), optional ``ALTERNATIVES`` (groups of names of which
    only one may be given) and ``_build``.
    """

    name = ''
    channels = ()
    input_kind = 'angle'
    PARAMS = {}
    ALTERNATIVES = ()
    #: channels that are defined but carry no velocity (JointState) meaning
    velocity_channels = ()

    def __init__(self, params=None, **kwargs):
        given = dict(params or {})
        given.update(kwargs)
        unknown = sorted(set(given) - set(self.PARAMS))
        if unknown:
            raise ParameterError(unknown[0], given[unknown[0]],
                                 f'is not a parameter of {self.name} '
                                 f'(known: {", ".join(self.PARAMS)})')
        for group in self.ALTERNATIVES:
            present = [k for k in group if k in given]
            if len(present) > 1:
                raise ParameterError(present[1], given[present[1]],
                                     f'give only one of {" or ".join(group)}')
        self.given = {k: self.PARAMS[k].check(k, v) for k, v in given.items()}
        self.params = self._resolve(self.given)
        self.system = self._build()
        self._check_stability(self.system.poles())

    def _check_stability(self, poles):
        if poles.size and np.max(poles.real) >= 0:
            worst = float(np.max(poles.real)) + 0.0       # no '-0' in the message
            name = self._blame()
            raise UnstableInstrumentError(
                name, self.params[name],
                f'makes {self.name} unstable (a pole has real part {worst:.3g} >= 0)')

    def _blame(self):
        """The given parameter whose return to its default alone restores stability.

        Falls back on the model's usual stability parameter when no single given value is
        to blame (the defaults are the stable paper examples).
        """
        for name in reversed(list(self.given)):
            rest = {k: v for k, v in self.given.items() if k != name}
            try:
                type(self)(rest)
            except UnstableInstrumentError:
                continue
            except ParameterError:
                continue
            return name
        return self._stability_param()

    # -- hooks ------------------------------------------------------------------
    def _resolve(self, given):
        out = {k: p.default for k, p in self.PARAMS.items() if p.default is not None}
        out.update(given)
        return out

    def _stability_param(self):
        return next(iter(self.PARAMS))

    def _build(self):
        raise NotImplementedError

    # -- public -----------------------------------------------------------------
    def derived(self):
        """Derived quantities (for JSON output)."""
        return {}

    def as_dict(self):
        d = dict(self.params)
        d.update(self.derived())
        return d

    def with_params(self, **changes):
        """A new instrument with some given parameters changed."""
        p = dict(self.given)
        for k, v in changes.items():
            for group in self.ALTERNATIVES:
                if k in group:
                    for other in group:
                        p.pop(other, None)
            p[k] = v
        return type(self)(p)

    def system_for(self, base):
        """The linear system from the roll base variable (``'angle'``: theta, ``'rate'``: u).

        Raises
        ------
        ParameterError
            For an angle-driven instrument under rate-form roll (MODELS.md 1.2: the angle
            is not stationary there, only rate-driven instruments are defined).
        """
        if base == self.input_kind:
            return self.system
        if base == 'angle' and self.input_kind == 'rate':
            return self.system.differentiated(1)
        raise ParameterError('form', 'rate', f'{self.name} is driven by the roll angle, which '
                             'is not stationary in the rate form (MODELS.md 1.2); use the '
                             'angle form')

    def channel_index(self, channel):
        try:
            return self.channels.index(channel)
        except ValueError:
            raise ParameterError('channel', channel,
                                 f'{self.name} has channels {", ".join(self.channels)}') from None

    def product_forcing(self):
        """``None``: the instrument is linear in the roll."""
        return None


# ----------------------------------------------------------------------------------
class Gyrotachometer(Instrument):
    """Rate gyro with electric spring (Rivkin): ``J0 beta'' + b beta' + c beta = H u``.

    Reading ``u_m = beta / k``, error ``e = u_m - u``; ``T = sqrt(J0/c)``,
    ``xi = b / (2 sqrt(J0 c))``, ``k = H / c`` (MODELS.md 2.1).
    """

    name = 'gyrotachometer'
    channels = ('error', 'reading')
    input_kind = 'rate'
    PARAMS = {
        'H': Param(10.2, 'angular momentum of the rotor (gf cm s)', 0.0),
        'J0': Param(0.035, 'moment of inertia about the output axis (gf cm s^2)', 0.0),
        'c': Param(494.0, 'stiffness of the electric spring (gf cm)', 0.0),
        'b': Param(5.1, 'damping coefficient (gf cm s)', 0.0, low_open=False),
        'T': Param(None, 'time constant sqrt(J0/c) (s)', 0.0),
        'xi': Param(None, 'relative damping b / (2 sqrt(J0 c))', 0.0, low_open=False),
        'k': Param(None, 'static gain H / c (s)', 0.0),
    }
    ALTERNATIVES = ()

    def __init__(self, params=None, **kwargs):
        given = dict(params or {})
        given.update(kwargs)
        phys = [k for k in ('H', 'J0', 'c', 'b') if k in given]
        norm = [k for k in ('T', 'xi', 'k') if k in given]
        if phys and norm:
            raise ParameterError(norm[0], given[norm[0]],
                                 f'give either H, J0, c, b or T, xi, k (also got {phys[0]})')
        super().__init__(given)

    def _resolve(self, given):
        if any(k in given for k in ('T', 'xi', 'k')):
            base = self._normalized(10.2, 0.035, 494.0, 5.1)
            base.update(given)
            return base
        p = {k: self.PARAMS[k].default for k in ('H', 'J0', 'c', 'b')}
        p.update(given)
        p.update(self._normalized(p['H'], p['J0'], p['c'], p['b']))
        return p

    @staticmethod
    def _normalized(H, J0, c, b):
        return {'T': math.sqrt(J0 / c), 'xi': b / (2.0 * math.sqrt(J0 * c)), 'k': H / c}

    def _stability_param(self):
        return 'xi' if 'xi' in self.given else 'b'

    def _build(self):
        T, xi, k = self.params['T'], self.params['xi'], self.params['k']
        A = [[0.0, 1.0], [-1.0 / T**2, -2.0 * xi / T]]
        B = [0.0, k / T**2]
        C = [[1.0 / k, 0.0], [1.0 / k, 0.0]]
        D = [-1.0, 0.0]
        return InputDerivativeSystem(A, B, C, D)

    def derived(self):
        T = self.params['T']
        return {'T': T, 'xi': self.params['xi'], 'k': self.params['k'], 'n': 1.0 / T}

    def harmonic_factors(self, omega, amplitude_rate):
        """Rivkin's harmonic quantities at roll frequency ``omega``, rate amplitude ``a_x``.

        Returns ``gamma`` (= A/k), ``e_a_percent``, ``e0`` (= a_x sin(phi)) and ``phi``.
        """
        T, xi = self.params['T'], self.params['xi']
        g = 1.0 / math.sqrt((1.0 - T**2 * omega**2) ** 2 + 4.0 * xi**2 * T**2 * omega**2)
        phi = -math.atan2(2.0 * xi * T * omega, 1.0 - T**2 * omega**2)
        return {'gamma': g, 'e_a_percent': (g - 1.0) * 100.0,
                'e0': amplitude_rate * abs(math.sin(phi)), 'phi_rad': phi}


# ----------------------------------------------------------------------------------
class Gyrostabilizer(Instrument):
    """Power gyrostabilizer (Roitenberg 1.1-1.22) with optional circuit time constants.

    With ``alpha = -(B/H) beta'`` (the integrated second equation) the minimal state is
    ``(beta, beta', beta'')`` plus one state per nonzero circuit time constant:

        -(A B / H) beta''' - H beta' - K i2 = a theta'' - zeta_f v,   v = alpha' - theta'
        K i2 = m beta / ((1 + tau1 D)(1 + tau2 D)) - (n - zeta_f) v / (1 + tau2 D)
    """

    name = 'gyrostabilizer'
    channels = ('alpha', 'beta')
    input_kind = 'angle'
    PARAMS = {
        'A': Param(50.0, 'moment of inertia of the stabilized platform about its axis', 0.0),
        'B': Param(0.04, 'moment of inertia of the gyro housing about the precession axis',
                   0.0),
        'H': Param(30.0, 'angular momentum of the gyro', 0.0),
        'm': Param(100.0, 'unloading-motor gain s chi K / (r1 r2)', 0.0, low_open=False),
        'n': Param(250.0, 'damping zeta_f + K c_e / r2', 0.0, low_open=False),
        'a': Param(5.0, 'inertial coupling j (j - 1) I', None),
        'tau1': Param(0.0, 'amplifier circuit time constant l1/r1 (s)', 0.0, low_open=False),
        'tau2': Param(0.0, 'motor armature time constant l2/r2 (s)', 0.0, low_open=False),
        'zeta_f': Param(0.0, 'viscous friction on the platform axis', 0.0, low_open=False),
    }

    def _resolve(self, given):
        p = super()._resolve(given)
        if p['zeta_f'] > p['n']:
            raise ParameterError('zeta_f', p['zeta_f'], f'must not exceed n = {p["n"]}')
        return p

    def _stability_param(self):
        return 'm'

    def _build(self):
        p = self.params
        A_, B_, H = p['A'], p['B'], p['H']
        m, n, a = p['m'], p['n'], p['a']
        t1, t2, zf = p['tau1'], p['tau2'], p['zeta_f']
        g = -H / (A_ * B_)          # beta''' = g (a theta'' - zeta_f v + K i2 + H beta')
        nb = B_ / H                 # v = -nb beta'' - theta'
        # states: beta, beta', beta'', [p1 if tau1], [p2, w2 if tau2]
        names = ['beta', 'beta1', 'beta2']
        if t1 > 0:
            names.append('p1')
        if t2 > 0:
            names += ['p2', 'w2']
        N = len(names)
        ix = {s: i for i, s in enumerate(names)}
        Aa = np.zeros((N, N))
        Bb = np.zeros((N, 3))      # columns: theta, theta', theta''
        Aa[0, 1] = 1.0
        Aa[1, 2] = 1.0
        # v = -nb beta'' - theta' as (state row, input row)
        v_state = np.zeros(N)
        v_state[ix['beta2']] = -nb
        v_in = np.array([0.0, -1.0, 0.0])
        src = ix['p1'] if t1 > 0 else ix['beta']
        if t1 > 0:
            Aa[ix['p1'], ix['beta']] = 1.0 / t1
            Aa[ix['p1'], ix['p1']] = -1.0 / t1
        if t2 > 0:
            Aa[ix['p2'], src] = 1.0 / t2
            Aa[ix['p2'], ix['p2']] = -1.0 / t2
            Aa[ix['w2']] += (n - zf) * v_state / t2
            Aa[ix['w2'], ix['w2']] -= 1.0 / t2
            Bb[ix['w2']] += (n - zf) * v_in / t2
            ki_state = np.zeros(N)
            ki_state[ix['p2']] = m
            ki_state[ix['w2']] = -1.0
            ki_in = np.zeros(3)
        else:
            ki_state = np.zeros(N)
            ki_state[src] = m
            ki_state -= (n - zf) * v_state
            ki_in = -(n - zf) * v_in
        row = ix['beta2']
        Aa[row] += g * (-zf * v_state + ki_state)
        Aa[row, ix['beta1']] += g * H          # the gyroscopic term -H beta' of the first eq.
        Bb[row] += g * (np.array([0.0, 0.0, a]) - zf * v_in + ki_in)
        C = np.zeros((2, N))
        C[0, ix['beta1']] = -nb     # alpha = -(B/H) beta'
        C[1, ix['beta']] = 1.0
        return InputDerivativeSystem(Aa, Bb, C)

    def derived(self):
        p = self.params
        return {'q': p['H'] / math.sqrt(p['A'] * p['B'])}


# ----------------------------------------------------------------------------------
class Gyropendulum(Instrument):
    """Plane gyro-pendulum (Roitenberg 2.1-2.20), parameters divided by ``H``.

    Full form (``A_H, B_H > 0``)::

        A_H alpha'' + beta' + lP_H alpha + M_H beta = a_H theta'' - n_H (alpha' - theta')
        B_H beta'' + E_H beta' - alpha' + x_H beta = 0

    Precession form (``A_H = B_H = 0``): the same equations without the inertia terms.
    """

    name = 'gyropendulum'
    channels = ('alpha', 'beta')
    input_kind = 'angle'
    PARAMS = {
        'lP_H': Param(0.02, 'pendulum moment l P / H (1/s)', 0.0),
        'x_H': Param(0.02, 'correction stiffness x / H (1/s)', 0.0),
        'M_H': Param(0.01, 'damping moment M / H (1/s)', 0.0, low_open=False),
        'E_H': Param(0.0, 'precession-axis damping E / H', 0.0, low_open=False),
        'n_H': Param(0.0, 'suspension-axis damping n / H', 0.0, low_open=False),
        'a_H': Param(None, 'inertial coupling a / H = lP_H r / g (s)', None),
        'r': Param(3.0, 'height of the instrument above the roll axis (m)', 0.0,
                   low_open=False),
        'g': Param(9.81, 'gravity (m/s^2)', 0.0),
        'A_H': Param(0.0, 'inertia A / H about the suspension axis (s)', 0.0, low_open=False),
        'B_H': Param(0.0, 'inertia B / H about the precession axis (s)', 0.0, low_open=False),
    }

    def _resolve(self, given):
        p = super()._resolve(given)
        if 'a_H' not in given:
            p['a_H'] = p['lP_H'] * p['r'] / p['g']
        if (p['A_H'] > 0) != (p['B_H'] > 0):
            bad = 'A_H' if p['A_H'] > 0 else 'B_H'
            raise ParameterError(bad, p[bad], 'give A_H and B_H both > 0 (full model) or '
                                 'both 0 (precession form)')
        return p

    def _stability_param(self):
        return 'x_H'

    def _build(self):
        p = self.params
        lP, x, M, E, n, a = (p[k] for k in ('lP_H', 'x_H', 'M_H', 'E_H', 'n_H', 'a_H'))
        AH, BH = p['A_H'], p['B_H']
        if AH > 0:
            # states alpha, alpha', beta, beta'
            Aa = np.array([
                [0.0, 1.0, 0.0, 0.0],
                [-lP / AH, -n / AH, -M / AH, -1.0 / AH],
                [0.0, 0.0, 0.0, 1.0],
                [0.0, 1.0 / BH, -x / BH, -E / BH]])
            Bb = np.zeros((4, 3))
            Bb[1] = [0.0, n / AH, a / AH]
            C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
            return InputDerivativeSystem(Aa, Bb, C)
        # mass-matrix form  Em z' = Az z + Bz (theta, theta', theta''),  z = (alpha, beta)
        Em = np.array([[n, 1.0], [-1.0, E]])
        Az = np.array([[-lP, -M], [0.0, -x]])
        Bz = np.array([[0.0, n, a], [0.0, 0.0, 0.0]])
        Einv = np.linalg.inv(Em)
        return InputDerivativeSystem(Einv @ Az, Einv @ Bz, np.eye(2))

    def derived(self):
        p = self.params
        sigma = p['n_H'] * p['E_H']
        zeta = p['x_H'] * p['n_H'] + p['lP_H'] * p['E_H'] + p['M_H']
        k = math.sqrt(p['x_H'] * p['lP_H'])
        return {'sigma': sigma, 'zeta': zeta, 'k': k, 'period_s': 2 * math.pi / k}


# ----------------------------------------------------------------------------------
class Gyrocompass(Instrument):
    """Two-rotor gyrocompass, intercardinal deviation (Roitenberg 3.1-3.24).

    States ``(x, y, z, gamma, gamma')``::

        y' + U cos(phi) x = K1 theta'' gamma
        x' - (k^2/(U cos phi)) (y + (1 - rho) z) = -K1 theta''
        z' + F z + F y = -F (r sin(psi)/g) theta''
        gamma'' + zeta gamma' + n^2 gamma = -(r cos(psi)/g) (zeta D + n^2) theta''

    Default ``rho = 0.1`` and ``F = 2.25e-3 1/s`` place the poles of
    ``D^3 + F D^2 + k^2 D + rho k^2 F`` at relative damping 0.965 or more for the paper's
    ``k`` (slowest time constant about 1900 s); they do not change the mean deviation
    ``x*``. Default ``Tn = 0.5 s`` with
    ``zeta_n = 0.2`` is the paper's short-period example (the long-period one, ``zeta = 0``,
    is undamped and has no stationary state).
    """

    name = 'gyrocompass'
    channels = ('deviation', 'gamma')
    input_kind = 'angle'
    PARAMS = {
        'k': Param(1.24e-3, 'undamped natural frequency of the compass (1/s)', 0.0),
        'Tk': Param(None, 'period of the compass 2 pi / k (s)', 0.0),
        'lat_deg': Param(60.0, 'latitude (deg)', -90.0, 90.0),
        'r': Param(2.0, 'height of the compass above the roll axis (m)', 0.0,
                   low_open=False),
        'psi_deg': Param(45.0, 'course (deg)', None),
        'n': Param(None, 'natural frequency of the gyrosphere west-end oscillation (1/s)',
                   0.0),
        'Tn': Param(0.5, 'period 2 pi / n of that oscillation (s)', 0.0),
        'zeta': Param(None, 'damping of that oscillation (1/s)', 0.0, low_open=False),
        'zeta_n': Param(0.2, 'zeta / n', 0.0, low_open=False),
        'rho': Param(0.1, 'damper coupling (0, 1)', 0.0, 1.0),
        'F': Param(2.25e-3, 'damper liquid time constant inverse (1/s)', 0.0),
        'g': Param(9.81, 'gravity (m/s^2)', 0.0),
        'U': Param(EARTH_RATE, 'Earth rate (rad/s)', 0.0),
    }
    ALTERNATIVES = (('k', 'Tk'), ('n', 'Tn'), ('zeta', 'zeta_n'))

    def _resolve(self, given):
        p = {k: v.default for k, v in self.PARAMS.items() if v.default is not None}
        for a, b in self.ALTERNATIVES:
            if a in given or b in given:
                p.pop(a, None)
                p.pop(b, None)
        p.update(given)
        if 'Tk' in p:
            p['k'] = 2 * math.pi / p['Tk']
        p['Tk'] = 2 * math.pi / p['k']
        if 'Tn' in p:
            p['n'] = 2 * math.pi / p['Tn']
        p['Tn'] = 2 * math.pi / p['n']
        if 'zeta_n' in p and 'zeta' not in p:
            p['zeta'] = p['zeta_n'] * p['n']
        p['zeta_n'] = p['zeta'] / p['n']
        if abs(p['lat_deg']) >= 90.0:
            raise ParameterError('lat_deg', p['lat_deg'], 'must be inside (-90, 90)')
        return p

    def _stability_param(self):
        return 'zeta' if 'zeta' in self.given else 'zeta_n'

    def _consts(self):
        p = self.params
        ucos = p['U'] * math.cos(math.radians(p['lat_deg']))
        kappa = p['k'] ** 2 / ucos
        sr = p['r'] * math.sin(math.radians(p['psi_deg'])) / p['g']
        cr = p['r'] * math.cos(math.radians(p['psi_deg'])) / p['g']
        return ucos, kappa, sr, cr, kappa * sr

    def _build(self):
        p = self.params
        ucos, kappa, sr, cr, K1 = self._consts()
        F, rho, n, zeta = p['F'], p['rho'], p['n'], p['zeta']
        A = np.zeros((5, 5))
        A[0, 1] = kappa
        A[0, 2] = kappa * (1.0 - rho)
        A[1, 0] = -ucos
        A[2, 1] = -F
        A[2, 2] = -F
        A[3, 4] = 1.0
        A[4, 3] = -n**2
        A[4, 4] = -zeta
        B = np.zeros((5, 4))       # theta, theta', theta'', theta'''
        B[0, 2] = -K1
        B[2, 2] = -F * sr
        B[4, 2] = -cr * n**2
        B[4, 3] = -cr * zeta
        C = np.zeros((2, 5))
        C[0, 0] = 1.0
        C[1, 3] = 1.0
        return InputDerivativeSystem(A, B, C)

    @property
    def undamped(self):
        """``zeta = 0``: the gamma oscillation has no stationary state (theory gives limits)."""
        return self.params['zeta'] == 0.0

    def _check_stability(self, poles):
        compass = np.linalg.eigvals(self.system.A[:3, :3])
        if np.max(compass.real) >= 0:
            raise UnstableInstrumentError(
                'rho', self.params['rho'], 'makes the compass unstable (need F > 0, 0 < rho < 1)')
        if self.params['n'] <= 0:
            raise UnstableInstrumentError('n', self.params['n'], 'must be > 0')

    def product_forcing(self):
        """The bilinear term: ``x' += B_f * (theta'' gamma)`` with ``gamma`` the channel 1.

        Returns ``(B_f, channel)``; the product is understood in the smooth-roll
        (Stratonovich, midpoint) sense of MODELS.md 2.4.
        """
        K1 = self._consts()[4]
        return np.array([0.0, K1, 0.0, 0.0, 0.0]), 'gamma'

    def derived(self):
        p = self.params
        ucos, kappa, sr, cr, K1 = self._consts()
        return {'K1': K1, 'Tk': p['Tk'], 'Tn': p['Tn'], 'n': p['n'], 'zeta': p['zeta'],
                'zeta_n': p['zeta_n'], 'k': p['k']}


MODELS = {cls.name: cls for cls in (Gyrotachometer, Gyrostabilizer, Gyropendulum, Gyrocompass)}


def make_instrument(model, params=None):
    """Instrument ``model`` (a section-4 name) with parameters ``params``."""
    try:
        cls = MODELS[model]
    except KeyError:
        raise ParameterError('model', model, f'must be one of {", ".join(MODELS)}') from None
    return cls(params or {})
