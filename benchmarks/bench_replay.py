#!/usr/bin/env python3
"""Speed of the bag paths: offline replay against decoding one by one, and estimator logging.

1. **offline replay**: one hour of roll at 1 kHz (3.6 million ``sensor_msgs/Imu``), written
   once into a temporary bag by ``write_roll_bag`` (timed too), replayed by ``replay_bag``:
   read (``BagReader.read_raw``), decode (``decode_imu_batch``), the instruments, the
   estimator with its diagnostics at 1 Hz, and every output written (``write_many``). Runs:
   the four instruments (14.4 million JointState written), one instrument, and the read and
   decode steps alone. Speed = roll time / CPU time (``time.process_time``: the machine
   may be shared), wall time beside it. Then the four instruments once more
   with every step timed: read (``read_raw`` and the replay's loop), decode
   (``decode_imu_batch``, ``imu_batch_to_roll``), instruments, statistics (the estimator's
   inputs, summaries and statuses), encode (JointState, ``/diagnostics``, statistics
   messages), compression (zstd) and the rest of the writing.
   ``/diagnostics`` alone: the estimator's last ``DiagnosticArray`` of that run (8
   statuses, 456 KeyValues) serialized by the compiled encoder (``msgs_util/_cdr.c``) and by
   the Python encoder it replaced (the tests' reference,
   ``tests/diagnostics_cases.reference_serialize_diagnostic_array``), CPU time per
   message and their ratio.
2. **baseline**: the same messages decoded one at a time with
   ``rclpy.serialization.deserialize_message`` plus ``msgs_util.imu_to_roll``, on a subset
   (``--baseline-n``, default 200000), extrapolated to the hour, in CPU time; the replay's
   ratios to it are printed.
3. **logging**: the suite as separate processes at ``--log-rate`` Hz (default 1000) on the
   wall clock, with two error estimators on the same instrument outputs, one with
   ``bag_path`` and one without; their CPU time (``/proc``) over the same run, beside the
   CPU time of the whole suite.

Every process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and one domain id.

Examples
--------
::

    python benchmarks/bench_replay.py                  # about 3 minutes
    python benchmarks/bench_replay.py --hours 0.1 --skip-logging --json replay.json
"""

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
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
# 1. offline replay
# ------------------------------------------------------------------------------------------
class _Timers:
    """Wall time spent inside chosen functions during a replay, by step.

    Each function is wrapped in place for the run (``attach``) and restored after
    (``detach``); they are called once per block or per publication, not per message, so the
    wrapping costs nothing measurable. The read step (``BagReader.read_raw`` and the replay's
    loop over its messages) is what is left of the total.
    """

    def __init__(self):
        self.seconds = {}
        self.cpu = {}
        self.last_call = {}  # function name -> (args, kwargs) of its last call
        self._saved = []

    def wrap(self, owner, name, step):
        original = getattr(owner, name)
        seconds, cpu, last_call = self.seconds, self.cpu, self.last_call
        seconds.setdefault(step, 0.0)
        cpu.setdefault(step, 0.0)
        stack = []  # nested calls of the same step count once

        def timed(*args, **kwargs):
            if stack:
                return original(*args, **kwargs)
            stack.append(1)
            last_call[name] = (args, kwargs)
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                seconds[step] += time.perf_counter() - t0
                cpu[step] += time.process_time() - c0
                stack.pop()

        self._saved.append((owner, name, original))
        setattr(owner, name, timed)

    def attach(self):
        import msgs_util
        import msgs_util.diagnostics
        from gyro_nodes import pipeline
        from msgs_util import chunks, writer

        self.wrap(msgs_util, 'decode_imu_batch', 'decode')
        self.wrap(msgs_util, 'imu_batch_to_roll', 'decode')
        self.wrap(pipeline.InstrumentPipeline, 'process_block', 'instruments')
        self.wrap(pipeline.EstimatorInput, 'process_block', 'statistics')
        self.wrap(pipeline.EstimatorPipeline, 'summaries', 'statistics')
        self.wrap(pipeline.EstimatorPipeline, 'statuses', 'statistics')
        self.wrap(msgs_util, 'encode_joint_state_batch', 'encode')
        self.wrap(msgs_util.diagnostics, 'serialize_diagnostic_array', 'encode')
        self.wrap(msgs_util.diagnostics, 'serialize_float64_multi_array', 'encode')
        self.wrap(writer.BagWriter, 'write_many', 'write')
        self.wrap(chunks, '_zstd_compress', 'compression')
        return self

    def detach(self):
        for owner, name, original in reversed(self._saved):
            setattr(owner, name, original)
        self._saved.clear()

    def breakdown(self, total_s, cpu=False):
        """Seconds per step (wall, or CPU); write is without compression; read is the rest."""
        out = dict(self.cpu if cpu else self.seconds)
        out['write'] = out.get('write', 0.0) - out.get('compression', 0.0)
        out['read_and_loop'] = total_s - sum(out.values())
        return out


