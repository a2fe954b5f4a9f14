#!/usr/bin/env python3
"""Soak: days of roll through the in-process suite with logging and splitting on.

One ship in one process (``roll_generator`` as a driver, faster than real time, the
``gyrostabilizer``, the ``error_estimator`` on ``/clock`` recording its input, the roll, its
statistics and ``/diagnostics`` into a bag split every ``--split-h`` hours of log time),
run twice in the same session, as two processes at the same time: once with splitting, once
into one file. It reports

- resident memory (VmRSS) at every hour of roll of the split run, and its spread after the
  first hour (max / min - 1; the target is within 10 %);
- that every file of the split bag opens alone (``BagReader`` on the file, every chunk
  decompressed and CRC-checked) and that ``rosbags`` reads the split bag as one, with the
  counts of ``metadata.yaml``;
- that the estimator's final statistics are the same in both runs, key by key (they do not
  depend on the bag: any difference is a bug).

Not part of the test suite (7 days at 10 Hz is 6 million samples: tens of minutes on a
shared machine). Run::

    python benchmarks/soak_bags.py                    # 7 days at 10 Hz
    python benchmarks/soak_bags.py --days 1 --json soak.json
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 101))

ROLL = {'form': 'angle', 'variance': 0.03, 'mu': 0.1, 'nu': 0.8, 'lam': math.nan}


def _rss_mb():
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024
    return math.nan


def run_one(days, rate_hz, split_h, bag, seed):
    """One run in this process; returns a dict (RSS per hour, summaries, counts)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from gyro_nodes.nodes.suite import InProcessSuite, NodeSpec

    duration_s = days * 86400.0
    record = {
        'bag_path': str(bag),
        'bag_extra_topics': ['roll/imu:sensor_msgs/msg/Imu'],
        'bag_fsync': False,
    }
    if split_h:
        record['bag_max_duration_s'] = split_h * 3600.0
    specs = [
        NodeSpec(
            'roll_generator',
            params={
                **ROLL,
                'rate_hz': float(rate_hz),
                'realtime': False,
                'duration_s': duration_s,
                'seed': int(seed),
                'publish_clock': True,
                'clock_hz': 10.0,
            },
        ),
        NodeSpec('gyrostabilizer'),
        NodeSpec(
            'error_estimator',
            params={
                'inputs': ['gyrostabilizer/output'],
                'publish_hz': 1.0,
                'window_s': 600.0,
                'use_sim_time': True,
                **record,
            },
        ),
    ]
    context = Context()
    rclpy.init(context=context, args=[], signal_handler_options=SignalHandlerOptions.NO)
    rss = []
    wall0 = time.monotonic()
    try:
        suite = InProcessSuite(specs, context, sim_time=True)
        suite.wait_ready(60.0)
        est = suite.estimators[0]
        suite.spin_until(lambda: est.recording_ready, 30.0)
        gen = suite.generators[0]
        per_hour = int(round(3600 * rate_hz))

        def tick():
            hour = gen.published // per_hour
            while len(rss) <= hour:
                rss.append(_rss_mb())

        suite.run(on_tick=tick)
        est.publish_now()
        summaries = est.summaries()
        status = dict(est._bag.status()[4])
        suite.close()
    finally:
        rclpy.try_shutdown(context=context)
    return {
        'wall_s': time.monotonic() - wall0,
        'samples': gen.published,
        'rss_mb_per_hour': rss,
        'summaries': summaries,
        'bag': status,
    }


def check_bag(bag):
    """Every file alone, the bag as one (ours and rosbags), against metadata.yaml."""
    from rosbags.rosbag2 import Reader as RosbagsReader

    from msgs_util import BagReader, read_metadata_yaml

    meta = read_metadata_yaml(bag)
    per_file = {}
    for entry in meta['files']:
        with BagReader(Path(bag) / entry['path']) as r:
            n = r.verify()
            per_file[entry['path']] = n
            assert n == entry['message_count'], (entry, n)
    with RosbagsReader(bag) as r:
        rosbags_count = sum(1 for _ in r.messages())
    return {
        'files': len(per_file),
        'messages': sum(per_file.values()),
        'metadata_message_count': meta['message_count'],
        'rosbags_messages': rosbags_count,
        'bytes': sum((Path(bag) / f).stat().st_size for f in per_file),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--days', type=float, default=7.0)
    p.add_argument('--rate', type=float, default=10.0)
    p.add_argument('--split-h', type=float, default=6.0, help='file span of the split run, h')
    p.add_argument('--seed', type=int, default=3)
    p.add_argument('--json', metavar='FILE')
    p.add_argument('--child', nargs=2, metavar=('BAG', 'OUT'), help=argparse.SUPPRESS)
    p.add_argument('--no-split', action='store_true', help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        bag, out = args.child
        res = run_one(args.days, args.rate, 0 if args.no_split else args.split_h, bag, args.seed)
        Path(out).write_text(json.dumps(res, default=str))
        return 0
    with tempfile.TemporaryDirectory(prefix='soak_') as tmp:
        tmp = Path(tmp)
        procs = []
        base = int(os.environ['ROS_DOMAIN_ID'])
        for k, (name, extra) in enumerate((('split', []), ('single', ['--no-split']))):
            cmd = [
                sys.executable,
                __file__,
                '--days',
                str(args.days),
                '--rate',
                str(args.rate),
                '--split-h',
                str(args.split_h),
                '--seed',
                str(args.seed),
                '--child',
                str(tmp / name),
                str(tmp / f'{name}.json'),
                *extra,
            ]
            # a domain of its own for each run (the two suites use the same topic names, /clock
            # among them): give the benchmark a ROS_DOMAIN_ID no other session uses, and the next
            env = {**os.environ, 'ROS_DOMAIN_ID': str((base + k) % 233)}
            procs.append((name, subprocess.Popen(cmd, env=env)))
        for name, proc in procs:
            if proc.wait() != 0:
                print(f'{name} run failed: exit code {proc.returncode}', file=sys.stderr)
                return 1
        split = json.loads((tmp / 'split.json').read_text())
        single = json.loads((tmp / 'single.json').read_text())
        checks = {'split': check_bag(tmp / 'split'), 'single': check_bag(tmp / 'single')}
    rss = split['rss_mb_per_hour']
    after = rss[1:] or rss
    spread = max(after) / min(after) - 1
    same = split['summaries'] == single['summaries']
    differing = sorted(
        f'{n}.{k}'
        for n, d in split['summaries'].items()
        for k, v in d.items()
        if single['summaries'].get(n, {}).get(k) != v
        and not (isinstance(v, float) and math.isnan(v))
    )
    doc = {
        'days': args.days,
        'rate_hz': args.rate,
        'samples': split['samples'],
        'wall_s': {'split': split['wall_s'], 'single': single['wall_s']},
        'speed_x_real_time': args.days * 86400 / split['wall_s'],
        'rss_mb_first_hour': rss[0] if rss else None,
        'rss_mb_after_first_hour': {'min': min(after), 'max': max(after), 'last': rss[-1]},
        'rss_spread_after_first_hour': spread,
        'bags': checks,
        'statistics_equal': same or not differing,
        'differing_keys': differing,
    }
    print(json.dumps(doc, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps({**doc, 'rss_mb_per_hour': rss}, indent=1))
    ok = (
        spread <= 0.10
        and not differing
        and checks['split']['files'] > 1
        and checks['split']['messages']
        == checks['split']['metadata_message_count']
        == checks['split']['rosbags_messages']
    )
    return 0 if ok else 1


if __name__ == '__main__':
    raise SystemExit(main())
