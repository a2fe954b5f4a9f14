"""Speed of the simulation paths against scipy baselines, all measured in this one run.

For each model (paper parameters, paper roll) at the node's default rate (100 Hz) and both
paths, the time to simulate 1e6 samples is set against

- ``scipy.signal.lfilter`` on a filter of the same order: for the exact path the augmented
  order (roll + instrument), the time including the generation of its 1e6 normal inputs;
  for the sampled path the instrument's order, run on the same 1e6 roll samples;
- ``scipy.signal.dlsim`` on the same discrete system as ours (for the exact path including
  the generation of its ``1e6 x n`` normal inputs, for the sampled path including the
  building of its stencil input).

Ratios printed: ``ours / lfilter`` (target: 3 or less) and ``dlsim / ours`` (target: 50 or
more). "ours" runs the 1e6 samples in calls of 2^18 samples, as ``simulate()`` does;
"one call" passes them in one call. Times are the best of ``--repeat`` rounds (dlsim: one
run), each round timing ours, ours in one call and lfilter one after the other, so that a
slow spell of the machine (they are shared) falls on all of them; each run is on a freshly
built simulation whose construction (discretization, theory for the initial state, the
compiled pass's tables) is not timed. The exact path draws ``m`` normals per sample (the
column ``m``, at most the augmented order: directions of the step's noise below its
rounding are dropped); the column ``normals`` is the time of drawing ``m x 1e6`` of them
with the same ziggurat, a floor of the exact path.

Usage::

    python benchmarks/bench_simulate.py [--samples 1000000] [--repeat 15] [--rate 100]
                                        [--dlsim-samples N]
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.signal import dlsim, lfilter

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gyro_nodes.core.instruments import MODELS, make_instrument  # noqa: E402
from gyro_nodes.core.kernel import standard_normals  # noqa: E402
from gyro_nodes.core.roll import RollGenerator  # noqa: E402
from gyro_nodes.core.simulate import ExactSimulation, SampledSimulation  # noqa: E402
from gyro_nodes.core.theory import default_roll_for  # noqa: E402

#: Samples per call, as :func:`gyro_nodes.core.simulate.simulate` cuts a run by default.
BLOCK = 1 << 18


def rounds(timed, repeat):
    """Best time of each ``(fn, setup)`` of ``timed`` over ``repeat`` rounds, each round
    running all of them once, in order; ``setup()`` (not timed) makes ``fn``'s argument."""
    best = [float('inf')] * len(timed)
    for _ in range(repeat):
        for i, (fn, setup) in enumerate(timed):
            arg = setup() if setup is not None else None
            t0 = time.perf_counter()
            fn(arg)
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def _filter_of_order(order):
    """A stable ``(b, a)`` of the given order (poles at 0.5; lfilter's time does not depend
    on the coefficients, but the direct form of the instruments' own polynomials, with
    poles within 1e-5 of 1 at 100 Hz, could overflow and time infinities)."""
    return np.full(order + 1, 1.0 / (order + 1)), np.poly(np.full(order, 0.5))


def _stencil(sim, r, rd):
    """The (N, 4) input SampledSimulation builds from the samples (without its first one)."""
    if sim.reconstruction == 'hermite':
        return np.column_stack([r[:-1], rd[:-1], r[1:], rd[1:]])
    full = np.concatenate([[r[0]] * 3, r[1:]])
    return np.column_stack([full[:-3], full[1:-2], full[2:-1], full[3:]])