def bench_offline(tmp, hours, rate_hz):
    from gyro_nodes.core.roll import RollProcess
    from gyro_nodes.offline.records import write_roll_bag
    from gyro_nodes.offline.replay import replay_bag
    from msgs_util import BagReader, decode_imu_batch, imu_batch_to_roll

    out = {}
    roll_s = 3600.0 * hours
    bag = tmp / 'roll'
    t0 = time.perf_counter()
    n = write_roll_bag(bag, RollProcess.from_params(form='angle'), rate_hz, roll_s, 7)
    out['messages'] = n
    out['roll_s'] = roll_s
    out['write_roll_bag_s'] = time.perf_counter() - t0
    out['bag_bytes'] = sum(f.stat().st_size for f in bag.iterdir())
    print(f'roll bag: {n} Imu in {out["write_roll_bag_s"]:.1f} s, '
          f'{out["bag_bytes"] / 2**20:.0f} MiB', flush=True)

    t0 = time.process_time()
    with BagReader(bag) as r:
        count = sum(1 for _ in r.read_raw(['/roll/imu']))
    out['read_raw_s'] = time.process_time() - t0
    assert count == n
    t0 = time.process_time()
    with BagReader(bag) as r:
        block = []
        for m in r.read_raw(['/roll/imu']):
            block.append(m.data)
            if len(block) == 65536:
                imu_batch_to_roll(decode_imu_batch(block, frame_ids=False), 'x')
                block = []
        imu_batch_to_roll(decode_imu_batch(block, frame_ids=False), 'x')
    out['read_decode_s'] = time.process_time() - t0
    t0 = time.process_time()
    with BagReader(bag) as r:  # the replay's read path: runs as rows, no object per message
        for _, _, rows in r.read_raw_runs(['/roll/imu'], rows=True):
            imu_batch_to_roll(decode_imu_batch(rows, frame_ids=False), 'x')
    out['read_rows_decode_s'] = time.process_time() - t0
    print(f'CPU time: read_raw: {out["read_raw_s"]:.1f} s ({out["read_raw_s"] / n * 1e6:.2f} '
          f'us/msg); read_raw + decode_imu_batch + roll: {out["read_decode_s"]:.1f} s '
          f'({out["read_decode_s"] / n * 1e6:.2f} us/msg); read_raw_runs(rows=True) + '
          f'decode_imu_batch + roll: {out["read_rows_decode_s"]:.1f} s '
          f'({out["read_rows_decode_s"] / n * 1e6:.2f} us/msg)', flush=True)

    config = str(REPO / 'config' / 'suite.yaml')
    for label, models in (('four_instruments', list(MODELS)), ('one_instrument',
                                                                ['gyrostabilizer'])):
        dest = tmp / f'out_{label}'
        cpu0 = time.process_time()
        res = replay_bag(bag, dest, models=models, param_file=config)
        cpu = time.process_time() - cpu0
        written = sum(res.written.values())
        out[label] = {
            'wall_s': res.seconds,
            'cpu_s': cpu,
            'speed_x_real_time': roll_s / res.seconds,
            'us_per_roll_message': res.seconds / n * 1e6,
            'messages_written': written,
            'out_bytes': sum(f.stat().st_size for f in dest.iterdir()),
        }
        print(f'replay, {label.replace("_", " ")}: {res.seconds:.1f} s for {roll_s:.0f} s of '
              f'roll = {roll_s / res.seconds:.0f} x real time '
              f'({res.seconds / n * 1e6:.2f} us per roll message, {written} messages '
              f'written; CPU {cpu:.1f} s)', flush=True)
        shutil.rmtree(dest)

    # where the time goes: the four instruments again, each step timed
    dest = tmp / 'out_timed'
    timers = _Timers().attach()
    cpu0 = time.process_time()
    try:
        res = replay_bag(bag, dest, models=list(MODELS), param_file=config)
    finally:
        timers.detach()
    cpu = time.process_time() - cpu0
    shutil.rmtree(dest)
    for key, total, use_cpu in (('steps_wall_s', res.seconds, False), ('steps_cpu_s', cpu, True)):
        steps = timers.breakdown(total, use_cpu)
        out[f'four_instruments_{key}'] = steps
        print(f'replay, four instruments, step by step, {"CPU" if use_cpu else "wall"} time '
              f'({total:.1f} s in all): '
              + ', '.join(f'{k} {v:.1f} s ({100 * v / total:.0f} %)'
                          for k, v in sorted(steps.items(), key=lambda kv: -kv[1])), flush=True)
    out['diagnostics_encoder'] = bench_diagnostics(
        timers.last_call['serialize_diagnostic_array'], roll_s
    )
    return out, bag


