#!/usr/bin/env python3
"""Speed of the motion-sensor reader and of the ``motion_sensor`` node (issue 18, item 8).

1. **reader against the library**: a generated Seapath logger file (``<ISO 8601 stamp>
   <sentence>`` lines; at 10 Hz a cycle of ``$INZDA``, ``$PSXN,20``, ``$PSXN,23``,
   ``$PSXN,24``, ``$INHDT``: 24 h are 4.32 M lines) read by
   :class:`gyro_nodes.sensors.reader.MotionReader` (stamps, checksums, fields checked,
   REP-103 conversion, cycle assembly, counters) against the chosen library's own bare
   loop over the same lines (``pynmea2.parse(sentence, check=True)`` after splitting the
   stamp off): the ratio of the two CPU times, target 1.5. Best of ``--repeat`` runs of
   each, taken in turn (the machine is shared). ``--hours 24`` is the issue's 24 h log
   (2.1 GB of memory at the peak, for the lines and one import; 6 minutes with the node's
   run); the default is 1 h (180 000 lines).
   Then **the whole import** (:func:`gyro_nodes.offline.nmea_log.import_logs`: the file
   read, the reader, the Imu values, the bag written) against the bare parse loop over the
   same file (the issue's target: within 1.5x).
2. **the node at 100 Hz**: ``motion_sensor`` as its own process on a UDP port of
   127.0.0.1, fed a 100 Hz Seapath stream (a datagram of ``$PSXN,23`` + ``$PSXN,24`` every
   10 ms, ``$INZDA``, ``$PSXN,20``, ``$INHDT`` once a second) for ``--duration`` s, with a
   subscriber on ``roll/imu`` here; the node's CPU time (from /proc) per sentence, and per
   second idle (no input) for the same duration.

Examples
--------
::

    python benchmarks/bench_nmea.py                  # about a minute
    python benchmarks/bench_nmea.py --hours 24 --json nmea.json
"""

import argparse
import functools
import json
import operator
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

from _procs import cpu_s as _cpu_s

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 101))

_DEG = 3.141592653589793 / 180.0


def nmea(body):
    cs = functools.reduce(operator.xor, map(ord, body), 0)
    return f'${body}*{cs:02X}'


