"""The benchmarks still run: each at a tiny size, checking its report's keys and sanity.

Not their speed (the machines are shared): what they measure is in docs/benchmarks.md.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_bench_live_runs_and_accounts_for_every_message(tmp_path):
    """benchmarks/bench_live.py, one repeat of 2 s at 200 Hz: both runs, every process's
    CPU, the client's counts and latencies consistent with each other."""
    out = tmp_path / 'live.json'
    cmd = [sys.executable, str(REPO / 'benchmarks' / 'bench_live.py')]
    cmd += ['--rate', '200', '--duration', '2', '--warmup', '1', '--repeat', '1']
    # ROS_DOMAIN_ID and the discovery range come from conftest, through the environment
    proc = subprocess.run(cmd + ['--json', str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert 'extra CPU' in proc.stdout and 'p99 stamp -> client' in proc.stdout
    res = json.loads(out.read_text())
    (a,), (b,) = res['runs_a'], res['runs_b']
    suite = {
        'rivkin/roll_generator',
        'rivkin/gyrotachometer',
        'roitenberg/roll_generator',
        'roitenberg/gyrostabilizer',
        'roitenberg/gyropendulum',
        'roitenberg/gyrocompass',
        'error_estimator',
    }
    assert set(a['process_cores']) == suite
    assert set(b['process_cores']) == suite | {'live_view', 'client'}
    for run in (a, b):
        assert all(v > 0 for v in run['process_cores'].values()), run['process_cores']
        assert math.isclose(
            run['suite_cores'],
            sum(v for k, v in run['process_cores'].items() if k != 'client'),
        )
        assert 1.5 <= run['window_s'] < 4.0
        assert run['roll_samples_per_s'] > 0
    s = res['summary']
    assert math.isclose(
        s['extra_cpu'], (s['suite_cores_b'] - s['suite_cores_a']) / s['suite_cores_a']
    )
    c = b['client']
    ns = b['namespace']
    for topic in (f'/{ns}/rivkin/roll/imu', f'/{ns}/roitenberg/roll/imu'):
        ch = c['per_channel'][topic]
        # on the generator's grid: every stamp between the first and the last received is
        # either received once or counted lost
        assert ch['received'] > 0 and ch['out_of_order'] == 0, ch
        assert ch['received'] + ch['lost'] == ch['expected'], ch
    for group in ('roll_imu', 'instrument_output'):
        q = c[group]
        assert q['n'] > 0
        for name in ('stamp_to_client', 'stamp_to_live_view', 'live_view_to_client'):
            v = q[name]
            # one clock: a message arrives after it was stamped and forwarded, and within
            # the run (a misread stamp would be off by years or by the CDR header's bytes)
            assert 0 <= v['min_ms'] <= v['p50_ms'] <= v['p99_ms'] <= v['max_ms'] < 10_000, v
    # what arrived of what live_view forwarded by its status: known to the messages of five
    # drain periods, received before the status and forwarded after it (bench_live's notes)
    assert c['arrived_of_those'] > 0
    assert c['dropped_after_live_view'] >= -c['dropped_after_live_view_uncertainty']
    assert c['lost_whole_run'] >= 0
