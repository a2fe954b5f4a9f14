"""Independent cross-checks of the theory engine (MODELS.md section 3).

The theory engine (:mod:`gyro_nodes.core.theory`) computes every stationary variance from
one augmented state space and a Lyapunov equation. This module computes the same numbers
by two routes that share nothing with it:

- **closed forms**: the paper formulas (Rivkin 4.11-4.14; Roitenberg 1.22, 2.20, 3.21) and
  Phillips integrals of transfer-function polynomials assembled here, coefficient by
  coefficient, from the formulas of MODELS.md section 2 (not from the state space);
- **quadrature**: adaptive integration of the spectral integral
  ``(1/2pi) Int |H(jw)|^2 S_r(w) dw`` over the frequency axis.

Conventions: polynomials are coefficient sequences, highest power first (as
``numpy.polyval``); spectra are in the (1/2pi) convention of MODELS.md 1.1, so that the
variance of ``x = (N(D)/M(D)) w`` with ``w`` unit white noise is
``(1/2pi) Int |N(jw)|^2 / |M(jw)|^2 dw``.
"""

import math
import warnings

import numpy as np
from scipy.integrate import IntegrationWarning, quad

from .errors import (
    InfiniteVarianceError,
    ParameterError,
    UnstableInstrumentError,
    finite_number,
)
from .instruments import EARTH_RATE

__all__ = ['phillips_integral', 'rivkin_error_variance', 'rivkin_small_T',
           'rivkin_small_T_physical', 'regular_roll_sigma_e', 'stabilizer_alpha_variance',
           'pendulum_variances', 'compass_I4', 'compass_I4_sign_change', 'compass_a',
           'compass_mean_deviation', 'spectral_variance', 'spectral_compass_I4',
           'harmonic_tachometer']

_EPSREL = 1e-12


# -- argument checks ------------------------------------------------------------------
_finite = finite_number


def _positive(name, value):
    value = _finite(name, value)
    if value <= 0.0:
        raise ParameterError(name, value, 'must be > 0')
    return value


def _nonnegative(name, value):
    value = _finite(name, value)
    if value < 0.0:
        raise ParameterError(name, value, 'must be >= 0')
    return value


def _roll_nu(mu, nu):
    mu = _positive('mu', mu)
    nu = _positive('nu', nu)
    if nu <= mu:
        raise ParameterError('nu', nu, f'must exceed mu = {mu} (lam = sqrt(nu^2 - mu^2) > 0, '
                             'MODELS.md 1.1)')
    return mu, nu


def _polynomial(name, coeffs):
    """Coefficients as a 1-D float array with leading zeros removed (``[0.]`` if all zero)."""
    arr = np.atleast_1d(np.asarray(coeffs, dtype=float))
    if arr.ndim != 1:
        raise ParameterError(name, coeffs, f'should be a 1-D coefficient sequence, got shape '
                             f'{arr.shape}')
    if arr.size == 0:
        raise ParameterError(name, coeffs, 'is empty')
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, coeffs, 'has non-finite coefficients')
    nz = np.flatnonzero(arr)
    return arr[nz[0]:] if nz.size else np.zeros(1)


def _random_angle_roll(roll, what):
    """Refuse a roll that is not angle-driven irregular roll (angle or spectrum form: the
    closed forms of a spectrum are the sums over its independent components)."""
    if not roll.is_random:
        raise ParameterError('form', roll.form, f'{what} needs irregular roll (angle form)')
    if roll.form not in ('angle', 'spectrum'):
        raise ParameterError('form', roll.form, f'{what} is driven by the roll angle, which is '
                             'not stationary in the rate form (MODELS.md 1.2)')


def _require_model(instrument, name):
    if getattr(instrument, 'name', None) != name:
        raise ParameterError('model', getattr(instrument, 'name', instrument),
                             f'this closed form is for the {name}')