def seapath_lines(hours, rate_hz=10.0, seed=18):
    """Logger lines of a generated Seapath at ``rate_hz``: a roll of 0.6 deg std at a 12 s
    period, pitch, a heading near 218 deg (the shared log's ship)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    n = int(round(hours * 3600 * rate_hz))
    t = np.arange(n) / rate_hz
    phase = rng.uniform(0, 2 * np.pi, 3)
    roll = 0.85 * np.sin(2 * np.pi * t / 12.0 + phase[0]) + rng.normal(0, 0.05, n)
    pitch = 0.3 * np.sin(2 * np.pi * t / 7.0 + phase[1])
    heading = (218.0 + 0.5 * np.sin(2 * np.pi * t / 60.0 + phase[2])) % 360.0
    rr = np.gradient(roll, t)
    pr = np.gradient(pitch, t)
    t0 = 1406851200  # 2014-08-01T00:00:00Z
    out = []
    for k in range(n):
        ms = int(round(t[k] * 1000))
        sec, ms_of_sec = t0 + ms // 1000, ms % 1000
        day = time.gmtime(sec)
        hms = f'{day.tm_hour:02d}{day.tm_min:02d}{day.tm_sec:02d}'
        base = time.strftime('%Y-%m-%dT%H:%M:%S', day)
        # received 50 and 60 ms after the cycle's time (within its second: 10 Hz steps)
        s1 = f'{base}.{ms_of_sec * 1000 + 50_000:06d}Z'
        s2 = f'{base}.{ms_of_sec * 1000 + 60_000:06d}Z'
        frac = ms_of_sec * 1000
        out.append(f'{s1} ' + nmea(f'INZDA,{hms}.{frac // 10_000:02d},01,08,2014,,'))
        out.append(f'{s2} ' + nmea('PSXN,20,0,0,0,0'))
        out.append(f'{s2} ' + nmea(f'PSXN,23,{roll[k]:.2f},{pitch[k]:.2f},{heading[k]:.2f},0.1'))
        out.append(f'{s2} ' + nmea(f'PSXN,24,{rr[k]:.2f},{pr[k]:.2f},0.00,0.00'))
        out.append(f'{s2} ' + nmea(f'INHDT,{heading[k]:.2f},T'))
    return out


def _interleaved(cpu, bare, other, repeat):
    """Best CPU times of ``bare`` and ``other``, run in turn (bare, other, bare, ...): on a
    shared machine both see the same spells of load, which best-of runs of one then the
    other do not."""
    times = [(cpu(bare), cpu(other)) for _ in range(repeat)]
    return min(t[0] for t in times), min(t[1] for t in times)


def bench_reader(lines, repeat):
    import pynmea2

    from gyro_nodes.sensors.reader import MotionReader

    def bare():
        parse = pynmea2.parse
        for line in lines:
            parse(line.partition(' ')[2], check=True)

    def reader():
        r = MotionReader()
        feed = r.feed_logger_line
        n = 0
        for line in lines:
            n += len(feed(line))
        n += len(r.flush())
        assert r.counts.balanced() and r.counts.rejected == 0, r.counts.as_dict()
        return n

    def cpu(fn):
        t = time.process_time()
        fn()
        return time.process_time() - t

    bare_s, reader_s = _interleaved(cpu, bare, reader, repeat)
    return {
        'lines': len(lines),
        'bare_parse_s': bare_s,
        'reader_s': reader_s,
        'bare_us_per_line': bare_s / len(lines) * 1e6,
        'reader_us_per_line': reader_s / len(lines) * 1e6,
        'ratio': reader_s / bare_s,
    }


def bench_import(lines, repeat):
    """The whole ``gyro-errors import`` (read the logger file, the reader, the Imu values,
    the bag written) against the bare parse loop over the same file's lines."""
    import tempfile

    import pynmea2

    from gyro_nodes.offline.nmea_log import import_logs

    with tempfile.TemporaryDirectory(prefix='bench-nmea-') as tmp:
        path = Path(tmp) / 'seapath.log'
        path.write_text('\n'.join(lines) + '\n')

        def bare():
            parse = pynmea2.parse
            with open(path, encoding='ascii') as f:
                for line in f:
                    parse(line.rstrip('\n').partition(' ')[2], check=True)

        def whole(k=[0]):
            k[0] += 1
            log, written = import_logs([path], Path(tmp) / f'bag{k[0]}')
            assert written['/roll/imu'] == len(lines) // 5, written

        def cpu(fn):
            t = time.process_time()
            fn()
            return time.process_time() - t

        bare_s, import_s = _interleaved(cpu, bare, whole, repeat)
        size = path.stat().st_size
    return {
        'lines': len(lines),
        'file_bytes': size,
        'bare_parse_s': bare_s,
        'import_s': import_s,
        'bare_us_per_line': bare_s / len(lines) * 1e6,
        'import_us_per_line': import_s / len(lines) * 1e6,
        'ratio': import_s / bare_s,
    }



