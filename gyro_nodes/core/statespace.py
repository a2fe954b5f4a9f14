"""Linear systems driven by a scalar input and its derivatives.

The instruments of MODELS.md section 2 are written as

    x' = A x + sum_i B_i r^(i),        y = C x + sum_i D_i r^(i)

where ``r`` is the roll input (the angle ``theta`` or the rate ``u``) and ``r^(i)`` its
``i``-th derivative. :class:`InputDerivativeSystem` holds that form and reduces it to a proper
realization ``xi' = A xi + b r`` with outputs ``y = C xi + sum_i d_i r^(i)`` by the change of
state ``xi = x - B_m r^(m-1) - ...`` (one derivative eliminated at a time). The direct terms
``d_i`` of the reduced form say which derivatives of the roll an output needs: ``d_0`` and
``d_1`` are read from the roll state ``(r, r')``, any ``d_i`` with ``i >= 2`` means white noise
feeds the output and its variance is infinite.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ['InputDerivativeSystem', 'ProperRealization', 'check_matrix']


def check_matrix(name, value, shape):
    """Return ``value`` as a float array of ``shape`` or raise a ValueError saying why."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != tuple(shape):
        raise ValueError(f'{name} should be {tuple(shape)}, got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} has non-finite entries')
    return arr


@dataclass(frozen=True)
class ProperRealization:
    """Proper realization of an input-derivative system.

    Attributes
    ----------
    A : ndarray (n, n)
    b : ndarray (n,)
        Input vector for ``r`` itself.
    C : ndarray (p, n)
    d : ndarray (p, m)
        ``d[:, i]`` multiplies ``r^(i)`` in the outputs.
    """

    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    d: np.ndarray

    @property
    def order(self):
        return self.A.shape[0]

    def derivative_order(self, channel, rtol=1e-12):
        """Highest derivative of the input that feeds ``channel`` directly (-1 if none)."""
        d = self.d[channel]
        scale = max(1.0, float(np.max(np.abs(self.C[channel]), initial=0.0)))
        nz = np.nonzero(np.abs(d) > rtol * scale)[0]
        return int(nz[-1]) if nz.size else -1


class InputDerivativeSystem:
    """``x' = A x + sum_i B[:, i] r^(i)``, ``y = C x + sum_i D[:, i] r^(i)``.

    Parameters
    ----------
    A : array_like (n, n)
    B : array_like (n, m)
        Column ``i`` multiplies the ``i``-th derivative of the input.
    C : array_like (p, n)
    D : array_like (p, m), optional
        Direct terms; zeros by default.
    """

    def __init__(self, A, B, C, D=None):
        A = np.atleast_2d(np.asarray(A, dtype=float))
        n = A.shape[0]
        self.A = check_matrix('A', A, (n, n))
        B = np.asarray(B, dtype=float)
        if B.ndim == 1:
            B = B[:, None]
        if B.ndim != 2 or B.shape[0] != n:
            raise ValueError(f'B should be ({n}, m), got {B.shape}')
        self.B = check_matrix('B', B, B.shape)
        C = np.atleast_2d(np.asarray(C, dtype=float))
        if C.shape[1] != n:
            raise ValueError(f'C should be (p, {n}), got {C.shape}')
        self.C = check_matrix('C', C, C.shape)
        p = C.shape[0]
        if D is None:
            D = np.zeros((p, 1))
        D = np.asarray(D, dtype=float)
        if D.ndim == 1:
            D = D[:, None]
        if D.shape[0] != p:
            raise ValueError(f'D should be ({p}, m), got {D.shape}')
        self.D = check_matrix('D', D, D.shape)

    @property
    def order(self):
        return self.A.shape[0]

    @property
    def n_outputs(self):
        return self.C.shape[0]

    def differentiated(self, times=1):
        """The same system seen from an input ``v`` with ``r = v^(times)`` (shifts B, D)."""
        pad = ((0, 0), (times, 0))
        return InputDerivativeSystem(self.A, np.pad(self.B, pad), self.C, np.pad(self.D, pad))

    def proper(self):
        """Eliminate input derivatives from the state equation.

        Returns
        -------
        ProperRealization
            ``xi' = A xi + b r`` and ``y = C xi + d @ (r, r', r'', ...)``.

        Notes
        -----
        With ``B_m`` the highest-derivative column, ``xi = x - B_m r^(m-1)`` satisfies
        ``xi' = A xi + (B_{m-1} + A B_m) r^(m-1) + ...`` and ``y = C xi + C B_m r^(m-1) + ...``;
        repeating down to ``m = 0`` gives a proper system.
        """
        B = self.B.copy()
        m = max(B.shape[1], self.D.shape[1])
        B = np.pad(B, ((0, 0), (0, m - B.shape[1])))
        D = np.pad(self.D, ((0, 0), (0, m - self.D.shape[1])))
        for i in range(m - 1, 0, -1):
            col = B[:, i]
            B[:, i - 1] = B[:, i - 1] + self.A @ col
            D[:, i - 1] = D[:, i - 1] + self.C @ col
            B[:, i] = 0.0
        return ProperRealization(self.A.copy(), B[:, 0].copy(), self.C.copy(), D)

    def frequency_response(self, w):
        """Complex response of every output to ``r = exp(j w t)``; shape ``(len(w), p)``."""
        w = np.atleast_1d(np.asarray(w, dtype=float)).reshape(-1)
        n = self.order
        powers = np.arange(max(self.B.shape[1], self.D.shape[1]))
        s = 1j * w
        sp = s[:, None] ** powers                                   # (K, m)
        direct = sp[:, : self.D.shape[1]] @ self.D.T                # (K, p)
        if not n:
            return direct.astype(complex)
        bu = sp[:, : self.B.shape[1]] @ self.B.T                    # (K, n)
        # one LU per frequency, all frequencies in one batched call
        M = s[:, None, None] * np.eye(n) - self.A
        x = np.linalg.solve(M, bu[:, :, None])[:, :, 0]
        return x @ self.C.T + direct

    def poles(self):
        return np.linalg.eigvals(self.A)

    def is_stable(self):
        return self.order == 0 or bool(np.max(self.poles().real) < 0.0)