# -- Phillips integrals ----------------------------------------------------------------
def phillips_integral(num, den):
    """Phillips integral ``(1/2pi) Int |N(jw)|^2 / |D(jw)|^2 dw`` over the real line.

    Parameters
    ----------
    num : array_like
        Real coefficients of ``N(s)``, highest power first.
    den : array_like
        Real coefficients of ``D(s)``, highest power first; ``D`` must be Hurwitz (all roots
        in the open left half-plane) and of higher degree than ``N``.

    Returns
    -------
    float
        The integral: the variance of the output of ``N(D)/D(D)`` driven by unit white noise.

    Raises
    ------
    InfiniteVarianceError
        If ``deg N >= deg D`` (the integrand does not decay) and ``N`` is not zero.
    ParameterError
        If ``D`` is not Hurwitz, is constant, or a coefficient is not finite.

    Notes
    -----
    Åström's table (Routh) algorithm. With ``A_n = D`` and ``B_n = N`` (degree ``n - 1``,
    zero-padded), split ``A_k = P_k + R_k`` into the terms of degree ``k, k-2, ...`` and
    ``k-1, k-3, ...`` and recurse

        alpha_k = a_0^k / a_1^k,   beta_k = b_0^k / a_1^k,
        A_{k-1} = A_k - alpha_k s R_k,   B_{k-1} = B_k - beta_k R_k,

    which lowers both degrees by one; then ``I = sum_k beta_k^2 / (2 alpha_k)``. The ``a_1^k``
    are the first column of the Routh table, so ``D`` (with ``a_0 > 0``) is Hurwitz exactly
    when all of them are positive: the same pass decides stability. This is the classical
    ``I_n`` table of James, Nichols and Phillips (used by Roitenberg for his ``I_4``, ``I_5``)
    in recursive form; it involves no state space and no Lyapunov equation.

    References
    ----------
    H. M. James, N. B. Nichols, R. S. Phillips, *Theory of Servomechanisms*, 1947, ch. 7.
    K. J. Åström, *Introduction to Stochastic Control Theory*, Academic Press, 1970.

    Examples
    --------
    First order, ``1/(s + a)``: ``1/(2a)``.

    >>> phillips_integral([1.0], [1.0, 2.0])
    0.25
    """
    a = _polynomial('den', den)
    b = _polynomial('num', num)
    n = a.size - 1
    if n < 1:
        raise ParameterError('den', a.tolist(), 'must have degree >= 1')
    if not np.any(b):
        return 0.0
    if b.size - 1 >= n:
        raise InfiniteVarianceError(
            'phillips_integral', f'deg N = {b.size - 1} >= deg D = {n}: |N/D|^2 does not '
            'decay, the integral diverges')
    if a[0] < 0:
        a = -a
    b = np.concatenate([np.zeros(n - b.size), b])
    total = 0.0
    for k in range(n, 0, -1):
        a1 = a[1]
        if not a1 > 0.0:
            raise ParameterError('den', _polynomial('den', den).tolist(),
                                 'is not Hurwitz (a Routh first-column entry is '
                                 f'{a1:.6g} <= 0): the integral has no stationary meaning')
        alpha = a[0] / a1
        beta = b[0] / a1
        total += beta * beta / (2.0 * alpha)
        r = np.zeros(k + 1)            # R_k, aligned with a: terms a_1, a_3, ...
        r[1::2] = a[1::2]
        a_next = a[1:] - alpha * np.append(r[2:], 0.0)
        b_next = b[1:] - beta * r[2:]
        a, b = a_next, b_next
    return float(total)


def _phillips_even(m_w2, den):
    """``(1/2pi) Int M(w^2) / |D(jw)|^2 dw`` for a real polynomial ``M`` in ``w^2``.

    ``M`` need not be a squared magnitude (it may change sign, as ``w^4 Re G`` does for the
    compass). Solves ``D(s) Q(-s) + D(-s) Q(s) = M(-s^2)`` for ``Q`` of degree ``n - 1``; the
    integral is ``q_{n-1} / a_0`` (residues of ``Q/D`` closed in the right half-plane). This
    is the Hurwitz-matrix linear system of the classical ``I_n`` formula.
    """
    a = _polynomial('den', den)
    n = a.size - 1
    if n < 1:
        raise ParameterError('den', a.tolist(), 'must have degree >= 1')
    phillips_integral([1.0], a)              # the Routh test: refuses a non-Hurwitz D
    m = _polynomial('num', m_w2)
    if not np.any(m):
        return 0.0
    if m.size - 1 >= n:
        raise InfiniteVarianceError('phillips_integral', 'deg M(w^2) >= deg D: diverges')
    # M(-s^2) as coefficients in s, lowest power first
    rhs_s = np.zeros(2 * n - 1)
    for i, c in enumerate(m[::-1]):          # c multiplies w^(2i) = (-1)^i s^(2i)
        rhs_s[2 * i] = c * (-1.0) ** i
    a_low = a[::-1]
    a_neg = a_low * (-1.0) ** np.arange(n + 1)
    mat = np.zeros((n, n))
    for j in range(n):
        qj = np.zeros(n)
        qj[j] = 1.0
        qneg = qj * (-1.0) ** np.arange(n)
        col = np.polynomial.polynomial.polymul(a_low, qneg) + np.polynomial.polynomial.polymul(
            a_neg, qj)
        col = np.pad(col, (0, 2 * n - col.size))
        mat[:, j] = col[0:2 * n - 1:2]
    q = np.linalg.solve(mat, rhs_s[0::2])
    return float(q[n - 1] / a[0])


# -- gyrotachometer (Rivkin) -----------------------------------------------------------
def _rivkin_args(D_u, mu, lam, T, xi):
    return (_nonnegative('D_u', D_u), _positive('mu', mu), _positive('lam', lam),
            _positive('T', T), _positive('xi', xi))


def rivkin_error_variance(D_u, mu, lam, T, xi):
    """Error variance of the gyrotachometer under rate-form roll, Rivkin 4.11.

    Parameters
    ----------
    D_u : float
        Variance of the roll rate ``u`` (1/s^2), rate form (MODELS.md 1.2).
    mu, lam : float
        Irregularity coefficient and dominant frequency of the roll (1/s).
    T, xi : float
        Time constant ``sqrt(J0/c)`` (s) and relative damping ``b / (2 sqrt(J0 c))``.

    Returns
    -------
    float
        ``D[e]`` in 1/s^2.

    Raises
    ------
    ParameterError
        ``D_u < 0`` or ``mu, lam, T, xi <= 0`` (``xi = 0`` is the undamped instrument, which
        has no stationary error).

    Notes
    -----
    With ``b2 = mu^2 + lam^2`` (MODELS.md 2.1, as printed there and verified)::

        D[e] = D_u (4 T^2 xi^2 b2 + T ((mu/xi) T^2 b2 + 4 xi mu T^2 b2 + T^3 b2^2))
               / ((1 - T^2 b2)^2 + 4 (T^2 xi^2 b2 + T mu (xi + T mu) + T^3 xi mu b2))

    References
    ----------
    S. S. Rivkin, On the dynamics of a gyrotachometer under random actions, Mechanics of
    Solids no. 6, 1989, eq. 4.11.

    Examples
    --------
    Rivkin's example (MODELS.md 2.1 check value ``D[e] = 1.5315e-7``):

    >>> f'{rivkin_error_variance(22.1e-4, 0.1, 0.8, 0.0084173, 0.61326):.4e}'
    '1.5315e-07'
    """
    D_u, mu, lam, T, xi = _rivkin_args(D_u, mu, lam, T, xi)
    b2 = mu * mu + lam * lam
    num = 4 * T**2 * xi**2 * b2 + T * ((mu / xi) * T**2 * b2 + 4 * xi * mu * T**2 * b2
                                       + T**3 * b2**2)
    den = (1 - T**2 * b2) ** 2 + 4 * (T**2 * xi**2 * b2 + T * mu * (xi + T * mu)
                                      + T**3 * xi * mu * b2)
    return D_u * num / den


