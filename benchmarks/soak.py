#!/usr/bin/env python3
"""Soak: a day of roll through the in-process suite with logging on; memory and the bag.

The demo's nodes (two roll generators, four instruments, the error estimator recording
into a bag with the rolls) run in one process on simulated time, as fast as the executor
takes them (``gyro-errors demo --duration 86400 --rate 20 --out DIR``, with the progress
replaced by a sampler). Every ``--sample-s`` of roll time the resident memory of the
process (``VmRSS`` of ``/proc/self/status``) is recorded. At the end the bag is read back
with :class:`msgs_util.BagReader` and checked to be complete: every roll sample of both
generators, every instrument output the estimator received, a summary and indexes.

The nodes discover nothing outside the process (``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF``
unless set otherwise), so that a test session or a demo running at the same time on the
machine cannot feed it or be fed by it.

Pass criteria (issue 11): the resident memory after the first hour of roll stays within
10 % of its value at one hour, and the bag is complete. The script prints the samples and
a verdict, and exits 1 if either fails.

Examples
--------
The full day (about 20-40 min on the 2-core machines)::

    python benchmarks/soak.py --out /tmp/soak_bag

A short check (an hour of roll, about 2 min)::

    python benchmarks/soak.py --duration 3600 --out /tmp/soak_bag
"""

import argparse
import json
import os
import shutil
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))


