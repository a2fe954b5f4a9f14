"""Fast evaluation of the discrete linear recursion used by every simulation.

    x[k] = Phi x[k-1] + Bin u[k],   y[k] = C x[k] + Dd u[k]

A Python loop over ``k`` costs microseconds per sample, so long blocks are evaluated in the
modal coordinates of ``Phi``: each eigenvalue is an independent first-order recursion that
``scipy.signal.lfilter`` runs in C. Complex eigenvalues of a real ``Phi`` come in conjugate
pairs; only one of each pair is filtered and the real part doubled. When ``Phi`` is
defective or its eigenvectors are ill-conditioned (repeated poles, for example a critically
damped instrument), the recursion falls back to an exact block method with matrix powers.
Short blocks (a node's sample-by-sample use) run a direct loop, which gives the same numbers
to rounding.
"""

import numpy as np
from scipy.signal import lfilter

__all__ = ['LinearRecursion', 'propagate']

_DIRECT_MAX = 32
_COND_MAX = 1e7


class LinearRecursion:
    """Precomputed evaluator of ``x[k] = Phi x[k-1] + Bin u[k]``, ``y[k] = C x[k] + Dd u[k]``.

    Parameters
    ----------
    Phi : ndarray (n, n)
    Bin : ndarray (n, m)
    C : ndarray (p, n), optional
        Output map; the identity (outputs = states) when omitted.
    Dd : ndarray (p, m), optional
        Direct map from ``u[k]`` to ``y[k]``.
    """

    def __init__(self, Phi, Bin, C=None, Dd=None):
        self.Phi = np.asarray(Phi, dtype=float)
        n = self.Phi.shape[0]
        self.Bin = np.asarray(Bin, dtype=float).reshape(n, -1)
        m = self.Bin.shape[1]
        self.C = np.eye(n) if C is None else np.asarray(C, dtype=float).reshape(-1, n)
        p = self.C.shape[0]
        self.Dd = np.zeros((p, m)) if Dd is None else np.asarray(Dd, dtype=float).reshape(p, m)
        self._modal = None
        if n:
            lam, V = np.linalg.eig(self.Phi)
            if np.isfinite(np.linalg.cond(V)) and np.linalg.cond(V) < _COND_MAX:
                Vinv = np.linalg.inv(V)
                keep = []
                for j, lj in enumerate(lam):
                    if abs(lj.imag) <= 1e-14 * max(1.0, abs(lj)):
                        keep.append((j, 1.0, True))
                    elif lj.imag > 0:
                        keep.append((j, 2.0, False))
                idx = np.array([k[0] for k in keep], dtype=int)
                weight = np.array([k[1] for k in keep])
                self._modal = {
                    'lam': lam[idx],
                    'real': np.array([k[2] for k in keep]),
                    'G': Vinv[idx] @ self.Bin,          # modal inputs
                    'Vinv': Vinv[idx],
                    'H': (self.C @ V[:, idx]) * weight,  # modal outputs (x2 for pairs)
                    'V': V[:, idx] * weight,
                }

    @property
    def order(self):
        return self.Phi.shape[0]

    def run(self, u, x0, return_states=False):
        """Advance from state ``x0`` (the state before ``u[0]``) through inputs ``u`` (N, m).

        Returns
        -------
        y : ndarray (N, p)
        x_last : ndarray (n,)
            State after the last input (``x0`` when ``N = 0``).
        states : ndarray (N, n)
            Only with ``return_states=True``.
        """
        u = np.asarray(u, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        N = u.shape[0]
        x0 = np.asarray(x0, dtype=float).reshape(self.order)
        if N <= _DIRECT_MAX or self._modal is None and N <= 4 * _DIRECT_MAX:
            return self._direct(u, x0, return_states)
        if self._modal is None:
            return self._blocked(u, x0, return_states)
        return self._run_modal(u, x0, return_states)

    # -- implementations ----------------------------------------------------------
    def _direct(self, u, x0, return_states):
        N = u.shape[0]
        X = np.empty((N, self.order))
        x = x0
        Bu = u @ self.Bin.T
        for k in range(N):
            x = self.Phi @ x + Bu[k]
            X[k] = x
        y = X @ self.C.T + u @ self.Dd.T
        out = (y, x.copy())
        return out + (X,) if return_states else out

    def _run_modal(self, u, x0, return_states):
        md = self._modal
        N = u.shape[0]
        p = self.C.shape[0]
        y = u @ self.Dd.T if p else np.zeros((N, 0))
        xi0 = md['Vinv'] @ x0
        X = np.zeros((N, self.order)) if return_states else None
        xi_last = np.empty(len(md['lam']), dtype=complex)
        for j, lj in enumerate(md['lam']):
            g = md['G'][j]
            if md['real'][j]:
                w = u @ g.real
                xi = lfilter([1.0], [1.0, -lj.real], w, zi=[lj.real * xi0[j].real])[0]
                y += np.outer(xi, md['H'][:, j].real)
                if return_states:
                    X += np.outer(xi, md['V'][:, j].real)
                xi_last[j] = xi[-1]
            else:
                w = (u @ g.real) + 1j * (u @ g.imag)
                xi = lfilter([1.0], [1.0, -lj], w, zi=[lj * xi0[j]])[0]
                h = md['H'][:, j]
                y += np.outer(xi.real, h.real) - np.outer(xi.imag, h.imag)
                if return_states:
                    v = md['V'][:, j]
                    X += np.outer(xi.real, v.real) - np.outer(xi.imag, v.imag)
                xi_last[j] = xi[-1]
        x_last = (md['V'] @ xi_last).real
        out = (y, x_last)
        return out + (X,) if return_states else out

    def _blocked(self, u, x0, return_states, L=64):
        """Exact block evaluation with matrix powers for a non-diagonalizable ``Phi``."""
        N, m = u.shape
        n = self.order
        powers = np.empty((L + 1, n, n))
        powers[0] = np.eye(n)
        for i in range(1, L + 1):
            powers[i] = self.Phi @ powers[i - 1]
        # T[j, i] = Phi^(j-i) Bin for i <= j (block Toeplitz of the forced response)
        T = np.zeros((L, L, n, m))
        for j in range(L):
            for i in range(j + 1):
                T[j, i] = powers[j - i] @ self.Bin
        X = np.empty((N, n))
        x = x0
        for s in range(0, N, L):
            e = min(N, s + L)
            b = e - s
            forced = np.einsum('jinm,im->jn', T[:b, :b], u[s:e])
            free = np.einsum('jnk,k->jn', powers[1:b + 1], x)
            X[s:e] = forced + free
            x = X[e - 1]
        y = X @ self.C.T + u @ self.Dd.T
        out = (y, x.copy())
        return out + (X,) if return_states else out


def propagate(Phi, v, x0):
    """States ``x[k] = Phi x[k-1] + v[k]`` for ``k = 0..N-1`` from ``x[-1] = x0``; (N, n)."""
    v = np.asarray(v, dtype=float)
    n = v.shape[1]
    rec = LinearRecursion(Phi, np.eye(n))
    return rec.run(v, x0, return_states=True)[2]
