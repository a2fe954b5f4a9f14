#!/usr/bin/env python3
"""Throughput of the node suite, in one process and as separate processes.

One ship: ``roll_generator`` + the four instruments + ``error_estimator`` (every
instrument output into the estimator). Measured in the same run:

1. **baseline**: a bare ``sensor_msgs/Imu`` publisher/subscriber pair, as fast as it goes
   (typed messages, and raw CDR as the nodes use them), in one process (EventsExecutor)
   and as two processes;
2. **in process, as fast as possible**: the roll generator as a driver (``realtime:
   false``), every node on one EventsExecutor; roll samples per second, and CPU time per
   roll sample of each node's callbacks (the rest is the executor and the middleware);
3. **in process, real time**: the roll at ``--rate`` Hz (default 1000), then at 80, 65, 50 %
   of the rate of 2 until one is sustained, on the wall clock; sustained means every sample
   reached every instrument and the estimator (none lost, none missed) and the backlog of
   the slowest instrument stayed below 0.5 s of roll;
4. **separate processes, real time**: each executable as ``python -m``, at increasing rates
   until one is not sustained; CPU time per roll sample of each process (from /proc).

Every process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and one domain id
(``ROS_DOMAIN_ID``, default derived from the pid).

Examples
--------
::

    python benchmarks/bench_nodes.py                 # about 3 minutes
    python benchmarks/bench_nodes.py --quick --json bench.json
"""

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from _procs import child_env as _env
from _procs import cpu_s as _cpu_s

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 101))

MODELS = ('gyrotachometer', 'gyrostabilizer', 'gyropendulum', 'gyrocompass')