def rivkin_small_T(D_u, mu, lam, T, xi):
    """Small-``T`` approximation of the gyrotachometer error variance, Rivkin 4.12.

    Parameters
    ----------
    D_u, mu, lam, T, xi : float
        As for :func:`rivkin_error_variance`.

    Returns
    -------
    float
        ``D[e] ~ (4 T^2 xi^2 lam^2 + T^2 lam^2 (1 + 4 xi^2) T mu / xi) D_u``.

    Notes
    -----
    The first term is the regular-roll error at ``w = lam`` (4.13), the second Rivkin's
    effect of irregularity. Implemented as printed (MODELS.md 2.1). It is not the Taylor
    expansion of 4.11: that is, to third order in ``T`` (``nu^2 = lam^2 + mu^2``),

        D[e] = D_u (4 T^2 xi^2 nu^2 + T^3 mu nu^2 (1/xi + 4 xi - 16 xi^3)) + O(T^4)

    (the ``-16 xi^3`` comes from the ``4 T mu xi`` of the denominator of 4.11). So 4.12 has
    a relative error tending to ``-mu^2/nu^2`` as ``T -> 0`` and an irregularity term that
    is too large by ``16 xi^3 T^3 mu lam^2 D_u`` (ten times too large at Rivkin's
    ``xi = 0.613``): -1.3 % against 4.11 for Rivkin's example, where the expansion above is
    within 5e-5.

    References
    ----------
    Rivkin 1989, eq. 4.12.
    """
    D_u, mu, lam, T, xi = _rivkin_args(D_u, mu, lam, T, xi)
    return (4 * T**2 * xi**2 * lam**2 + T**2 * lam**2 * (1 + 4 * xi**2) * T * mu / xi) * D_u


def rivkin_small_T_physical(D_u, mu, lam, J0, b, c):
    """Rivkin 4.12 in instrument parameters, eq. 4.14.

    Parameters
    ----------
    D_u, mu, lam : float
        Rate-form roll (MODELS.md 1.2).
    J0, b, c : float
        Moment of inertia, damping and spring stiffness of the gyrotachometer (any
        consistent units), all > 0.

    Returns
    -------
    float
        ``D[e] ~ (b^2/c^2 lam^2 + 2 (J0/c) lam^2 (J0/b + b/c) mu) D_u``; equal to
        :func:`rivkin_small_T` with ``T = sqrt(J0/c)``, ``xi = b / (2 sqrt(J0 c))``.

    References
    ----------
    Rivkin 1989, eq. 4.14.
    """
    D_u = _nonnegative('D_u', D_u)
    mu, lam = _positive('mu', mu), _positive('lam', lam)
    J0, b, c = _positive('J0', J0), _positive('b', b), _positive('c', c)
    return (b**2 / c**2 * lam**2 + 2 * (J0 / c) * lam**2 * (J0 / b + b / c) * mu) * D_u


def regular_roll_sigma_e(sigma_u, lam, T, xi):
    """Rms gyrotachometer error under regular roll at ``w = lam``, Rivkin 4.13.

    Parameters
    ----------
    sigma_u : float
        Rms roll rate (1/s).
    lam : float
        Roll frequency (1/s).
    T, xi : float
        Time constant (s) and relative damping.

    Returns
    -------
    float
        ``sigma_e = 2 xi T lam sigma_u`` (small ``T lam``): the phase error ``2 xi T w a_x`` of
        MODELS.md 2.1 as an rms value; its square is the first term of 4.12.

    References
    ----------
    Rivkin 1989, eq. 4.13.
    """
    return (2.0 * _nonnegative('xi', xi) * _positive('T', T) * _positive('lam', lam)
            * _nonnegative('sigma_u', sigma_u))