def bench_diagnostics(call, roll_s, loops=200, repeat=7):
    """CPU time per message of the C and the Python ``DiagnosticArray`` encoders (best of
    ``repeat`` runs of ``loops`` messages each) on the arguments ``call`` of a replay's
    ``serialize_diagnostic_array``."""
    sys.path.insert(0, str(REPO / 'tests'))
    from diagnostics_cases import reference_serialize_diagnostic_array
    from msgs_util.diagnostics import serialize_diagnostic_array

    args, kwargs = call
    statuses = list(args[1])
    args = (args[0], statuses, *args[2:])
    data = serialize_diagnostic_array(*args, **kwargs)
    assert data == reference_serialize_diagnostic_array(*args, **kwargs)
    out = {
        'statuses': len(statuses),
        'key_values': sum(len(s.values) for s in statuses),
        'bytes': len(data),
    }
    for label, encode in (('python_us', reference_serialize_diagnostic_array),
                          ('c_us', serialize_diagnostic_array)):
        best = float('inf')
        for _ in range(repeat):
            t0 = time.process_time()
            for _ in range(loops):
                encode(*args, **kwargs)
            best = min(best, (time.process_time() - t0) / loops)
        out[label] = best * 1e6
    out['python_over_c'] = out['python_us'] / out['c_us']
    n = roll_s  # one array per second of roll (publish_hz 1)
    print(f'/diagnostics encoder, the estimator\'s DiagnosticArray ({out["statuses"]} statuses, '
          f'{out["key_values"]} KeyValues, {out["bytes"]} bytes), CPU time per message: '
          f'Python (the encoder before) {out["python_us"]:.0f} us, C (msgs_util._cdr) '
          f'{out["c_us"]:.1f} us: {out["python_over_c"]:.1f} x faster; over the '
          f'{n:.0f} messages of this replay {out["python_us"] * n * 1e-6:.2f} s -> '
          f'{out["c_us"] * n * 1e-6:.2f} s', flush=True)
    return out


# ------------------------------------------------------------------------------------------
# 2. baseline: rclpy deserialization one by one
# ------------------------------------------------------------------------------------------
def bench_baseline(bag, n_subset, n_total):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu

    from msgs_util import BagReader, decode_imu_batch, imu_to_roll

    with BagReader(bag) as r:
        payloads = []
        for m in r.read_raw(['/roll/imu']):
            payloads.append(m.data)
            if len(payloads) == n_subset:
                break
    # CPU time (time.process_time), as the replay's: the machine may be shared
    t0 = time.process_time()
    for p in payloads:
        deserialize_message(p, Imu)
    deser = (time.process_time() - t0) / len(payloads)
    t0 = time.process_time()
    for p in payloads:
        imu_to_roll(deserialize_message(p, Imu), 'x')
    roll = (time.process_time() - t0) / len(payloads)
    t0 = time.process_time()
    decode_imu_batch(payloads, frame_ids=False)
    batch = (time.process_time() - t0) / len(payloads)
    out = {
        'subset': len(payloads),
        'deserialize_us': deser * 1e6,
        'deserialize_and_roll_us': roll * 1e6,
        'decode_imu_batch_us': batch * 1e6,
        'extrapolated_deserialize_and_roll_s': roll * n_total,
    }
    print(f'baseline on {len(payloads)} messages (CPU time): rclpy deserialize_message '
          f'{deser * 1e6:.1f} us/msg, + imu_to_roll {roll * 1e6:.1f} us/msg (extrapolated to '
          f'{n_total}: {roll * n_total:.0f} s); decode_imu_batch {batch * 1e6:.2f} us/msg',
          flush=True)
    return out


# ------------------------------------------------------------------------------------------
# 3. logging overhead
# ------------------------------------------------------------------------------------------
def _start(tmp, name, module, *args):
    log = open(tmp / f'{name}.log', 'w')
    p = subprocess.Popen([sys.executable, '-m', module, *args], env=_env(), cwd=REPO,
                         stdout=log, stderr=subprocess.STDOUT)
    p.name, p.log = name, log
    return p