# ------------------------------------------------------------------------------------------
# 1. baseline
# ------------------------------------------------------------------------------------------
def _baseline_inprocess(n, raw):
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from gyro_nodes.nodes._common import QOS_DATA
    from gyro_nodes.nodes.suite import spin_until_done
    from msgs_util.convert import roll_to_imu

    ctx = Context()
    rclpy.init(context=ctx, args=[])
    ex = EventsExecutor(context=ctx)
    a, b = Node('bench_pub', context=ctx), Node('bench_sub', context=ctx)
    ex.add_node(a)
    ex.add_node(b)
    got = [0]

    def on_msg(msg):
        got[0] += 1

    b.create_subscription(Imu, 'bench/imu', on_msg, QOS_DATA, raw=raw)
    pub = a.create_publisher(Imu, 'bench/imu', QOS_DATA)
    msg = roll_to_imu(0, 0.1, 0.2, 'base_link')
    payload = bytes(serialize_message(msg))
    sent = [0]
    from rclpy.task import Future

    done = Future()

    def burst():
        for _ in range(10):
            if sent[0] < n:
                pub.publish(payload if raw else roll_to_imu(sent[0], 0.1, 0.2, 'base_link'))
                sent[0] += 1
        if got[0] >= n and not done.done():
            done.set_result(True)

    while pub.get_subscription_count() == 0:
        ex.spin_once(timeout_sec=0.05)
    a.create_timer(0.0, burst, clock=Clock(clock_type=ClockType.STEADY_TIME))
    t0, c0 = time.perf_counter(), time.process_time()
    spin_until_done(ex, done, 120.0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ex.shutdown()
    a.destroy_node()
    b.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return {'messages': got[0], 'msg_per_s': got[0] / wall, 'cpu_us_per_msg': 1e6 * cpu / n}


def _baseline_role(role, n):
    """One side of the two-process baseline (run as a subprocess of this script)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from gyro_nodes.nodes._common import QOS_DATA
    from msgs_util.convert import roll_to_imu

    rclpy.init(args=[])
    ex = EventsExecutor()
    node = Node(f'bench_{role}')
    ex.add_node(node)
    if role == 'sub':
        got = [0]
        first, last = [None], [None]

        def on_msg(raw):
            last[0] = time.perf_counter()
            if first[0] is None:
                first[0] = last[0]
                print('first', flush=True)
            got[0] += 1

        node.create_subscription(Imu, 'bench/imu2', on_msg, QOS_DATA, raw=True)
        print('ready', flush=True)
        deadline = time.monotonic() + 120
        while got[0] < n and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.5)
            if last[0] is not None and time.perf_counter() - last[0] > 3.0:
                break
        print(
            json.dumps(
                {
                    'received': got[0],
                    'seconds': (last[0] or 0) - (first[0] or 0),
                    'cpu_s': time.process_time(),
                }
            ),
            flush=True,
        )
    else:
        pub = node.create_publisher(Imu, 'bench/imu2', QOS_DATA)
        while pub.get_subscription_count() == 0:
            ex.spin_once(timeout_sec=0.05)
        ex.spin_once(timeout_sec=0.5)
        payload = bytes(serialize_message(roll_to_imu(0, 0.1, 0.2, 'base_link')))
        c0, t0 = time.process_time(), time.perf_counter()
        for _ in range(n):
            pub.publish(payload)
        print(
            json.dumps(
                {'sent': n, 'seconds': time.perf_counter() - t0, 'cpu_s': time.process_time() - c0}
            ),
            flush=True,
        )
        pub.wait_for_all_acked()
    rclpy.try_shutdown()


def _baseline_processes(n):
    """A raw Imu publisher flat out into a subscriber in another process."""
    cmd = [sys.executable, __file__, '--role']
    sub = subprocess.Popen(
        cmd + ['sub', '--n', str(n)], env=_env(), stdout=subprocess.PIPE, text=True
    )
    assert sub.stdout.readline().strip() == 'ready'
    pub = subprocess.Popen(
        cmd + ['pub', '--n', str(n)], env=_env(), stdout=subprocess.PIPE, text=True
    )
    out, _ = sub.communicate(timeout=180)
    pout, _ = pub.communicate(timeout=60)
    r = json.loads(out.strip().splitlines()[-1])
    w = json.loads(pout.strip().splitlines()[-1])
    return {
        'sent': n,
        'received': r['received'],
        'lost_fraction': 1 - r['received'] / n,
        'publish_msg_per_s': n / w['seconds'],
        'receive_msg_per_s': r['received'] / r['seconds'] if r['seconds'] else None,
        'publisher_cpu_us_per_msg': 1e6 * w['cpu_s'] / n,
    }


# ------------------------------------------------------------------------------------------
# 2.-3. the suite in one process
# ------------------------------------------------------------------------------------------
def _timed(obj, name, acc, key):
    """Wrap a bound method with a perf_counter accumulator."""
    f = getattr(obj, name)

    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            acc[key] = acc.get(key, 0.0) + time.perf_counter() - t

    setattr(obj, name, wrapper)
    return wrapper


def _suite_inprocess(rate_hz, duration_s, realtime):
    import rclpy
    from rclpy.context import Context

    from gyro_nodes.nodes.suite import InProcessSuite, ship_suite

    ctx = Context()
    rclpy.init(context=ctx, args=[])
    roll = {
        'rate_hz': float(rate_hz),
        'realtime': realtime,
        'seed': 1,
        'duration_s': float(duration_s),
    }
    specs = ship_suite('bench', roll, estimator_params={'publish_hz': 1.0})
    suite = InProcessSuite(specs, ctx)
    acc = {}
    try:
        suite.wait_ready(30.0)
        gen = suite.generators[0]
        _timed(gen, 'publish_next', acc, 'roll_generator')
        for inst in suite.instruments:
            # the subscription holds the bound method: wrap the one it calls
            inst._sub.callback = _timed(inst, '_on_imu', acc, inst.model)
        est = suite.estimators[0]
        for inp in est.inputs.values():
            inp.sub.callback = _timed(inp, 'on_message', acc, 'error_estimator')
        lag = [0.0]

        def tick():  # backlog of the slowest instrument, in seconds of roll
            if realtime:
                slowest = min(i.counts['received'] for i in suite.instruments)
                lag[0] = max(lag[0], (gen.published - slowest) / rate_hz)

        t0, c0 = time.perf_counter(), time.process_time()
        finished = suite.run(timeout_s=duration_s * (1.5 if realtime else 100) + 60, on_tick=tick)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        n = gen.published
        processed = {i.model: i.counts['processed'] for i in suite.instruments}
        est_ok = sum(inp.counts['ok'] + inp.counts['settling'] for inp in est.inputs.values())
        missed = sum(inp.gate.missed for inp in est.inputs.values()) + sum(
            i.counts['missed'] + i.counts['gap'] for i in suite.instruments
        )
        lossless = (
            finished
            and all(v == n for v in processed.values())
            and est_ok == 4 * n
            and missed == 0
        )
        result = {
            'rate_hz': rate_hz,
            'realtime': realtime,
            'samples': n,
            'wall_s': wall,
            'samples_per_s': n / wall,
            'cpu_fraction': cpu / wall,
            'cpu_us_per_sample': 1e6 * cpu / max(n, 1),
            'node_cpu_us_per_sample': {k: 1e6 * v / max(n, 1) for k, v in acc.items()},
            'lossless': lossless,
            'max_backlog_s': lag[0] if realtime else None,
        }
        if realtime:
            result['sustained'] = lossless and lag[0] < 0.5
    finally:
        suite.close()
        rclpy.try_shutdown(context=ctx)
    return result


# ------------------------------------------------------------------------------------------
# 4. the suite as separate processes
# ------------------------------------------------------------------------------------------
def _suite_processes(rate_hz, duration_s, ns, warmup_s=2.0):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    ros = ['--ros-args', '-r', f'__ns:=/{ns}', '--log-level', 'warn']
    procs = {}
    for model in MODELS:
        procs[model] = subprocess.Popen(
            [sys.executable, '-m', 'gyro_nodes.nodes.instrument', model, *ros], env=_env()
        )
    procs['error_estimator'] = subprocess.Popen(
        [sys.executable, '-m', 'gyro_nodes.nodes.error_estimator', *ros, '-p', 'publish_hz:=4.0'],
        env=_env(),
    )
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    ex = EventsExecutor(context=ctx)
    node = Node('bench_listener', context=ctx)
    ex.add_node(node)
    latest = {}

    def on_diag(msg):
        for st in msg.status:
            if st.hardware_id.startswith(f'/{ns}/'):
                latest[st.name] = {kv.key: kv.value for kv in st.values}

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)

    def spin_while(cond, limit_s):
        end = time.monotonic() + limit_s
        while cond() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)

    def total(name):
        d = latest.get(name)
        return 0 if d is None else int(d['samples']) + int(d['settling'])

    try:
        spin_while(lambda: len(latest) < 8, 60.0)  # the estimator knows every instrument
        n = int(round(rate_hz * (warmup_s + duration_s)))
        procs['roll_generator'] = subprocess.Popen(
            [
                sys.executable,
                '-m',
                'gyro_nodes.nodes.roll_generator',
                *ros,
                '-p',
                f'rate_hz:={float(rate_hz)}',
                '-p',
                f'duration_s:={warmup_s + duration_s}',
                '-p',
                'seed:=1',
                '-p',
                'wait_subscribers:=4',
            ],
            env=_env(),
        )
        key = 'gyrotachometer/error'
        spin_while(lambda: total(key) < rate_hz * warmup_s, 120.0)  # streaming
        cpu0 = {k: _cpu_s(p.pid) for k, p in procs.items()}
        c0, t0 = total(key), time.monotonic()
        spin_while(lambda: time.monotonic() - t0 < duration_s, duration_s + 1)
        cpu = {k: _cpu_s(p.pid) - cpu0[k] for k, p in procs.items()}
        c1, t1 = total(key), time.monotonic()
        spin_while(lambda: any(total(k) < n for k in latest), 10.0 + duration_s)
        spin_while(lambda: True, 0.6)  # the last diagnostics
        counts = {k: total(k) for k in latest}
        bad = {k: (int(d['rejected']), int(d['missed'])) for k, d in latest.items()}
        lossless = (
            len(counts) == 8
            and all(c == n for c in counts.values())
            and all(b == (0, 0) for b in bad.values())
        )
        rate_seen = (c1 - c0) / (t1 - t0)
        return {
            'rate_hz': rate_hz,
            'samples': n,
            'lossless': lossless,
            'measured_samples_per_s': rate_seen,
            'sustained': lossless and rate_seen > 0.9 * rate_hz,
            'received': counts,
            'rejected_missed': bad,
            'process_cpu_us_per_sample': {k: 1e6 * v / max(c1 - c0, 1) for k, v in cpu.items()},
        }
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


# ------------------------------------------------------------------------------------------
def _print(title, r):
    print(f'\n== {title}')
    print(
        json.dumps(r, indent=2, default=lambda x: round(x, 3) if isinstance(x, float) else str(x))
    )
    sys.stdout.flush()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rate', type=float, default=1000.0, help='real-time roll rate, Hz')
    p.add_argument('--duration', type=float, default=10.0, help='seconds per real-time run')
    p.add_argument('--quick', action='store_true', help='shorter runs')
    p.add_argument('--json', help='write all results to this file')
    p.add_argument('--role', choices=['pub', 'sub'], help=argparse.SUPPRESS)
    p.add_argument('--n', type=int, default=50000, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role:
        return _baseline_role(args.role, args.n)
    dur = 4.0 if args.quick else args.duration
    n_base = 20000 if args.quick else 100000
    out = {'cpus': os.cpu_count(), 'python': sys.version.split()[0]}
    out['baseline_inprocess_typed'] = _baseline_inprocess(n_base, raw=False)
    _print('baseline, in process, typed Imu', out['baseline_inprocess_typed'])
    out['baseline_inprocess_raw'] = _baseline_inprocess(n_base, raw=True)
    _print('baseline, in process, raw CDR Imu', out['baseline_inprocess_raw'])
    out['baseline_processes_raw'] = _baseline_processes(n_base)
    _print('baseline, two processes, raw CDR Imu, flat out', out['baseline_processes_raw'])
    fast = _suite_inprocess(1000.0, 20.0 if args.quick else 60.0, realtime=False)
    out['suite_inprocess_fast'] = fast
    _print('suite in process, as fast as possible', fast)
    rt = [_suite_inprocess(args.rate, dur, realtime=True)]
    for frac in (0.8, 0.65, 0.5):
        rate = math.floor(frac * fast['samples_per_s'] / 100.0) * 100.0
        if rate <= args.rate:
            break
        rt.append(_suite_inprocess(rate, dur, realtime=True))
        if rt[-1]['sustained']:
            break
    out['suite_inprocess_realtime'] = rt
    for r in rt:
        _print(f'suite in process, real time at {r["rate_hz"]:g} Hz', r)
    procs = []
    for i, rate in enumerate((250.0, 500.0, 1000.0, 1500.0, 2000.0, 3000.0, 4000.0)):
        r = _suite_processes(rate, dur, f'bench_{os.getpid()}_{i}')
        procs.append(r)
        _print(f'suite as processes, real time at {rate:g} Hz', r)
        if not r['sustained']:
            break
    out['suite_processes_realtime'] = procs
    ok_in = [r['rate_hz'] for r in rt if r['sustained']]
    ok_pr = [r['rate_hz'] for r in procs if r['sustained']]
    out['summary'] = {
        'baseline_inprocess_typed_msg_per_s': out['baseline_inprocess_typed']['msg_per_s'],
        'baseline_inprocess_raw_msg_per_s': out['baseline_inprocess_raw']['msg_per_s'],
        'baseline_processes_raw_receive_msg_per_s': out['baseline_processes_raw'][
            'receive_msg_per_s'
        ],
        'baseline_processes_raw_lost_fraction': out['baseline_processes_raw']['lost_fraction'],
        'inprocess_fast_samples_per_s': fast['samples_per_s'],
        'inprocess_highest_sustained_hz': max(ok_in) if ok_in else None,
        'processes_highest_sustained_hz': max(ok_pr) if ok_pr else None,
        'realtime_1khz_inprocess_sustained': bool(rt[0]['sustained']),
    }
    _print('summary', out['summary'])
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