def harmonic_tachometer(T, xi, k, omega, amplitude_rate):
    """Rivkin's harmonic quantities of the gyrotachometer (MODELS.md 2.1).

    Parameters
    ----------
    T, xi, k : float
        Time constant (s), relative damping, static gain ``H/c`` (s).
    omega : float
        Roll frequency (1/s).
    amplitude_rate : float
        Amplitude ``a_x`` of the roll rate (1/s), ``theta0 omega`` for regular roll.

    Returns
    -------
    dict
        ``A`` (gain, s), ``phi`` (phase, rad; also as ``phi_rad``, the key of
        :meth:`Gyrotachometer.harmonic_factors`), ``gamma = A/k``, ``e_a_percent``,
        ``e0 = a_x |sin(phi)|`` and ``e0_small_phi = 2 a_x xi T omega`` (its small-``phi``,
        ``T omega << 1`` form, ``= a_x b omega / c``).

    Notes
    -----
    ``A(w) = k / sqrt((1 - T^2 w^2)^2 + 4 xi^2 T^2 w^2)``, ``phi = -atan2(2 xi T w, 1 - T^2 w^2)``.

    References
    ----------
    Rivkin 1989, section 2 (harmonic roll).

    Examples
    --------
    Rivkin's example, ``theta0 = 10 deg``, ``w = 0.8`` (MODELS.md check value 1.1532e-3):

    >>> r = harmonic_tachometer(0.0084173, 0.61326, 0.020648, 0.8, math.radians(10) * 0.8)
    >>> f"{r['e0']:.4e}"
    '1.1532e-03'
    """
    T, xi, k = _positive('T', T), _nonnegative('xi', xi), _positive('k', k)
    w, ax = _positive('omega', omega), _nonnegative('amplitude_rate', amplitude_rate)
    re = 1.0 - T * T * w * w
    im = 2.0 * xi * T * w
    gamma = 1.0 / math.hypot(re, im)
    phi = -math.atan2(im, re)
    return {'A': k * gamma, 'phi': phi, 'phi_rad': phi, 'gamma': gamma,
            'e_a_percent': (gamma - 1.0) * 100.0, 'e0': ax * abs(math.sin(phi)),
            'e0_small_phi': 2.0 * ax * xi * T * w}


# -- gyrostabilizer and gyro-pendulum (Roitenberg) ------------------------------------
def _stabilizer_tf(instrument):
    """``{channel: (num, den)}`` of MODELS.md 2.2 (after cancelling the factor ``D``)."""
    _require_model(instrument, 'gyrostabilizer')
    p = instrument.params
    for key in ('tau1', 'tau2', 'zeta_f'):
        if p[key] != 0.0:
            raise ParameterError(key, p[key], 'the closed form (Roitenberg 1.22) is for the '
                                 'paper model tau1 = tau2 = zeta_f = 0; use spectral_variance')
    A, B, H, m, n, a = (p[k] for k in ('A', 'B', 'H', 'm', 'n', 'a'))
    q2 = H * H / (A * B)
    den = np.array([1.0, n / A, q2, m / H * q2])
    return {'alpha': (np.array([a / A, n / A, 0.0, 0.0]), den),
            'beta': (-np.array([H * a / (A * B), H * n / (A * B), 0.0]), den)}


def _pendulum_tf(instrument):
    """``{channel: (num, den)}`` of the precession form, MODELS.md 2.3."""
    _require_model(instrument, 'gyropendulum')
    p = instrument.params
    for key in ('A_H', 'B_H'):
        if p[key] != 0.0:
            raise ParameterError(key, p[key], 'the closed form (Roitenberg 2.20) is for the '
                                 'precession form A_H = B_H = 0; use spectral_variance')
    lP, x, M, E, n, a = (p[k] for k in ('lP_H', 'x_H', 'M_H', 'E_H', 'n_H', 'a_H'))
    sigma = n * E
    zeta = x * n + lP * E + M
    den = np.array([1.0 + sigma, zeta, x * lP])
    return {'alpha': (np.array([a * E, sigma + a * x, x * n, 0.0]), den),
            'beta': (np.array([a, n, 0.0, 0.0]), den)}


def _roll_variance(roll, num, den):
    """Variance of ``(num/den) theta`` under angle-form roll, by a Phillips integral (a
    spectrum roll: the sum over its independent components)."""
    if roll.form == 'spectrum':
        return math.fsum(_roll_variance(c, num, den) for c in roll.components)
    shaping = np.array([1.0, 2.0 * roll.mu, roll.nu**2])
    full_den = np.polymul(den, shaping)
    try:
        return roll.sigma_w**2 * phillips_integral(num, full_den)
    except ParameterError as exc:
        raise UnstableInstrumentError('den', np.asarray(den).tolist(), 'the instrument '
                                      f'polynomial is not Hurwitz ({exc.reason})') from None


def stabilizer_alpha_variance(roll, instrument):
    """Stationary variance of the gyrostabilizer's frame angle ``alpha``, Roitenberg 1.22.

    Parameters
    ----------
    roll : RollProcess
        Angle form (MODELS.md 1.1).
    instrument : Gyrostabilizer
        Paper model: ``tau1 = tau2 = zeta_f = 0``.

    Returns
    -------
    float
        ``D[alpha]`` (rad^2).

    Raises
    ------
    ParameterError
        Not a gyrostabilizer, a circuit time constant or ``zeta_f`` not zero, or roll not in
        the angle form.

    Notes
    -----
    MODELS.md 2.2 with the factor ``D`` of ``Delta`` cancelled::

        alpha = ((a/A) s^3 + (n/A) s^2) / (s^3 + (n/A) s^2 + q^2 s + (m/H) q^2) theta

    and ``theta = sigma_w / (s^2 + 2 mu s + nu^2) w``, so ``D[alpha] = sigma_w^2 I_5`` with
    ``I_5`` the Phillips integral of the numerator over the product of the two denominators
    (Roitenberg's ``2 mu nu^2 L1 M5 / N5``, 1.16-1.22, with ``sigma_w^2 = 4 mu nu^2 L1``).

    References
    ----------
    Ya. N. Roitenberg, On the motion of gyroscopic instruments under random forces, 1960,
    eqs. 1.16-1.22.
    """
    _random_angle_roll(roll, 'the gyrostabilizer closed form')
    num, den = _stabilizer_tf(instrument)['alpha']
    return _roll_variance(roll, num, den)