def bench_logging(tmp, rate_hz, seconds, models):
    ns = f'/bench_replay_{os.getpid()}'
    ros = ['--ros-args', '-r', f'__ns:={ns}']
    inputs = '[' + ','.join(f'{m}/output' for m in models) + ']'
    procs = []
    bag = tmp / 'estimator_bag'
    try:
        for m in models:
            procs.append(_start(tmp, m, 'gyro_nodes.nodes.instrument', m, *ros))
        est = ['-p', f'inputs:={inputs}', '-p', 'publish_hz:=1.0']
        procs.append(_start(tmp, 'plain', 'gyro_nodes.nodes.error_estimator', *ros, '-r',
                            '__node:=estimator_plain', *est))
        procs.append(_start(tmp, 'logging', 'gyro_nodes.nodes.error_estimator', *ros, '-r',
                            '__node:=estimator_logging', *est, '-p', f'bag_path:={bag}'))
        time.sleep(5.0)                                   # discovery, parameter services
        n_wait = len(models)
        procs.append(_start(tmp, 'roll_generator', 'gyro_nodes.nodes.roll_generator', *ros,
                            '-p', f'rate_hz:={float(rate_hz)}', '-p', 'seed:=3', '-p',
                            f'wait_subscribers:={n_wait}'))
        time.sleep(5.0)
        cpu0 = {p.name: _cpu_s(p.pid) for p in procs}
        t0 = time.monotonic()
        time.sleep(seconds)
        cpu1 = {p.name: _cpu_s(p.pid) for p in procs}
        wall = time.monotonic() - t0
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            p.log.close()
    cpu = {k: (cpu1[k] - cpu0[k]) / wall for k in cpu0}      # cores
    suite = sum(v for k, v in cpu.items() if k != 'logging')
    from msgs_util import BagReader, bag_info

    info = bag_info(bag)
    with BagReader(bag) as r:  # did the suite keep up? the outputs recorded per second of roll
        topic = next(t.name for t in r.topics() if t.name.endswith('/output'))
        stamps = [m.log_time_ns for m in r.read_raw([topic])]
    recorded_hz = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
    out = {
        'rate_hz': rate_hz,
        'seconds': wall,
        'models': list(models),
        'cpu_cores': cpu,
        'estimator_plain': cpu['plain'],
        'estimator_logging': cpu['logging'],
        'added_cores': cpu['logging'] - cpu['plain'],
        'added_vs_estimator': (cpu['logging'] - cpu['plain']) / cpu['plain'],
        'added_vs_suite': (cpu['logging'] - cpu['plain']) / suite,
        'recorded_output_hz': recorded_hz,
        'bag_messages': info['message_count'],
        'bag_bytes': info['bag_size'],
    }
    print(f'logging at {rate_hz:g} Hz, {len(models)} instruments, {wall:.0f} s: estimator '
          f'{cpu["plain"] * 100:.1f} % of a core without bag_path, '
          f'{cpu["logging"] * 100:.1f} % with it: +{out["added_cores"] * 100:.1f} % of a '
          f'core = {out["added_vs_estimator"] * 100:.0f} % of the estimator, '
          f'{out["added_vs_suite"] * 100:.1f} % of the suite ({suite * 100:.0f} % of a core; '
          f'{info["message_count"]} messages logged, {recorded_hz:.0f} outputs/s of roll per '
          f'instrument)', flush=True)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--hours', type=float, default=1.0, help='roll time to replay (h)')
    p.add_argument('--rate', type=float, default=1000.0, help='roll sample rate (Hz)')
    p.add_argument('--baseline-n', type=int, default=200_000)
    p.add_argument('--skip-offline', action='store_true')
    p.add_argument('--skip-logging', action='store_true')
    p.add_argument('--log-rate', type=float, default=1000.0)
    p.add_argument('--log-seconds', type=float, default=60.0)
    p.add_argument('--log-models', nargs='+', default=list(MODELS))
    p.add_argument('--json', metavar='FILE')
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix='bench_replay_'))
    results = {}
    try:
        if not args.skip_offline:
            results['offline'], bag = bench_offline(tmp, args.hours, args.rate)
            results['baseline'] = bench_baseline(bag, args.baseline_n,
                                                 results['offline']['messages'])
            base = results['baseline']['extrapolated_deserialize_and_roll_s']
            for label in ('four_instruments', 'one_instrument'):
                run = results['offline'][label]
                run['vs_baseline_cpu'] = base / run['cpu_s']
                run['speed_x_real_time_cpu'] = results['offline']['roll_s'] / run['cpu_s']
                print(f'replay, {label.replace("_", " ")}, CPU time: '
                      f'{run["speed_x_real_time_cpu"]:.0f} x real time; '
                      f'{run["vs_baseline_cpu"]:.1f} x faster than decoding alone one by one '
                      f'with rclpy (CPU {base:.1f} s)', flush=True)
            shutil.rmtree(bag)
        if not args.skip_logging:
            results['logging'] = bench_logging(tmp, args.log_rate, args.log_seconds,
                                               args.log_models)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
