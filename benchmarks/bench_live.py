#!/usr/bin/env python3
"""Cost of watching the suite live: the suite at 1 kHz with and without ``live_view`` (issue 19).

The suite is the one ``gyro-errors demo`` and ``launch/suite.launch.py`` arrange (its
:data:`SUITE`: two roll generators, the four instruments, the error estimator), each node a
process of its own (``python -m``), with the shipped ``config/demo.yaml`` and both roll
generators at ``--rate`` Hz (default 1000), in real time on the wall clock. In each repeat,
in turn:

- **run A**: the suite alone;
- **run B**: the same suite plus a ``live_view`` process (``allowed_topics`` the suite's
  namespace and ``/diagnostics``, as docs/live.md configures it) and one WebSocket client,
  a process of its own (this script with ``--role client``: the ``websockets`` package,
  subprotocol ``foxglove.sdk.v1``), subscribed to every channel the server advertises.

After ``--warmup`` s of streaming (in B: with every channel subscribed), the CPU time
(utime + stime from ``/proc``) of every process is taken over a window of ``--duration`` s.
**Extra CPU** is ``(suite's CPU in B, live_view included) - (suite's CPU in A)`` over the
suite's CPU in A, each per wall second of its window, for every repeat; the summary gives
the quietest repeat's. The client's CPU is reported apart (it is the viewer, not the
suite). On a shared machine that ratio is noisy: the suite's CPU per roll sample moves up
to 2x with whatever else runs (more messages per wake-up on a busy machine: *less* CPU),
so A and B of one repeat can differ by more than the live view costs, and the least CPU
of the repeats is the most disturbed one, not the best. Each run therefore also reports the
other work on the machine (busy time from ``/proc/stat`` less this script's processes:
the quietest repeat is the one whose A and B had the least), and run B ``live_view``'s CPU
against the rest of the suite's in the same window (``live_view_share``, which that load
moves little) and per message forwarded. With ``--paired``, A and B run at the same time
instead (two suites in two namespaces, measured over one window): both then see the same
load, their own included.

**Latency**, from the client's records of the window, for every message whose payload starts
with a ``std_msgs/Header`` (the roll samples, the instrument outputs; the estimator's
records and ``/diagnostics`` are stamped too but published at 1 Hz):

- ``stamp -> client``: the message's arrival at the client (``time.time_ns()`` once
  ``websockets`` has handed the frame over) minus its header stamp. A roll generator
  stamps sample k at ``t0 + k / rate`` from the system clock (ROS time, no sim time) and
  publishes it at the first 1 ms timer tick at or after that time, so this is the whole
  path: publication (up to one tick late), DDS to ``live_view``, the SDK's queue, the
  WebSocket, the client. An instrument output carries the stamp of its roll sample: one
  hop more (the instrument) for those.
- ``stamp -> live_view``: the frame's timestamp (``live_view``'s clock at reception of
  the ROS message, the SDK's ``log_time``) minus the header stamp: publication and DDS.
- ``live_view -> client``: arrival minus the frame's timestamp: ``live_view``'s forwarding,
  the SDK, the WebSocket, the client's decoding.

All three are differences of the one machine's ``CLOCK_REALTIME``. Losses are counted
from the stamps: a message of a stamped channel at the roll rate is on the generator's
grid, so a step of ``m`` grid periods between consecutive stamps received is ``m - 1``
lost messages. Where they were lost: ``live_view``'s ``forwarded`` in a ``/diagnostics``
status stamped after the window, less the messages that reached the client with a frame
timestamp up to that stamp, were dropped after ``live_view`` (the SDK's client queue, which
foxglove-sdk does not report); the rest never reached it (its ROS subscription's history).
The frame timestamp is the message's reception and ``live_view`` forwards what has waited up
to one drain period (``drain_hz``; more when its timer runs late on a busy machine), so the
messages received in the last five drain periods before the status may be forwarded after
it: the count after ``live_view`` is known to that many (printed as ``+-``).

The machine is shared: the load average (``/proc/loadavg``) is recorded with every run.

Examples
--------
::

    python benchmarks/bench_live.py                    # 2 repeats of 30 s: about 4 minutes
    python benchmarks/bench_live.py --duration 60 --repeat 3 --json live.json
    python benchmarks/bench_live.py --paired           # A and B side by side
"""

import argparse
import asyncio
import importlib.util
import json
import math
import os
import re
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _procs import child_env as _env
from _procs import cpu_s as _cpu_s

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 101))