def pendulum_variances(roll, instrument):
    """Stationary variances of the gyro-pendulum's ``alpha`` and ``beta``, Roitenberg 2.20.

    Parameters
    ----------
    roll : RollProcess
        Angle form (MODELS.md 1.1).
    instrument : Gyropendulum
        Precession form (``A_H = B_H = 0``); ``E_H, n_H`` may be > 0.

    Returns
    -------
    dict
        ``{'alpha': D[alpha], 'beta': D[beta]}`` (rad^2).

    Raises
    ------
    ParameterError
        Not a gyro-pendulum, the full inertia model (``A_H, B_H > 0``), or roll not in the
        angle form.

    Notes
    -----
    MODELS.md 2.3, ``Delta = (1 + sigma) s^2 + zeta s + k^2``::

        alpha = ((a E/H^2) s^3 + (sigma + a x/H^2) s^2 + (x n/H^2) s) / Delta theta
        beta  = ((a/H) s^3 + (n/H) s^2) / Delta theta

    each a Phillips integral ``I_4`` over ``Delta (s^2 + 2 mu s + nu^2)`` (2.18-2.20).

    References
    ----------
    Roitenberg 1960, eqs. 2.18-2.20.
    """
    _random_angle_roll(roll, 'the gyro-pendulum closed form')
    return {ch: _roll_variance(roll, num, den)
            for ch, (num, den) in _pendulum_tf(instrument).items()}


# -- gyrocompass -----------------------------------------------------------------------
def _I4_polynomials(mu, nu, zeta):
    """Numerator and denominator of ``I4`` as polynomials in ``n^2`` (highest first)."""
    num = np.array([nu**2 + 2 * mu * zeta - 4 * mu**2,
                    -(nu**4 + 2 * mu * zeta * nu**2 - 4 * mu**2 * zeta**2),
                    (nu**2 + 2 * mu * zeta) * zeta**2 * nu**2])
    den = 4 * mu * np.array([1.0, 2 * (2 * mu**2 + mu * zeta - nu**2),
                             nu**2 * (nu**2 + 2 * mu * zeta + zeta**2)])
    return num, den


def compass_I4(mu, nu, n, zeta):
    """Normalized cross-spectral integral ``I4`` of the intercardinal deviation, MODELS.md 2.4.

    Parameters
    ----------
    mu, nu : float
        Angle-form roll (1/s), ``nu > mu > 0``.
    n : float
        Natural frequency of the gyrosphere west-end oscillation (1/s), > 0.
    zeta : float
        Its damping (1/s), >= 0; ``zeta = 0`` gives the limit ``zeta -> 0+``.

    Returns
    -------
    float
        ``I4 = E[theta'' G theta''] / sigma_w^2``, ``G = (zeta s + n^2)/(s^2 + zeta s + n^2)``.

    Notes
    -----
    ::

        I4 = ((nu^2 + 2 mu zeta - 4 mu^2) n^4 - (nu^4 + 2 mu zeta nu^2 - 4 mu^2 zeta^2) n^2
              + (nu^2 + 2 mu zeta) zeta^2 nu^2)
             / (4 mu (n^4 + 2 (2 mu^2 + mu zeta - nu^2) n^2 + nu^2 (nu^2 + 2 mu zeta + zeta^2)))

    The generic Phillips formula has the denominator polynomial
    ``(s^2 + zeta s + n^2)(s^2 + 2 mu s + nu^2)``, which is not Hurwitz at ``zeta = 0``. In
    the reduced form above the denominator is
    ``(n^2 - nu^2)^2 + 4 mu^2 n^2 + 2 mu zeta (n^2 + nu^2) + zeta^2 nu^2 > 0`` for
    ``zeta >= 0``, so the expression is continuous at ``zeta = 0`` and its value there is
    the limit ``zeta -> 0+``: the principal value of the spectral integral (the part of
    ``Re G`` concentrated at ``w = n`` has weight ``O(zeta)``). At ``zeta = 0``::

        I4 = n^2 ((nu^2 - 4 mu^2) n^2 - nu^4) / (4 mu ((n^2 - nu^2)^2 + 4 mu^2 n^2))

    References
    ----------
    Roitenberg 1960, section 3, eq. 3.21 (the integral, checked here against
    :func:`spectral_compass_I4`).

    Examples
    --------
    MODELS.md 2.4 check values:

    >>> f'{compass_I4(0.1, 0.8, 2 * math.pi / 1200, 0.0):.4g}'
    '-6.854e-05'
    >>> n = 2 * math.pi / 0.5
    >>> f'{compass_I4(0.1, 0.8, n, 0.2 * n):.4g}'
    '2.762'
    """
    mu, nu = _roll_nu(mu, nu)
    n = _positive('n', n)
    zeta = _nonnegative('zeta', zeta)
    num, den = _I4_polynomials(mu, nu, zeta)
    n2 = n * n
    return float(np.polyval(num, n2) / np.polyval(den, n2))


