"""Speed of roll identification: one fit of a 20-minute window at 10 Hz and at 100 Hz.

The window is a two-band roll from the exact generator (the sum of two independent
angle-form generators: mu = 0.1, lam = 0.8 and mu = 0.15, lam = 1.6, variances 0.03 and 0.01
rad^2) on stamps with +-10% jitter. Each row is timed against ``scipy.signal.welch`` on the
same window in the same run (the baseline: the model-free spectrum a user would otherwise
compute; segments of 4096 samples), best of the rounds for the baseline, one fit for ours
(a fit is deterministic and long). Also one exact log-likelihood and one with its gradient
(K = 2), the unit of the optimizer's work, by the project's kernel (``_kernels.c``) and, for
reference, by celerite2's own kernels on the same window, and a refit of the next window
(another seed) warm-started from the first one's identification (``start=``, which adds one
start to a cold search).
Wall time and CPU time (``time.process_time``) both: on a shared machine the wall time
measures the load, the CPU time the work; the ratios are CPU against CPU.

    python benchmarks/bench_identify.py [--rounds N]
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from gyro_nodes.core import identify as idf  # noqa: E402
from gyro_nodes.core.roll import RollGenerator, RollProcess  # noqa: E402

ROLLS = (RollProcess.from_params(form='angle', variance=0.03, mu=0.1, lam=0.8),
         RollProcess.from_params(form='angle', variance=0.01, mu=0.15, lam=1.6))
WINDOW_S = 1200.0


def window(rate_hz, seed=1):
    fine = 1.0 / (10.0 * rate_hz)
    n = int(WINDOW_S * rate_hz * 10)
    y = np.zeros(n)
    for k, roll in enumerate(ROLLS):
        t, x = RollGenerator(roll, fine, np.random.default_rng([seed, k])).next(n)
        y += x[:, 0]
    rng = np.random.default_rng(seed)
    idx = np.arange(10, n - 10, 10)
    idx = idx + rng.integers(-1, 2, idx.size)
    return t[idx], y[idx]


def best(f, rounds):
    out = []
    for _ in range(rounds):
        t0 = time.process_time()
        f()
        out.append(time.process_time() - t0)
    return min(out)


def timed(f):
    w0, c0 = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - w0, time.process_time() - c0


def main(argv=None):
    import scipy.optimize  # noqa: F401  (imported once by a node, not at each refit)
    import scipy.stats  # noqa: F401
    from scipy.signal import welch

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rounds', type=int, default=5)
    args = ap.parse_args(argv)
    rows = []
    for rate in (10.0, 100.0):
        t, y = window(rate)
        welch_s = best(lambda y=y, rate=rate: welch(y, fs=rate, nperseg=4096),
                       max(args.rounds, 20))
        rec = idf.prepare_record(t, y)
        lik = idf._Likelihood(rec.t, rec.y)
        x = idf._pack([0.03, 0.01], [0.1, 0.15], [0.8, 1.6], 1e-6)
        ll_s = best(lambda: lik.value(x), args.rounds)
        grad_s = best(lambda: lik.value_and_grad(x), args.rounds)
        c2_s = best(lambda: lik._celerite2_value_and_grad(x), args.rounds)
        ident, fit_w, fit_c = timed(lambda t=t, y=y: idf.identify_roll(t, y))
        t2, y2 = window(rate, seed=2)
        _, warm_w, warm_c = timed(lambda: idf.identify_roll(t2, y2, start=ident))
        periods = ', '.join(f'{c.period_s:.3f}' for c in ident.components)
        rows.append((rate, t.size, welch_s, ll_s, grad_s, c2_s, fit_w, fit_c, warm_w, warm_c,
                     ident.K, periods, ident.thinned_by))
    print('| rate | samples | welch CPU (ms) | log L CPU (ms) | log L + gradient CPU (ms) | '
          'same by celerite2 (ms) | fit wall / CPU (s) | fit CPU / welch CPU | '
          'warm refit wall / CPU (s) | K | periods (s) | search on every m-th |')
    print('|---|---|---|---|---|---|---|---|---|---|---|---|')
    for rate, n, w, ll, g, c2, fw, fc, ww, wc, K, per, m in rows:
        print(f'| {rate:g} Hz | {n} | {w * 1e3:.2f} | {ll * 1e3:.2f} | {g * 1e3:.2f} | '
              f'{c2 * 1e3:.2f} | {fw:.2f} / {fc:.2f} | {fc / w:.0f} | {ww:.2f} / {wc:.2f} | '
              f'{K} | {per} | {m} |')
    print(f'\nos.cpu_count() = {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}')


if __name__ == '__main__':
    main()