def rss_mb():
    """Resident memory of this process, MB (VmRSS)."""
    with open('/proc/self/status', encoding='ascii') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def run(duration_s, rate_hz, out, sample_s, seed=1, progress=None):
    """Run the suite; returns a dict of the measurements."""
    # one process: no discovery beyond it, so that no other ROS process can join the run
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'OFF')
    import rclpy
    from rclpy.context import Context

    from gyro_nodes.nodes.demo import demo_specs
    from gyro_nodes.nodes.suite import InProcessSuite

    context = Context()
    rclpy.init(context=context, args=[])
    samples = []
    wall0 = time.perf_counter()
    suite = None
    try:
        suite = InProcessSuite(demo_specs(rate_hz, seed, duration_s, False, out=out), context,
                               sim_time=True)
        if not suite.wait_ready(60.0):
            print('warning: the estimator has no theory yet', file=sys.stderr)
        est = suite.estimators[0]
        suite.spin_until(lambda: est.recording_ready, 20.0)
        gens = suite.generators
        next_s = [0.0]

        def tick():
            done = min(g.published for g in gens) / rate_hz
            if done >= next_s[0]:
                samples.append((done, rss_mb(), time.perf_counter() - wall0))
                next_s[0] = done + sample_s
                if progress is not None:
                    print(f'{samples[-1][0]:8.0f} s of roll  RSS {samples[-1][1]:7.1f} MB  '
                          f'wall {samples[-1][2]:7.0f} s', file=progress, flush=True)

        finished = suite.run(on_tick=tick)
        samples.append((min(g.published for g in gens) / rate_hz, rss_mb(),
                        time.perf_counter() - wall0))
        est.publish_now()
        summaries = est.summaries()
        published = {g.get_namespace(): g.published for g in gens}
        est_received = {n: inp.counts['received'] for n, inp in est.inputs.items()}
        levels = {n: (d['level'], d['message']) for n, d in summaries.items()}
    finally:
        if suite is not None:
            suite.close()
        rclpy.try_shutdown(context=context)
    wall = time.perf_counter() - wall0
    return {'finished': finished, 'samples': samples, 'wall_s': wall,
            'published': published, 'estimator_received': est_received, 'levels': levels}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--duration', type=float, default=86400.0, help='roll time, s (86400)')
    p.add_argument('--rate', type=float, default=20.0, help='roll rate, Hz (20)')
    p.add_argument('--sample-s', type=float, default=1800.0,
                   help='roll time between memory samples, s (1800)')
    p.add_argument('--out', default='/tmp/gyro_soak_bag', help='bag directory (replaced)')
    p.add_argument('--no-bag', action='store_true',
                   help='logging off: the nodes alone (the bag is not checked)')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    args = p.parse_args(argv)
    out = None if args.no_bag else args.out
    if out and os.path.exists(out):
        shutil.rmtree(out)
    r = run(args.duration, args.rate, out, args.sample_s, progress=sys.stderr)
    if out is None:
        bag = {'_summary': True, **{f'/{ns}/roll/imu': round(args.duration * args.rate)
                                   for ns in ('rivkin', 'roitenberg')},
               **{f'/{t}': n for t, n in r['estimator_received'].items()}}
    else:
        bag = bag_counts(out)
    expected_roll = int(round(args.duration * args.rate))
    roll_ok = all(bag.get(f'/{ns}/roll/imu', 0) == expected_roll
                  for ns in ('rivkin', 'roitenberg'))
    inputs_ok = all(bag.get(f'/{topic}', 0) == n
                    for topic, n in r['estimator_received'].items())
    bag_ok = bag.get('_summary', False) and roll_ok and inputs_ok
    hour = [s for s in r['samples'] if s[0] >= 3600.0]
    ref = hour[0][1] if hour else float('nan')
    worst = max((abs(s[1] - ref) / ref for s in hour), default=float('nan'))
    mem_ok = bool(hour) and worst <= 0.10
    doc = {'duration_s': args.duration, 'rate_hz': args.rate, 'wall_s': r['wall_s'],
           'speed_x_realtime': args.duration / r['wall_s'], 'finished': r['finished'],
           'rss_mb': [(round(t), round(m, 1)) for t, m, _ in r['samples']],
           'rss_after_1h_mb': ref, 'rss_end_mb': r['samples'][-1][1],
           'rss_worst_rel_change_after_1h': worst, 'memory_flat': mem_ok,
           'bag_topics': {k: v for k, v in bag.items() if k != '_summary'},
           'bag_summary': bag.get('_summary', False), 'bag_complete': bool(bag_ok),
           'levels': r['levels']}
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"{args.duration:.0f} s of roll at {args.rate:g} Hz in {r['wall_s']:.0f} s "
              f"({doc['speed_x_realtime']:.0f} x real time)")
        print('roll s    RSS MB   wall s')
        for t, m, w in r['samples']:
            print(f'{t:8.0f}  {m:7.1f}  {w:7.0f}')
        print(f"RSS after 1 h {ref:.1f} MB, at the end {doc['rss_end_mb']:.1f} MB, worst change "
              f"after 1 h {100 * worst:.1f} % (limit 10 %): "
              f"{'flat' if mem_ok else 'NOT FLAT'}")
        if out is None:
            print('bag: off (--no-bag); messages the nodes received:')
        else:
            print(f"bag {out}: summary {'yes' if doc['bag_summary'] else 'NO'}, "
                  f"roll {'complete' if roll_ok else 'INCOMPLETE'}, inputs "
                  f"{'complete' if inputs_ok else 'INCOMPLETE'}")
        for topic, n in sorted(doc['bag_topics'].items()):
            print(f'  {topic}: {n}')
        for name, (level, msg) in sorted(r['levels'].items()):
            print(f'  {name}: level {level}: {msg}')
    return 0 if mem_ok and bag_ok and r['finished'] else 1


def bag_counts(out):
    """``{topic: messages}`` of the bag and ``'_summary'``: whether it opens as a finished
    bag (summary and indexes) and every chunk decompresses and passes its CRC, with as many
    messages in the chunks as the summary counts."""
    from msgs_util import BagReader

    with BagReader(out) as reader:           # raises BagCorruptError if unfinished
        counts = {t.name: t.count for t in reader.topics()}
        in_chunks = reader.verify()
        counts['_summary'] = in_chunks == reader.message_count
    return counts


if __name__ == '__main__':
    raise SystemExit(main())