def compass_I4_sign_change(mu, nu, zeta=0.0):
    """Where ``I4`` (hence the intercardinal deviation) changes sign as ``n`` varies.

    Parameters
    ----------
    mu, nu : float
        Angle-form roll (1/s).
    zeta : float
        Damping of the gyrosphere oscillation (1/s), held fixed while ``n`` varies.

    Returns
    -------
    dict
        ``{'n': [...], 'Tn': [...]}``: the frequencies (1/s, ascending) and periods
        ``2 pi / n`` (s) at which ``I4`` changes sign; empty lists if it never does.

    Notes
    -----
    The denominator of :func:`compass_I4` is positive, so the sign changes are the positive
    simple roots ``n^2`` of its numerator, a quadratic in ``n^2``. For ``zeta = 0`` it is
    ``n^2 ((nu^2 - 4 mu^2) n^2 - nu^4)``: the only change is at

        n^2 = nu^4 / (nu^2 - 4 mu^2)      (none if nu <= 2 mu)

    slightly above the roll frequency ``nu`` (not at ``n = nu``). Below it (long periods,
    the practical compass) ``I4 < 0``; above it ``I4 > 0``, tending to
    ``(nu^2 - 4 mu^2)/(4 mu)``. For the paper roll ``mu = 0.1, nu = 0.8``:
    ``n = 0.8262 1/s``, ``Tn = 7.605 s``.

    References
    ----------
    Roitenberg 1960, section 3 (the printed location of the sign change is wrong,
    MODELS.md 2.4).
    """
    mu, nu = _roll_nu(mu, nu)
    zeta = _nonnegative('zeta', zeta)
    num, _ = _I4_polynomials(mu, nu, zeta)
    scale = float(np.max(np.abs(num)))
    num_t = np.trim_zeros(np.where(np.abs(num) > 1e-14 * scale, num, 0.0), 'f')
    roots = np.roots(num_t) if num_t.size > 1 else np.array([])
    found = []
    for r in roots:
        if abs(r.imag) > 1e-12 * max(1.0, abs(r.real)) or r.real <= 0.0:
            continue
        # a double root touches zero without changing sign
        if np.sum(np.abs(roots - r) <= 1e-9 * abs(r)) % 2 == 0:
            continue
        found.append(math.sqrt(r.real))
    found = sorted(set(found))
    return {'n': found, 'Tn': [2.0 * math.pi / v for v in found]}


def compass_a(mu, nu, L1, k, lat_deg, r, g=9.81, U=EARTH_RATE):
    """Scale ``a`` of the intercardinal deviation ``x* = a I4 sin(2 psi)``, MODELS.md 2.4.

    Parameters
    ----------
    mu, nu, L1 : float
        Angle-form roll: irregularity, frequency (1/s) and variance ``D_theta`` (rad^2).
    k : float
        Undamped natural frequency of the compass (1/s).
    lat_deg : float
        Latitude (deg), inside (-90, 90).
    r : float
        Height of the compass above the roll axis (m).
    g, U : float
        Gravity (m/s^2) and Earth rate (rad/s).

    Returns
    -------
    float
        ``a = -2 mu nu^2 L1 (k / (U cos phi))^2 r^2 / g^2`` (rad s; ``I4`` is in 1/s, so
        ``a I4`` is an angle in rad).

    References
    ----------
    Roitenberg 1960, eq. 3.21.

    Examples
    --------
    >>> f'{compass_a(0.1, 0.8, 0.03, 1.24e-3, 60.0, 2.0):.4f}'
    '-0.1846'
    """
    mu, nu = _roll_nu(mu, nu)
    L1 = _nonnegative('L1', L1)
    k = _positive('k', k)
    lat = _finite('lat_deg', lat_deg)
    if abs(lat) >= 90.0:
        raise ParameterError('lat_deg', lat, 'must be inside (-90, 90)')
    r = _nonnegative('r', r)
    g, U = _positive('g', g), _positive('U', U)
    ucos = U * math.cos(math.radians(lat))
    return -2.0 * mu * nu**2 * L1 * (k / ucos) ** 2 * r**2 / g**2


def compass_mean_deviation(roll, instrument):
    """Mean azimuth error of the gyrocompass under irregular roll, ``x* = a I4 sin(2 psi)``.

    Parameters
    ----------
    roll : RollProcess
        Angle form (MODELS.md 1.1).
    instrument : Gyrocompass
        Any ``zeta >= 0`` (``zeta = 0`` as the limit ``zeta -> 0+``); ``rho`` and ``F`` do
        not enter.

    Returns
    -------
    float
        ``x*`` (rad).

    Raises
    ------
    ParameterError
        Not a gyrocompass, or roll not in the angle form.

    References
    ----------
    Roitenberg 1960, eq. 3.21; MODELS.md 2.4.
    """
    _random_angle_roll(roll, 'the intercardinal deviation')
    _require_model(instrument, 'gyrocompass')
    if roll.form == 'spectrum':     # E[theta'' gamma] has no cross terms between components
        return math.fsum(compass_mean_deviation(c, instrument) for c in roll.components)
    p = instrument.params
    a = compass_a(roll.mu, roll.nu, roll.variance, p['k'], p['lat_deg'], p['r'], p['g'],
                  p['U'])
    return a * compass_I4(roll.mu, roll.nu, p['n'], p['zeta']) * math.sin(
        2.0 * math.radians(p['psi_deg']))


# -- quadrature ------------------------------------------------------------------------
def _breakpoints(poles):
    """Frequencies at which a rational spectrum with these poles has its features."""
    pts = set()
    for p in np.atleast_1d(poles):
        re, im = abs(p.real), abs(p.imag)
        pts.add(abs(p))
        if im > 0:
            pts.add(im)
            for c in (0.5, 2.0, 8.0):
                pts.add(im - c * re)
                pts.add(im + c * re)
    pts = sorted(v for v in pts if v > 0 and math.isfinite(v))
    out = []
    for v in pts:
        if not out or v > out[-1] * (1 + 1e-9):
            out.append(v)
    return out


