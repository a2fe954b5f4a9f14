#!/usr/bin/env python3
"""Speed of ``gyro-errors report`` on the demo's one-hour bag, beside reading the bag alone.

The bag is the demo's default run (3600 s of roll at 20 Hz on two ships, four instruments:
about 464 000 messages), made once by ``gyro-errors demo --out`` unless ``--bag`` gives one.
Each run is a fresh Python process, as a user runs it, so imports count; its CPU time
(user + system, ``resource.getrusage(RUSAGE_CHILDREN)``) is the figure of merit, the
target being under 10 s of one core; wall time is shown beside it (the machines are
shared). Runs, each the best of ``--rounds``:

1. **baseline, read alone**: ``BagReader.read_raw`` over every message of the bag (the
   bytes of every chunk decompressed and split into messages), in a process that imports
   ``msgs_util`` only;
2. **report**: ``gyro-errors report BAG --out DIR --param-file config/demo.yaml`` (the
   declared rolls; every figure and the page);
3. **report --identify**: the same with both rolls identified (informational: the
   identification is not in the default report of a suite bag).

Examples
--------
::

    python benchmarks/bench_report.py                      # about 3 minutes
    python benchmarks/bench_report.py --bag /tmp/demo_bag --rounds 1 --json report.json
"""

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _procs import child_env as _env

REPO = Path(__file__).resolve().parents[1]
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 101))

READ_ONLY = """
import sys
from msgs_util import BagReader
n = 0
with BagReader(sys.argv[1]) as r:
    for m in r.read_raw():
        n += 1
print(n)
"""


def _timed(cmd):
    """``(cpu_s, wall_s, stdout)`` of a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    run = subprocess.run(cmd, env=_env(), cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if run.returncode != 0:
        raise SystemExit(f'{" ".join(map(str, cmd))} failed:\n{run.stderr[-3000:]}')
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall, run.stdout


def _best(cmd, rounds):
    runs = [_timed(cmd) for _ in range(rounds)]
    return min(runs, key=lambda r: r[0])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--bag', help='a demo bag (default: run the demo for one hour of roll)')
    p.add_argument('--rounds', type=int, default=3)
    p.add_argument('--skip-identify', action='store_true')
    p.add_argument('--json', metavar='PATH', help='also write the results as JSON')
    args = p.parse_args(argv)
    py = sys.executable
    tmp = Path(tempfile.mkdtemp(prefix='bench_report_'))
    try:
        bag = args.bag
        if bag is None:
            bag = tmp / 'demo'
            print('making the demo bag (gyro-errors demo --out, 3600 s of roll) ...',
                  flush=True)
            cpu, wall, _ = _timed([py, '-m', 'gyro_nodes.cli', 'demo', '--out', str(bag)])
            print(f'  demo: {cpu:.1f} s CPU, {wall:.1f} s wall')
        results = {}
        cpu, wall, out = _best([py, '-c', READ_ONLY, str(bag)], args.rounds)
        results['read'] = {'cpu_s': cpu, 'wall_s': wall, 'messages': int(out.split()[-1])}
        report = [py, '-m', 'gyro_nodes.cli', 'report', str(bag), '--out', str(tmp / 'r'),
                  '--param-file', str(REPO / 'config' / 'demo.yaml')]
        cpu, wall, out = _best(report, args.rounds)
        results['report'] = {'cpu_s': cpu, 'wall_s': wall,
                             'figures': int(out.split(' figures')[0].split()[-1])}
        if not args.skip_identify:
            cpu, wall, _ = _best(report + ['--identify'], 1)
            results['report_identify'] = {'cpu_s': cpu, 'wall_s': wall}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    base = results['read']['cpu_s']
    print(f'\nbag: {results["read"]["messages"]} messages (best of {args.rounds} rounds)\n')
    print('| run | CPU (s) | wall (s) | CPU / read alone |')
    print('|---|---|---|---|')
    rows = [('baseline: read the bag alone (read_raw, every message)', 'read'),
            (f'report ({results["report"]["figures"]} figures, page)', 'report'),
            ('report --identify (both rolls identified)', 'report_identify')]
    for label, key in rows:
        if key in results:
            r = results[key]
            print(f'| {label} | {r["cpu_s"]:.2f} | {r["wall_s"]:.2f} | '
                  f'{r["cpu_s"] / base:.2f} |')
    verdict = 'within' if results['report']['cpu_s'] < 10.0 else 'OVER'
    print(f'\nreport: {results["report"]["cpu_s"]:.2f} s of CPU, {verdict} the 10 s target')
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