def bench_model(model, n, rate_hz, repeat, n_dlsim):
    inst = make_instrument(model)
    roll = default_roll_for(inst)
    dt = 1.0 / rate_hz
    base = 'rate' if roll.form == 'rate' else 'angle'
    rows = []

    # -- exact path ---------------------------------------------------------------------
    ex = ExactSimulation(roll, inst, dt, np.random.default_rng(0))
    rec = ex.rec
    order, m = rec.order, rec.m

    def new_exact():
        return ExactSimulation(roll, inst, dt, np.random.default_rng(1))

    def exact_blocks(sim):
        for a in range(0, n, BLOCK):
            sim.next(min(BLOCK, n - a))

    new_exact().next(n)  # warm up
    b, a = _filter_of_order(order)
    rng = np.random.default_rng(2)
    t_ours, t_one, t_lf, t_normals = rounds(
        [
            (exact_blocks, new_exact),
            (lambda sim: sim.next(n), new_exact),
            (lambda _: lfilter(b, a, rng.standard_normal(n)), None),
            (lambda _: standard_normals(rng, m * n), None),
        ],
        repeat,
    )
    sys_d = (rec.Phi, rec.Bin, rec.C, np.zeros((rec.C.shape[0], rec.Bin.shape[1])), dt)
    t0 = time.perf_counter()
    dlsim(sys_d, rng.standard_normal((n_dlsim, rec.Bin.shape[1])))
    t_dl = (time.perf_counter() - t0) * n / n_dlsim
    rows.append((model, 'exact', order, m, t_ours, t_one, t_lf, t_dl, t_normals))

    # -- sampled path -------------------------------------------------------------------
    _, x = RollGenerator(roll, dt, np.random.default_rng(3)).next(n)
    r, rd = x[:, 0], (x[:, 1] if base == 'angle' else None)

    def new_sampled():
        return SampledSimulation(inst, dt, base=base, roll=roll)

    def sampled_blocks(sim):
        for a in range(0, n, BLOCK):
            sim.process(r[a : a + BLOCK], None if rd is None else rd[a : a + BLOCK])

    new_sampled().process(r, rd)  # warm up
    sam = new_sampled()
    srec = sam.rec
    b, a = _filter_of_order(srec.order)
    t_ours, t_one, t_lf = rounds(
        [
            (sampled_blocks, new_sampled),
            (lambda sim: sim.process(r, rd), new_sampled),
            (lambda _: lfilter(b, a, r), None),
        ],
        repeat,
    )
    sys_d = (srec.Phi, srec.Bin, srec.C, srec.Dd, dt)
    k = n_dlsim + 1
    t0 = time.perf_counter()
    dlsim(sys_d, _stencil(sam, r[:k], None if rd is None else rd[:k]))
    t_dl = (time.perf_counter() - t0) * n / n_dlsim
    rows.append((model, 'sampled', srec.order, None, t_ours, t_one, t_lf, t_dl, None))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--samples', type=int, default=1_000_000)
    ap.add_argument('--repeat', type=int, default=15)
    ap.add_argument('--rate', type=float, default=100.0, help='sample rate, Hz')
    ap.add_argument(
        '--dlsim-samples',
        type=int,
        default=None,
        help='run dlsim on this many samples and scale (it is a Python loop, '
        'linear in the samples); default: all',
    )
    args = ap.parse_args(argv)
    n = args.samples
    n_dlsim = args.dlsim_samples or n
    print(
        f'# {n:.0e} samples at {args.rate:g} Hz; best of {args.repeat} '
        f'(dlsim: one run of {n_dlsim:.0e}, scaled to {n:.0e})'
    )
    print(
        f'# python {platform.python_version()}, numpy {np.__version__}, '
        f'scipy {scipy.__version__}, {platform.machine()}, {os.cpu_count()} cpus, '
        f'OPENBLAS_NUM_THREADS={os.environ.get("OPENBLAS_NUM_THREADS", "unset")}'
    )
    load0 = os.getloadavg()[0]
    rows = []
    for model in MODELS:
        rows += bench_model(model, n, args.rate, args.repeat, n_dlsim)
    load1 = os.getloadavg()[0]
    print(f'# load average (1 min) {load0:.2f} at start, {load1:.2f} at end')
    head = (
        '| model | path | order | m | ours (ms) | ours, one call (ms) | lfilter (ms) | '
        'dlsim (ms) | ours / lfilter | dlsim / ours | normals (ms) |'
    )
    print(head)
    print('|' + '---|' * 11)
    for model, path, order, m, t, one, lf, dl, normals in rows:
        nm = f'{normals * 1e3:.1f}' if normals is not None else ''
        ms = str(m) if m is not None else ''
        print(
            f'| {model} | {path} | {order} | {ms} | {t * 1e3:.1f} | {one * 1e3:.1f} | '
            f'{lf * 1e3:.1f} | {dl * 1e3:.0f} | {t / lf:.1f} | {dl / t:.0f} | {nm} |'
        )
    worst = max(t / lf for _, _, _, _, t, _, lf, _, _ in rows)
    slowest = min(dl / t for _, _, _, _, t, _, _, dl, _ in rows)
    print(f'# worst ours / lfilter {worst:.2f} (target <= 3); '
          f'least dlsim / ours {slowest:.0f} (target >= 50)')


if __name__ == '__main__':
    main()