def _quad_half_line(f, points, cauchy_at=None):
    """``Int_0^inf f`` split at ``points``, the tail mapped by ``w = w_max / t``.

    With ``cauchy_at = (c, g)`` the integrand has a simple pole at ``c`` of which ``f`` is
    the regular part outside ``[c/2, 2c]`` and ``g(w) / (w - c)`` is the principal-value
    form inside (QAWC).
    """
    points = sorted(set(points))
    w_max = 10.0 * points[-1]
    edges = [0.0] + [p for p in points if p < w_max] + [w_max]
    segments = list(zip(edges[:-1], edges[1:]))
    if cauchy_at is not None:
        c, _ = cauchy_at
        lo, hi = 0.5 * c, min(2.0 * c, w_max)
        cut = sorted(set([e for e in edges if e < lo or e > hi] + [lo, hi]))
        segments = [(x, y) for x, y in zip(cut[:-1], cut[1:]) if not (x == lo and y == hi)]

    def tail(t):
        w = w_max / t
        return f(w) * w_max / (t * t)

    def run(epsabs):
        total, err, size = 0.0, 0.0, 0.0
        jobs = [(f, a, b, {}) for a, b in segments] + [(tail, 0.0, 1.0, {})]
        if cauchy_at is not None:
            c, g = cauchy_at
            jobs.append((g, 0.5 * c, min(2.0 * c, w_max), {'weight': 'cauchy', 'wvar': c}))
        for fun, a, b, kw in jobs:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', IntegrationWarning)
                val, e = quad(fun, a, b, epsabs=epsabs, epsrel=_EPSREL, limit=400, **kw)[:2]
            total += val
            err += e
            size += abs(val)
        return total, err, size

    _, _, size = run(0.0)
    total, err, size = run(1e-15 * size)
    if not err <= 1e-10 * size + 1e-300:
        raise ArithmeticError(f'quadrature error estimate {err:.3g} exceeds 1e-10 of the '
                              f'integral {total:.6g} (sum of the magnitudes of its pieces '
                              f'{size:.6g})')
    return total


def spectral_variance(roll, instrument, channel):
    """Stationary variance of a linear channel by quadrature of its spectral integral.

    Parameters
    ----------
    roll : RollProcess
        Irregular roll: angle, rate or spectrum form (``S_r`` the sum of the components'
        spectra, without the measurement noise).
    instrument : Instrument
    channel : str

    Returns
    -------
    float
        ``(1/2pi) Int |H(jw)|^2 S_r(w) dw``, ``H`` from
        ``instrument.system_for(base).frequency_response`` and ``S_r`` from
        ``roll.spectral_density`` (``base`` = the roll form). For the gyrocompass
        ``deviation`` this is the Gaussian (linear-response) part only, the
        ``variance_gaussian`` of :func:`~gyro_nodes.core.theory.stationary_stats`: the
        product forcing ``theta'' gamma`` is not linear in the roll.

    Raises
    ------
    InfiniteVarianceError
        ``|H|^2 S`` does not decay faster than ``1/w`` (white noise reaches the output), or
        the instrument has an undamped mode.
    ParameterError
        Harmonic roll, unknown channel, angle-driven instrument under rate-form roll.

    Notes
    -----
    The half-line is split at the features of the integrand (magnitudes, imaginary parts
    and half-widths of the roll and instrument poles) and the tail beyond ten times the
    largest is mapped onto ``(0, 1]``; each piece runs with ``epsrel = 1e-12`` and an
    absolute tolerance of 1e-15 of a first estimate of the total. Agrees with the Lyapunov
    solution to about 1e-10 relative.

    References
    ----------
    MODELS.md section 3 (the spectral integral cross-check).
    """
    if not roll.is_random:
        raise ParameterError('form', roll.form, 'spectral_variance needs irregular roll')
    base = 'rate' if roll.form == 'rate' else 'angle'
    system = instrument.system_for(base)
    idx = instrument.channel_index(channel)
    poles = system.poles()
    if poles.size and np.max(poles.real) >= 0:
        raise InfiniteVarianceError(channel, 'the instrument has an undamped mode (a pole with '
                                    f'real part {np.max(poles.real):.3g} >= 0): no stationary '
                                    'state')

    def f(w):
        h = system.frequency_response([w])[0, idx]
        return (h.real * h.real + h.imag * h.imag) * float(roll.spectral_density(w)) / math.pi

    # a spectrum roll: S_r is the sum of its components' spectra, each with its poles
    comps = roll.components if roll.form == 'spectrum' else (roll,)
    roll_poles = np.concatenate([np.roots([1.0, 2.0 * c.mu, c.nu**2]) for c in comps])
    points = _breakpoints(np.concatenate([roll_poles, poles]))
    w1 = 1e4 * points[-1]
    f1, f2 = f(w1), f(10.0 * w1)
    if f1 > 0.0 and f2 > 0.0:
        slope = math.log10(f2 / f1)
        if slope > -1.5:
            raise InfiniteVarianceError(
                channel, f'|H(jw)|^2 S(w) decays like w^{round(slope) + 0:d}, not faster than '
                '1/w: white noise reaches the output')
    return _quad_half_line(f, points)


