"""Output latency of the nodes with and without a refit of the roll_identifier running.

One process, one executor (the executables' EventsExecutor): a gyrostabilizer node and a
tap that publishes a synthetic roll (exact generator, one band of period 3.9 s, stamps at
10 Hz) at ``--pace`` messages a second of wall time and receives the instrument's output;
the latency is the wall time from the publication of an ``Imu`` to the reception of the
output with its stamp. Three runs in the same session:

- ``baseline``: no identifier;
- ``process``: the roll_identifier in the same executor, refitting a ``--window`` s
  window every ``--refit`` s of stamps in its worker process (as shipped);
- ``thread``: the same with the fit in a thread of this process (the GIL held by the
  optimizer), for comparison.

Latencies are split by whether a refit was in flight when the output arrived.

    python benchmarks/bench_identify_node.py [--samples N] [--pace HZ]
"""

import argparse
import concurrent.futures
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def _run(mode, samples, pace, window_s, refit_s, domain):
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Imu, JointState

    from gyro_nodes.core.roll import RollProcess, sample_roll
    from gyro_nodes.nodes import _worker
    from gyro_nodes.nodes._common import QOS_DATA, default_executor
    from gyro_nodes.nodes.instrument import InstrumentNode
    from gyro_nodes.nodes.roll_identifier import RollIdentifierNode
    from msgs_util.convert import roll_to_imu

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    ex = default_executor(ctx)
    ns = f'/bench_{mode}_{os.getpid()}'
    nodes = [InstrumentNode('gyrostabilizer', context=ctx, namespace=ns)]
    ident = None
    if mode != 'baseline':
        ident = RollIdentifierNode(
            context=ctx,
            namespace=ns,
            parameter_overrides=[
                Parameter('window_s', value=float(window_s)),
                Parameter('refit_s', value=float(refit_s)),
                Parameter('max_components', value=2),
            ],
        )
        if mode == 'thread':
            worker = ident._worker
            worker.shutdown()
            worker._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
            worker.warm = worker._pool.submit(_worker._ready)
        nodes.append(ident)
    tap = Node('tap', context=ctx, namespace=ns)
    for n in nodes + [tap]:
        ex.add_node(n)
    pub = tap.create_publisher(Imu, 'roll/imu', QOS_DATA)
    sent, lat = {}, []

    def on_out(m):
        now = time.monotonic()
        lat.append((now, now - sent[m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec]))

    tap.create_subscription(JointState, 'gyrostabilizer/output', on_out, QOS_DATA)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 3.0 or (ident is not None and not ident._worker.warm.done()):
        ex.spin_once(timeout_sec=0.05)
    roll = RollProcess.from_params(form='angle', variance=0.02, mu=0.2, lam=1.6)
    t, x = sample_roll(roll, samples, 0.1, np.random.default_rng(8))
    t_ns = 1_700_000_000_000_000_000 + np.round(t * 1e9).astype(np.int64)
    step = 1.0 / pace
    start = time.monotonic()
    for i in range(samples):
        due = start + i * step
        ex.spin_once(timeout_sec=0.0)
        while time.monotonic() < due:
            ex.spin_once(timeout_sec=max(0.0, due - time.monotonic()))
        sent[int(t_ns[i])] = time.monotonic()
        pub.publish(roll_to_imu(int(t_ns[i]), float(x[i, 0]), float(x[i, 1]), 'base_link'))
    while len(lat) < samples and time.monotonic() - start < samples * step + 120:
        ex.spin_once(timeout_sec=0.05)
    fits = [] if ident is None else [(a, b) for a, b, _ in ident.fit_log]
    if ident is not None and ident._job is not None:  # a fit still in flight
        fits.append((ident._worker._submitted, float('inf')))
    out = {'lost': samples - len(lat), 'fits': len(fits)}
    out['during'] = [v for tt, v in lat if any(a <= tt <= b for a, b in fits)]
    out['outside'] = [v for tt, v in lat if not any(a <= tt <= b for a, b in fits)]
    ex.shutdown()
    for n in nodes + [tap]:
        n.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return out


def _pct(v):
    if len(v) < 10:
        return '-', '-'
    a = np.asarray(v) * 1e3
    return f'{np.percentile(a, 50):.3f}', f'{np.percentile(a, 99):.3f}'


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--samples', type=int, default=6000, help='roll samples (6000: 600 s)')
    ap.add_argument('--pace', type=float, default=100.0, help='messages a second of wall time')
    ap.add_argument('--window', type=float, default=600.0, help='window_s of the identifier')
    ap.add_argument('--refit', type=float, default=100.0, help='refit_s of the identifier')
    ap.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    args = ap.parse_args()
    rows = []
    for mode in ('baseline', 'process', 'thread'):
        r = _run(mode, args.samples, args.pace, args.window, args.refit, args.domain)
        rows.append((mode, r))
        print(f'{mode}: {r["fits"]} fits, {r["lost"]} lost', flush=True)
    base_p99 = float(_pct(rows[0][1]['outside'])[1])
    print('\n| run | refit running | outputs | p50 (ms) | p99 (ms) | p99 / baseline p99 |')
    print('|---|---|---|---|---|---|')
    for mode, r in rows:
        for label, key in (('no', 'outside'), ('yes', 'during')):
            if mode == 'baseline' and key == 'during':
                continue
            p50, p99 = _pct(r[key])
            ratio = f'{float(p99) / base_p99:.2f}' if p99 != '-' else '-'
            print(f'| {mode} | {label} | {len(r[key])} | {p50} | {p99} | {ratio} |')
    print(f'\nos.cpu_count() = {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}')


if __name__ == '__main__':
    main()