def bench_node(duration_s, rate_hz=100.0):
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import Imu

    from gyro_nodes.nodes._common import QOS_DATA, default_executor

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'gyro_nodes.nodes.motion_sensor',
            '--ros-args',
            '-p',
            f'source:=udp://127.0.0.1:{port}',
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    rclpy.init()
    node = Node('bench_nmea_tap')
    got = []
    node.create_subscription(Imu, 'roll/imu', lambda m: got.append(1), QOS_DATA)
    ex = default_executor()
    ex.add_node(node)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        deadline = time.monotonic() + 30
        # wait for discovery: the node's publisher matched to our subscription
        while node.count_publishers('roll/imu') < 1 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        time.sleep(2.0)  # the node's start-up CPU settles
        c0 = _cpu_s(proc.pid)
        t0 = time.monotonic()
        while time.monotonic() - t0 < duration_s:
            ex.spin_once(timeout_sec=0.05)
        idle_s = _cpu_s(proc.pid) - c0
        sentences = 0
        step = 1.0 / rate_hz
        c0 = _cpu_s(proc.pid)
        t0 = time.monotonic()
        k = 0
        while k < int(duration_s * rate_hz):
            due = t0 + k * step
            while time.monotonic() < due:
                ex.spin_once(timeout_sec=max(0.0, min(0.002, due - time.monotonic())))
            lines = [
                nmea(f'PSXN,23,{0.01 * (k % 100):.2f},0.10,218.00,0.1'),
                nmea('PSXN,24,0.10,0.00,0.00,0.00'),
            ]
            if k % int(rate_hz) == 0:
                sec = k // int(rate_hz)
                lines = [
                    nmea(f'INZDA,0000{sec // 60 % 60:02d}.{sec % 60:02d},01,08,2014,,'),
                    nmea('PSXN,20,0,0,0,0'),
                    nmea('INHDT,218.00,T'),
                ] + lines
            tx.sendto('\r\n'.join(lines).encode('ascii'), ('127.0.0.1', port))
            sentences += len(lines)
            k += 1
        end = time.monotonic() + 2.0
        while len(got) < k and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        busy_s = _cpu_s(proc.pid) - c0
        wall_s = time.monotonic() - t0
    finally:
        tx.close()
        proc.terminate()
        proc.wait(10)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return {
        'rate_hz': rate_hz,
        'sentences': sentences,
        'attitudes_sent': k,
        'attitudes_received': len(got),
        'node_cpu_s': busy_s,
        'wall_s': wall_s,
        'node_cpu_us_per_sentence': busy_s / sentences * 1e6,
        'node_cpu_fraction': busy_s / wall_s,
        'idle_cpu_fraction': idle_s / duration_s,
        'node_cpu_us_per_sentence_above_idle': (busy_s - idle_s * wall_s / duration_s)
        / sentences
        * 1e6,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--hours', type=float, default=1.0, help='hours of 10 Hz log (24: 4.3 M lines)')
    p.add_argument('--repeat', type=int, default=3, help='runs of each loop (best is kept)')
    p.add_argument('--duration', type=float, default=10.0, help='seconds of the 100 Hz node run')
    p.add_argument('--no-node', action='store_true', help='the reader only')
    p.add_argument('--json', help='write the results to this file')
    a = p.parse_args(argv)
    t = time.perf_counter()
    lines = seapath_lines(a.hours)
    print(f'{len(lines)} lines generated in {time.perf_counter() - t:.1f} s')
    res = {'reader': bench_reader(lines, a.repeat)}
    r = res['reader']
    print(
        f'reader {r["reader_us_per_line"]:.2f} us/line, bare pynmea2.parse '
        f'{r["bare_us_per_line"]:.2f} us/line: ratio {r["ratio"]:.2f}'
    )
    res['import'] = r = bench_import(lines, a.repeat)
    del lines
    print(
        f'import (file to bag) {r["import_us_per_line"]:.2f} us/line, bare parse of the '
        f'file {r["bare_us_per_line"]:.2f} us/line: ratio {r["ratio"]:.2f} (target 1.5); '
        f'{r["import_s"]:.1f} s for {r["lines"]} lines'
    )
    if not a.no_node:
        res['node'] = n = bench_node(a.duration)
        print(
            f'node at {n["rate_hz"]:.0f} Hz: {n["node_cpu_us_per_sentence"]:.0f} us CPU per '
            f'sentence ({n["node_cpu_fraction"] * 100:.1f} % of a core; idle '
            f'{n["idle_cpu_fraction"] * 100:.1f} %; '
            f'{n["node_cpu_us_per_sentence_above_idle"]:.0f} us/sentence above idle), '
            f'{n["attitudes_received"]}/{n["attitudes_sent"]} attitudes received'
        )
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