def spectral_compass_I4(mu, nu, n, zeta):
    """``I4`` by quadrature: ``(1/2pi) Int w^4 Re G(jw) / |(jw)^2 + 2 mu jw + nu^2|^2 dw``.

    Parameters
    ----------
    mu, nu, n, zeta : float
        As for :func:`compass_I4`.

    Returns
    -------
    float
        ``I4`` with ``G(s) = (zeta s + n^2) / (s^2 + zeta s + n^2)``; at ``zeta = 0`` the
        principal value (``Re G = n^2 / (n^2 - w^2)`` has a simple pole at ``w = n``), which is
        the limit ``zeta -> 0+``.

    Notes
    -----
    ``gamma = -(r cos psi / g) G(D) theta''`` (MODELS.md 2.4) and
    ``theta = sigma_w w / (D^2 + 2 mu D + nu^2)``, so ``E[theta'' gamma]`` is
    ``-(r cos psi / g) sigma_w^2`` times this integral (the real part of the cross-spectrum
    of ``theta''`` and ``G theta''``, ``|jw|^4 |Theta|^2 Re G``).

    References
    ----------
    Roitenberg 1960, section 3 (eq. 3.21 is the closed form of this integral).
    """
    mu, nu = _roll_nu(mu, nu)
    n = _positive('n', n)
    zeta = _nonnegative('zeta', zeta)
    n2, nu2 = n * n, nu * nu

    def roll_mag2(w):
        return (nu2 - w * w) ** 2 + 4.0 * mu * mu * w * w

    def f(w):
        x = n2 - w * w
        re_g = (n2 * x + zeta * zeta * w * w) / (x * x + zeta * zeta * w * w)
        return w**4 * re_g / roll_mag2(w) / math.pi

    poles = np.concatenate([np.roots([1.0, 2.0 * mu, nu2]), np.roots([1.0, zeta, n2])])
    points = _breakpoints(poles)
    if zeta > 0.0:
        return _quad_half_line(f, points)

    # PV: n^2 w^4 / ((n - w)(n + w)|P|^2) = g(w) / (w - n)
    def g(w):
        return -n2 * w**4 / ((n + w) * roll_mag2(w)) / math.pi

    points = [p for p in points if not (0.5 * n <= p <= 2.0 * n)] + [0.5 * n, 2.0 * n]
    return _quad_half_line(f, points, cauchy_at=(n, g))


# -- transfer polynomials of every linear channel (for the cross-checks) ---------------
def _tachometer_tf(instrument, base):
    _require_model(instrument, 'gyrotachometer')
    T, xi = instrument.params['T'], instrument.params['xi']
    den = np.array([T * T, 2.0 * xi * T, 1.0])
    tf = {'error': (-np.array([T * T, 2.0 * xi * T, 0.0]), den),
          'reading': (np.array([1.0]), den)}
    if base == 'angle':                      # u = s theta
        tf = {ch: (np.polymul(num, [1.0, 0.0]), d) for ch, (num, d) in tf.items()}
    return tf


def _compass_tf(instrument):
    """Linear response of the gyrocompass (MODELS.md 2.4 without ``K1 theta'' gamma``).

    Eliminating ``y`` and ``z`` from the first three equations gives
    ``x = -kappa (r sin psi/g) s^3 (s + (2 - rho) F) / (s^3 + F s^2 + k^2 s + rho k^2 F) theta``
    with ``kappa = k^2 / (U cos phi)``; ``gamma = -(r cos psi/g) s^2 (zeta s + n^2)
    / (s^2 + zeta s + n^2) theta``.
    """
    _require_model(instrument, 'gyrocompass')
    p = instrument.params
    ucos = p['U'] * math.cos(math.radians(p['lat_deg']))
    kappa = p['k'] ** 2 / ucos
    sr = p['r'] * math.sin(math.radians(p['psi_deg'])) / p['g']
    cr = p['r'] * math.cos(math.radians(p['psi_deg'])) / p['g']
    F, rho, k, n, zeta = p['F'], p['rho'], p['k'], p['n'], p['zeta']
    dev = (-kappa * sr * np.array([1.0, (2.0 - rho) * F, 0.0, 0.0, 0.0]),
           np.array([1.0, F, k * k, rho * k * k * F]))
    gam = (-cr * np.array([zeta, n * n, 0.0, 0.0]), np.array([1.0, zeta, n * n]))
    return {'deviation': dev, 'gamma': gam}


def _transfer_polynomials(instrument, base='angle'):
    """``{channel: (num, den)}`` from the roll base variable, assembled from MODELS.md 2."""
    name = getattr(instrument, 'name', None)
    if name == 'gyrotachometer':
        return _tachometer_tf(instrument, base)
    if base != 'angle':
        raise ParameterError('form', base, f'{name} is driven by the roll angle')
    if name == 'gyrostabilizer':
        return _stabilizer_tf(instrument)
    if name == 'gyropendulum':
        return _pendulum_tf(instrument)
    if name == 'gyrocompass':
        return _compass_tf(instrument)
    raise ParameterError('model', name, 'has no closed form')


def _closed_form_variance(roll, instrument, channel):
    """Variance of a linear channel as the Phillips integral of its transfer polynomials."""
    if not roll.is_random:
        raise ParameterError('form', roll.form, 'needs irregular roll')
    base = 'rate' if roll.form == 'rate' else 'angle'
    num, den = _transfer_polynomials(instrument, base)[channel]
    return _roll_variance(roll, num, den)