PARAMS = REPO / 'config' / 'demo.yaml'
SUBPROTOCOL = 'foxglove.sdk.v1'
INSTRUMENTS = ('gyrotachometer', 'gyrostabilizer', 'gyropendulum', 'gyrocompass')
TARGET_EXTRA_CPU = 0.15
TARGET_P99_MS = 50.0


def _suite():
    """``(executable, namespace)`` of the suite, from launch/suite.launch.py."""
    spec = importlib.util.spec_from_file_location(
        'suite_launch', REPO / 'launch' / 'suite.launch.py'
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.SUITE


def _busy_s():
    """CPU time of the whole machine that was not idle (``/proc/stat``), s."""
    f = [int(x) for x in Path('/proc/stat').read_text().split('\n', 1)[0].split()[1:]]
    user, nice, system, _idle, _iowait, irq, softirq = f[:7]
    return (user + nice + system + irq + softirq) / os.sysconf('SC_CLK_TCK')


def _loadavg():
    return [float(x) for x in Path('/proc/loadavg').read_text().split()[:3]]


# ------------------------------------------------------------------------------------------
# the client (a process of its own)
# ------------------------------------------------------------------------------------------
_HEADER = re.compile(r'^\s*(std_msgs/)?Header\s+\w+')


def _stamped(channel):
    """Whether a channel's messages start with a ``std_msgs/Header`` (from its schema)."""
    if channel.get('encoding') != 'cdr' or channel.get('schemaEncoding') != 'ros2msg':
        return False
    for line in channel.get('schema', '').splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            return bool(_HEADER.match(line))
    return False


def _client_role(url, out):
    """Subscribe to every channel of ``url``; on a line on stdin, save the records to
    ``out`` (``.npz``: per message its subscription, arrival, frame timestamp, header
    stamp or -1) and exit."""
    from array import array

    import numpy as np
    from websockets.asyncio.client import connect

    frame = struct.Struct('<BIQ').unpack_from  # opcode 0x01, subscription id, timestamp
    stamp = struct.Struct('<iI').unpack_from  # header.stamp after the 4-byte CDR header
    sub, arrival, ts, st = array('i'), array('q'), array('q'), array('q')
    topics, stamped = [], []

    async def receive(ws):
        async for msg in ws:
            if isinstance(msg, bytes):
                t = time.time_ns()
                if msg[0] != 1:
                    continue
                _, sid, t_frame = frame(msg, 0)
                sub.append(sid)
                arrival.append(t)
                ts.append(t_frame)
                if stamped[sid]:
                    s, ns = stamp(msg, 17)
                    st.append(s * 1_000_000_000 + ns)
                else:
                    st.append(-1)
                continue
            m = json.loads(msg)
            if m.get('op') == 'serverInfo':
                print(json.dumps({'server': m.get('name'), 'capabilities': m.get('capabilities')}))
            elif m.get('op') == 'advertise':
                subs = []
                for ch in m['channels']:
                    subs.append({'id': len(topics), 'channelId': ch['id']})
                    topics.append(ch['topic'])
                    stamped.append(_stamped(ch))
                    print(json.dumps({'subscribed': ch['topic'], 'stamped': stamped[-1]}))
                await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
            sys.stdout.flush()

    async def main():
        loop = asyncio.get_running_loop()
        stop = loop.run_in_executor(None, sys.stdin.readline)
        deadline = time.monotonic() + 60
        while True:
            try:
                ws = await connect(
                    url,
                    subprotocols=[SUBPROTOCOL],
                    max_size=None,
                    compression=None,
                    ping_interval=None,
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.2)
        task = asyncio.ensure_future(receive(ws))
        await asyncio.wait([task, stop], return_when=asyncio.FIRST_COMPLETED)
        if task.done():
            task.result()  # the server closed: raise what happened
        task.cancel()
        await ws.close()

    asyncio.run(main())
    np.savez(
        out,
        sub=np.frombuffer(sub, dtype=np.int32),
        arrival=np.frombuffer(arrival, dtype=np.int64),
        ts=np.frombuffer(ts, dtype=np.int64),
        stamp=np.frombuffer(st, dtype=np.int64),
        topics=np.array(topics, dtype=str),
        stamped=np.array(stamped, dtype=bool),
    )
    print(json.dumps({'saved': len(sub)}), flush=True)
    return 0


def _reader(stream, lines):
    """Collect the JSON lines of a child's stdout (a thread)."""
    for line in stream:
        try:
            lines.append(json.loads(line))
        except ValueError:
            lines.append({'text': line.rstrip()})


# ------------------------------------------------------------------------------------------
# a run: the suite, with (B) or without (A) live_view and its client
# ------------------------------------------------------------------------------------------
class _Run:
    """The processes of one run, in namespace ``ns``; fed the ``/diagnostics`` statuses of
    that namespace by :func:`_measure`'s listener."""

    def __init__(self, live, rate_hz, ns, tmp):
        self.live, self.rate_hz, self.ns = live, rate_hz, ns
        self.logs = Path(tmp) / ns
        self.logs.mkdir()
        self.procs, self.suite_keys = {}, []
        self.latest, self.live_stamp = {}, 0
        self.client_lines, self.port = [], None
        self.suite = _suite()
        waiting = {}
        for exe, sub_ns in self.suite:
            if exe in INSTRUMENTS:
                waiting[sub_ns] = waiting.get(sub_ns, 0) + 1
        for exe, sub_ns in self.suite:
            key = f'{sub_ns}/{exe}' if sub_ns else exe
            self.suite_keys.append(key)
            if exe == 'roll_generator':
                self._start(
                    key,
                    ['-m', 'gyro_nodes.nodes.roll_generator', *self._ros(sub_ns)]
                    + ['-p', f'rate_hz:={float(rate_hz)}']
                    + ['-p', f'wait_subscribers:={waiting.get(sub_ns, 0)}'],
                )
            elif exe in INSTRUMENTS:
                self._start(key, ['-m', 'gyro_nodes.nodes.instrument', exe, *self._ros(sub_ns)])
            else:
                self._start(key, ['-m', f'gyro_nodes.nodes.{exe}', *self._ros(sub_ns)])
        if live:
            self._start(
                'live_view',
                ['-m', 'gyro_nodes.nodes.live_view', '--ros-args', '-r', f'__ns:=/{ns}']
                + ['-p', 'port:=0', '-p', f"allowed_topics:=['/{ns}/*', '/diagnostics']"]
                + ['--log-level', 'warn'],
            )
        self.result = {'live_view': live, 'rate_hz': rate_hz, 'namespace': ns}

    def _log(self, key):
        return self.logs / f'{key.replace("/", "_")}.log'

    def _start(self, key, args, **kw):
        log = open(self._log(key), 'w')
        kw.setdefault('stdout', log)
        self.procs[key] = subprocess.Popen([sys.executable, *args], env=_env(), stderr=log, **kw)

    def _ros(self, sub_ns):
        full = f'/{self.ns}/{sub_ns}' if sub_ns else f'/{self.ns}'
        return ['--ros-args', '-r', f'__ns:={full}', '--params-file', str(PARAMS)] + [
            '--log-level',
            'warn',
        ]

    def on_status(self, stamp_ns, status):
        self.latest[status.name] = {kv.key: kv.value for kv in status.values}
        if status.name == f'{self.ns}/live_view':
            self.live_stamp = stamp_ns

    def check_alive(self):
        dead = [k for k, p in self.procs.items() if p.poll() is not None]
        if dead:
            tails = {k: self._log(k).read_text()[-2000:] for k in dead}
            raise RuntimeError(f'exited early: {dead}: {tails}')

    def channels(self):
        """The estimator's channel statuses: {name: received samples}."""
        return {
            k: int(d['samples']) + int(d.get('settling', 0))
            for k, d in self.latest.items()
            if 'samples' in d and 'theory_std' in d
        }

    # -- the steps of _measure: each returns whether the run is ready for the next
    def estimating(self):
        c = self.channels()
        return len(c) == 8 and min(c.values()) >= 1

    def client_started(self):
        if not self.live or 'client' in self.procs:
            return True
        d = self.latest.get(f'{self.ns}/live_view')
        if not d:
            return False
        self.out = self.logs / 'client.npz'
        url = f'ws://127.0.0.1:{int(d["port"])}'
        self._start(
            'client',
            [__file__, '--role', 'client', '--url', url, '--out', str(self.out)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        threading.Thread(
            target=_reader, args=(self.procs['client'].stdout, self.client_lines), daemon=True
        ).start()
        return True

    def subscribed(self):
        if not self.live:
            return True
        got = {m['subscribed'] for m in self.client_lines if 'subscribed' in m}
        need = {f'/{self.ns}/{s}/roll/imu' for s in ('rivkin', 'roitenberg')}
        need |= {f'/{self.ns}/{s}/{e}/output' for e, s in self.suite if e in INSTRUMENTS}
        return need <= got

    def keys(self):
        return self.suite_keys + (['live_view', 'client'] if self.live else [])

    def cpu(self):
        return {k: _cpu_s(self.procs[k].pid) for k in self.keys()}

    def window(self, cpu0, cpu1, c0, c1, wall, w0, w1, other_cores):
        r = self.result
        cores = {k: (cpu1[k] - cpu0[k]) / wall for k in self.keys()}
        r['window_s'] = wall
        r['process_cores'] = cores
        r['suite_cores'] = sum(v for k, v in cores.items() if k != 'client')
        r['other_cores'] = other_cores
        rates = {k: (c1[k] - c0.get(k, 0)) / wall for k in c1}
        r['estimator_samples_per_s'] = rates
        # each estimator channel gets one sample per roll sample of its ship: both ships
        r['roll_samples_per_s'] = 2 * sum(rates.values()) / len(rates)
        r['sustained'] = min(rates.values()) > 0.98 * self.rate_hz
        r['suite_cpu_us_per_roll_sample'] = (  # None: no estimator status in the window
            1e6 * r['suite_cores'] / r['roll_samples_per_s'] if r['roll_samples_per_s'] else None
        )
        r['estimator_rejected_missed'] = {
            k: (int(d['rejected']), int(d.get('missed', 0)))
            for k, d in self.latest.items()
            if 'samples' in d and 'theory_std' in d
        }
        if self.live:  # live_view against the rest of the suite, in the same window
            r['live_view_share'] = cores['live_view'] / (r['suite_cores'] - cores['live_view'])
        self.w0, self.w1 = w0, w1

    def status_after_window(self):
        return not self.live or self.live_stamp >= self.w1

    def finish(self):
        """Stop the client and read its records (after :meth:`status_after_window` and a
        second for what live_view had forwarded to arrive)."""
        import numpy as np

        if not self.live:
            return
        r = self.result
        stamp_t, status = self.live_stamp, dict(self.latest[f'{self.ns}/live_view'])
        r['live_view_status'] = status
        client = self.procs['client']
        client.stdin.write('stop\n')
        client.stdin.flush()
        client.wait(60)
        rec = dict(np.load(self.out))
        r['client'] = c = _analyse(rec, self.w0, self.w1, self.rate_hz)
        c['server'] = next((m for m in self.client_lines if 'server' in m), None)
        # what live_view had forwarded by its status's stamp, against what of it arrived
        c['forwarded_by_live_view'] = int(status['forwarded'])
        c['arrived_of_those'] = int((rec['ts'] <= stamp_t).sum())
        c['dropped_after_live_view'] = c['forwarded_by_live_view'] - c['arrived_of_those']
        # received in the last five drain periods before the status (a timer runs late on a
        # busy machine): forwarded before or after it
        from gyro_nodes.nodes.live_view import SPECS  # its default: the benchmark keeps it

        drain_ns = int(5e9 / next(p.default for p in SPECS if p.name == 'drain_hz'))
        c['dropped_after_live_view_uncertainty'] = int(
            ((rec['ts'] > stamp_t - drain_ns) & (rec['ts'] <= stamp_t)).sum()
        )
        c['lost_whole_run'] = _analyse(rec, 0, stamp_t, self.rate_hz, key='ts')['lost']
        r['live_view_us_per_message'] = 1e6 * r['process_cores']['live_view'] / c['received_per_s']

    def stop(self):
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()


def _measure(specs, rate_hz, duration_s, warmup_s, tmp):
    """Start the runs ``specs`` (``[(live, namespace)]``) at once, measure them over the
    same window, stop them; returns their results."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    runs = []
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    ex = EventsExecutor(context=ctx)
    node = Node('bench_live_listener', context=ctx)
    ex.add_node(node)

    def on_diag(msg):
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        for s in msg.status:
            for run in runs:
                if s.hardware_id.startswith(f'/{run.ns}/'):
                    run.on_status(stamp, s)

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)

    def spin_until(step, limit_s):
        end = time.monotonic() + limit_s
        while not all(step(run) for run in runs):
            if time.monotonic() > end:
                raise RuntimeError(f'{step.__name__}: not after {limit_s} s')
            ex.spin_once(timeout_sec=0.05)
            for run in runs:
                run.check_alive()

    try:
        for live, ns in specs:
            runs.append(_Run(live, rate_hz, ns, tmp))
        spin_until(_Run.estimating, 120.0)
        spin_until(_Run.client_started, 30.0)
        spin_until(_Run.subscribed, 60.0)
        start = [run.channels() for run in runs]
        spin_until(
            lambda run: (
                min(run.channels().values()) - min(start[runs.index(run)].values())
                >= rate_hz * warmup_s
            ),
            120.0,
        )
        load = _loadavg()
        cpu0 = [run.cpu() for run in runs]
        me0, busy0 = _cpu_s(os.getpid()), _busy_s()
        c0, t0, w0 = [run.channels() for run in runs], time.monotonic(), time.time_ns()
        spin_until(lambda run: time.monotonic() - t0 >= duration_s, duration_s + 1)
        cpu1 = [run.cpu() for run in runs]
        me1, busy1 = _cpu_s(os.getpid()), _busy_s()
        c1, t1, w1 = [run.channels() for run in runs], time.monotonic(), time.time_ns()
        wall = t1 - t0
        mine = sum(sum(b.values()) - sum(a.values()) for a, b in zip(cpu0, cpu1))
        # what else ran on the machine meanwhile (the other agents' work)
        other = max(0.0, (busy1 - busy0 - mine - (me1 - me0)) / wall)
        for i, run in enumerate(runs):
            run.result['load_before'] = load
            run.result['bench_cores'] = (me1 - me0) / wall
            run.window(cpu0[i], cpu1[i], c0[i], c1[i], wall, w0, w1, other)
        spin_until(_Run.status_after_window, 5.0)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        for run in runs:
            run.finish()
    finally:
        for run in runs:
            run.stop()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return [run.result for run in runs]


def _analyse(rec, w0, w1, rate_hz, key='arrival'):
    """Counts, losses and latencies of the client's records whose ``key`` time (arrival, or
    ``ts``: live_view's reception) is in [w0, w1]."""
    import numpy as np

    inside = (rec[key] >= w0) & (rec[key] <= w1)
    window_s = (w1 - w0) * 1e-9
    period_ns = 1e9 / rate_hz
    per_channel = {}
    groups = {'roll_imu': [], 'instrument_output': [], 'all_stamped_rate': []}
    for sid, topic in enumerate(rec['topics']):
        sel = inside & (rec['sub'] == sid)
        n = int(sel.sum())
        entry = {'received': n, 'per_s': n / window_s}
        if rec['stamped'][sid] and n > 1:
            stamp = rec['stamp'][sel]
            steps = np.diff(stamp)
            if np.median(steps) < 1.5 * period_ns:  # a channel at the roll rate
                grid = np.rint(steps / period_ns).astype(np.int64)
                entry['expected'] = int(np.rint((stamp.max() - stamp.min()) / period_ns)) + 1
                entry['lost'] = int(np.maximum(grid - 1, 0).sum())
                entry['out_of_order'] = int((steps <= 0).sum())
                lat = np.stack(
                    [
                        rec['arrival'][sel] - stamp,
                        rec['ts'][sel] - stamp,
                        rec['arrival'][sel] - rec['ts'][sel],
                    ]
                )
                entry.update(_quantiles(lat))
                groups['all_stamped_rate'].append(lat)
                if str(topic).endswith('/roll/imu'):
                    groups['roll_imu'].append(lat)
                elif str(topic).endswith('/output'):
                    groups['instrument_output'].append(lat)
        per_channel[str(topic)] = entry
    out = {
        'window_s': window_s,
        'channels': len(rec['topics']),
        'received': int(inside.sum()),
        'received_per_s': float(inside.sum()) / window_s,
        'per_channel': per_channel,
    }
    for g, lats in groups.items():
        if lats:
            out[g] = _quantiles(np.concatenate(lats, axis=1))
    rate = [e for e in per_channel.values() if 'lost' in e]
    out['lost'] = sum(e['lost'] for e in rate)
    out['expected'] = sum(e['expected'] for e in rate)
    out['out_of_order'] = sum(e['out_of_order'] for e in rate)
    return out


_INTERVALS = ('stamp_to_client', 'stamp_to_live_view', 'live_view_to_client')


def _quantiles(lat):
    import numpy as np

    ms = lat * 1e-6
    out = {'n': int(ms.shape[1])}
    for name, row in zip(_INTERVALS, ms):
        out[name] = {
            'p50_ms': float(np.percentile(row, 50)),
            'p99_ms': float(np.percentile(row, 99)),
            'max_ms': float(row.max()),
            'min_ms': float(row.min()),
        }
    return out


# ------------------------------------------------------------------------------------------
def _pct(x):
    return '' if x is None else f'{100 * x:6.1f}%'


def _num(x):
    return '-' if x is None else f'{x:7.0f}'


def _table(res):
    a, b = res['runs_a'], res['runs_b']
    runs = [r for pair in zip(a, b) for r in pair]
    names = [f'{"B" if r["live_view"] else "A"}{i // 2 + 1}' for i, r in enumerate(runs)]
    print(f'\nsuite at {res["rate_hz"]:g} Hz roll, windows of {res["duration_s"]:g} s')
    print(f'{"CPU, share of a core":30s} ' + ' '.join(f'{n:>7s}' for n in names))
    for k in b[0]['process_cores']:
        print(f'{k:30s} ' + ' '.join(f'{_pct(r["process_cores"].get(k)):>7s}' for r in runs))
    rows = (
        ('suite (live_view included)', lambda r: _pct(r['suite_cores'])),
        ('this script', lambda r: _pct(r['bench_cores'])),
        ('other work on the machine', lambda r: _pct(r['other_cores'])),
        ('roll samples per s', lambda r: f'{r["roll_samples_per_s"]:7.0f}'),
        ('suite CPU us per roll sample', lambda r: _num(r['suite_cpu_us_per_roll_sample'])),
        ('sustained', lambda r: f'{"yes" if r["sustained"] else "no":>7s}'),
        ('load average (1 min) before', lambda r: f'{r["load_before"][0]:7.2f}'),
    )
    for label, cell in rows:
        print(f'{label:30s} ' + ' '.join(f'{cell(r):>7s}' for r in runs))
    s = res['summary']
    print(
        '\nextra CPU, (B - A) / A, per repeat: '
        + ', '.join(f'{100 * x:.1f} %' for x in s['extra_cpu_per_repeat'])
        + f' (target < {100 * TARGET_EXTRA_CPU:.0f} %); the quietest repeat '
        f'({s["quietest_repeat"]}, other work {s["other_cores"]:.2f} cores): '
        f'{100 * s["extra_cpu"]:.1f} % per wall second, '
        f'{_pct(s["extra_cpu_per_sample"]).strip() or "-"} per roll sample'
    )
    print(
        'live_view against the rest of the suite in the same window: '
        + ', '.join(f'{100 * x:.1f} %' for x in s['live_view_share_per_repeat'])
        + '; its CPU per message forwarded: '
        + ', '.join(f'{x:.1f} us' for x in s['live_view_us_per_message_per_repeat'])
    )
    for i, rb in enumerate(b):
        c = rb['client']
        print(
            f'B{i + 1}: {c["received"]} messages ({c["received_per_s"]:.0f}/s) on '
            f'{c["channels"]} channels; of the 1 kHz ones {c["lost"]} lost of '
            f'{c["expected"]}, {c["out_of_order"]} out of order; whole run: {c["lost_whole_run"]} '
            f'lost, {c["dropped_after_live_view"]} +- '
            f'{c["dropped_after_live_view_uncertainty"]} of them after live_view'
        )
        for g in ('roll_imu', 'instrument_output'):
            if g not in c:
                continue
            q = c[g]
            print(f'  {g} (n {q["n"]}), ms p50 / p99 / max:')
            for name in _INTERVALS:
                v = q[name]
                print(f'    {name:22s} {v["p50_ms"]:8.2f} {v["p99_ms"]:8.2f} {v["max_ms"]:8.1f}')
    print(
        f'p99 stamp -> client of the roll samples: best {s["p99_ms_best"]:.2f} ms, worst '
        f'{s["p99_ms_worst"]:.2f} ms (target < {TARGET_P99_MS:g} ms)'
    )
    print(
        f'quietest repeat: extra CPU {"met" if s["meets_cpu_target"] else "NOT met"}, '
        f'p99 {"met" if s["meets_latency_target"] else "NOT met"}'
        + ('' if s['sustained'] else ' (the suite did not keep up in that repeat)')
    )


def _summary(res):
    """The figures of the quietest repeat (least other work in its A and B windows), and
    every repeat's. Not the least CPU: on a busy machine the suite takes *less* CPU per
    message (more messages per wake-up), so the least CPU is the most disturbed run."""
    pairs = list(zip(res['runs_a'], res['runs_b']))
    extra = [(b['suite_cores'] - a['suite_cores']) / a['suite_cores'] for a, b in pairs]
    per_sample = [
        (b['suite_cpu_us_per_roll_sample'] - a['suite_cpu_us_per_roll_sample'])
        / a['suite_cpu_us_per_roll_sample']
        if a['suite_cpu_us_per_roll_sample'] and b['suite_cpu_us_per_roll_sample']
        else None
        for a, b in pairs
    ]
    p99 = [
        r['client']['roll_imu']['stamp_to_client']['p99_ms'] if 'roll_imu' in r['client'] else None
        for r in res['runs_b']
    ]
    p99_known = [x for x in p99 if x is not None] or [math.nan]
    other = [max(a['other_cores'], b['other_cores']) for a, b in pairs]
    q = other.index(min(other))
    a, b = pairs[q]
    s = {
        'quietest_repeat': q + 1,
        'other_cores': other[q],
        'suite_cores_a': a['suite_cores'],
        'suite_cores_b': b['suite_cores'],
        'live_view_cores': b['process_cores']['live_view'],
        'client_cores': b['process_cores']['client'],
        'extra_cpu': extra[q],
        'extra_cpu_per_sample': per_sample[q],
        'live_view_share': b['live_view_share'],
        'p99_ms': p99[q],
        'sustained': a['sustained'] and b['sustained'],
        'other_cores_per_repeat': other,
        'extra_cpu_per_repeat': extra,
        'extra_cpu_per_sample_per_repeat': per_sample,
        'live_view_share_per_repeat': [r['live_view_share'] for r in res['runs_b']],
        'live_view_us_per_message_per_repeat': [
            r['live_view_us_per_message'] for r in res['runs_b']
        ],
        'p99_ms_per_repeat': p99,
        'p99_ms_best': min(p99_known),
        'p99_ms_worst': max(p99_known),
        'lost': sum(r['client']['lost'] for r in res['runs_b']),
        'expected': sum(r['client']['expected'] for r in res['runs_b']),
        'all_sustained': all(r['sustained'] for r in res['runs_a'] + res['runs_b']),
    }
    s['meets_cpu_target'] = s['extra_cpu'] < TARGET_EXTRA_CPU
    s['meets_latency_target'] = s['p99_ms'] is not None and s['p99_ms'] < TARGET_P99_MS
    return s


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rate', type=float, default=1000.0, help='roll rate of both generators, Hz')
    p.add_argument('--duration', type=float, default=30.0, help='seconds of each measured window')
    p.add_argument('--warmup', type=float, default=3.0, help='seconds of streaming before it')
    p.add_argument('--repeat', type=int, default=2, help='pairs of runs A, B (best is kept)')
    p.add_argument(
        '--paired',
        action='store_true',
        help='run A and B at the same time (two suites: the same load on both)',
    )
    p.add_argument('--json', help='write the results to this file')
    p.add_argument('--role', choices=['client'], help=argparse.SUPPRESS)
    p.add_argument('--url', help=argparse.SUPPRESS)
    p.add_argument('--out', help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == 'client':
        return _client_role(args.url, args.out)
    res = {
        'cpus': os.cpu_count(),
        'python': sys.version.split()[0],
        'rate_hz': args.rate,
        'duration_s': args.duration,
        'paired': args.paired,
        'runs_a': [],
        'runs_b': [],
    }
    with tempfile.TemporaryDirectory(prefix='bench-live-') as tmp:
        for i in range(args.repeat):
            specs = [(live, f'bench_live_{os.getpid()}_{i}{"ab"[live]}') for live in (0, 1)]
            if args.paired:
                pair = _measure(specs, args.rate, args.duration, args.warmup, tmp)
            else:
                pair = [
                    _measure([s], args.rate, args.duration, args.warmup, tmp)[0] for s in specs
                ]
            for r, key in zip(pair, ('runs_a', 'runs_b')):
                res[key].append(r)
                print(
                    f'run {key[-1].upper()}{i + 1}: suite {r["suite_cores"]:.3f} cores, other '
                    f'work {r["other_cores"]:.2f} cores',
                    flush=True,
                )
    res['summary'] = _summary(res)
    _table(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
