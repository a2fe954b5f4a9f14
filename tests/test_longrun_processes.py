"""Long runs left alone: clean stops at random moments, restart after SIGKILL, split live bags.

``gyro-errors demo --out`` and an ``error_estimator`` process are stopped with SIGTERM and
SIGINT at 10 seeded random moments each (the signals alternate): every bag opens without
recovery, every chunk checks, and ``metadata.yaml`` agrees. An estimator killed with SIGKILL
and started again with the same ``bag_path`` (a ``{time}`` pattern) records at once into a
new bag. Short runs: the whole module takes about a minute and a half.
"""

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ros_helpers import REPO, process_env, start_process, stop_processes

NS = 1_000_000_000
MOMENTS = 10


def _bag_ready(path, messages=1):
    """Whether the bag at ``path`` has a metadata.yaml counting at least ``messages``."""
    from msgs_util import read_metadata_yaml

    try:
        meta = read_metadata_yaml(path)
    except Exception:  # noqa: BLE001 - being replaced right now
        return False
    return meta is not None and meta['message_count'] >= messages


def _topic_count(path, topic):
    """Messages of ``topic`` in metadata.yaml of the bag at ``path`` (0 if not there yet)."""
    from msgs_util import read_metadata_yaml

    try:
        meta = read_metadata_yaml(path) or {}
    except Exception:  # noqa: BLE001 - being replaced right now
        return 0
    for t in meta.get('topics_with_message_count') or []:
        if t['topic_metadata']['name'] == topic:
            return t['message_count']
    return 0


def _wait(predicate, timeout_s, proc):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        if proc.poll() is not None:
            return predicate()
        time.sleep(0.05)
    return False


def _opens_complete(path):
    """The bag opens without recovery, every chunk checks, metadata.yaml agrees; returns
    the messages per topic."""
    from msgs_util import BagReader, read_metadata_yaml

    with BagReader(path) as r:
        counts = {t.name: t.count for t in r.topics()}
        assert r.verify() == sum(counts.values())
    assert read_metadata_yaml(path)['message_count'] == sum(counts.values())
    return counts


@pytest.mark.slow
def test_demo_out_stops_cleanly_at_random_moments(tmp_path):
    rng = np.random.default_rng(12)
    results = []
    for k in range(MOMENTS):
        sig = (signal.SIGTERM, signal.SIGINT)[k % 2]
        out = tmp_path / f'demo_{k}'
        log = open(tmp_path / f'demo_{k}.log', 'w')
        proc = subprocess.Popen(
            [
                sys.executable,
                '-m',
                'gyro_nodes.cli',
                'demo',
                '--duration',
                '120',
                '--rate',
                '10',
                '--out',
                str(out),
                '--bag-max-duration',
                '20',
            ],
            env=process_env(),
            cwd=REPO,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            # a random moment of the recording: from the bag's creation to about its end
            assert _wait(lambda: _bag_ready(out, 0), 60, proc), tmp_path / f'demo_{k}.log'
            delay = float(rng.uniform(0.0, 3.0))
            time.sleep(delay)
            proc.send_signal(sig)
            code = proc.wait(60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            log.close()
        text = (tmp_path / f'demo_{k}.log').read_text()
        assert 'Traceback' not in text, text
        assert code in (0, 128 + sig), text  # 0: it had finished before the signal
        counts = _opens_complete(out)
        results.append((sig.name, round(delay, 2), code, sum(counts.values())))
    print('demo stops (signal, delay s, exit code, messages):', results)
    assert sum(code != 0 for _, _, code, _ in results) >= MOMENTS // 2  # most hit a run


def _ros_args(ns):
    return ['--ros-args', '-r', f'__ns:={ns}']


def _suite_processes(tmp_path, ns):
    gen = start_process(
        tmp_path,
        'roll_generator',
        'gyro_nodes.nodes.roll_generator',
        *_ros_args(ns),
        '-p',
        'rate_hz:=50.0',
        '-p',
        'seed:=5',
    )
    inst = start_process(
        tmp_path,
        'gyrostabilizer',
        'gyro_nodes.nodes.instrument',
        'gyrostabilizer',
        *_ros_args(ns),
    )
    return [gen, inst]


def _estimator(tmp_path, name, ns, bag_path, *extra):
    return start_process(
        tmp_path,
        name,
        'gyro_nodes.nodes.error_estimator',
        *_ros_args(ns),
        '-p',
        'inputs:=[gyrostabilizer/output]',
        '-p',
        f'bag_path:={bag_path}',
        '-p',
        'bag_chunk_s:=0.2',
        '-p',
        'bag_extra_topics:=[roll/imu]',
        '-p',
        'publish_hz:=5.0',
        *extra,
    )


@pytest.mark.slow
def test_estimator_stops_cleanly_at_random_moments(tmp_path, unique_topic):
    rng = np.random.default_rng(13)
    ns = f'/{unique_topic}'
    procs = _suite_processes(tmp_path, ns)
    results = []
    try:
        for k in range(MOMENTS):
            sig = (signal.SIGTERM, signal.SIGINT)[k % 2]
            bag = tmp_path / f'bag_{k}'
            est = _estimator(tmp_path, f'est_{k}', ns, bag, '-p', 'bag_max_duration_s:=0.5')
            try:
                assert _wait(lambda: _bag_ready(bag, 0), 60, est), est.log_path.read_text()
                delay = float(rng.uniform(0.0, 2.0))
                time.sleep(delay)
                est.send_signal(sig)
                code = est.wait(30)
            finally:
                stop_processes([est])
            text = est.log_path.read_text()
            assert code == 0 and 'Traceback' not in text, text
            counts = _opens_complete(bag)
            results.append((sig.name, round(delay, 2), sum(counts.values())))
        assert any(n > 0 for *_, n in results)
    finally:
        codes = stop_processes(procs)
    print('estimator stops (signal, delay s, messages):', results)
    assert all(c == 0 for c in codes.values()), codes


@pytest.mark.slow
def test_restart_after_sigkill_with_the_same_bag_path_records_at_once(tmp_path, unique_topic):
    from msgs_util import BagCorruptError, BagReader

    ns = f'/{unique_topic}'
    pattern = tmp_path / 'gyro_{time}'
    procs = _suite_processes(tmp_path, ns)
    try:
        topic = f'{ns}/gyrostabilizer/output'
        first = _estimator(tmp_path, 'est_first', ns, pattern)
        assert _wait(
            lambda: any(_topic_count(p, topic) >= 20 for p in tmp_path.glob('gyro_*')), 60, first
        )
        first.send_signal(signal.SIGKILL)  # as a crash: the service manager restarts it
        first.wait(20)
        stop_processes([first])
        (crashed,) = tmp_path.glob('gyro_*')
        second = _estimator(tmp_path, 'est_second', ns, pattern)  # the same parameters
        try:
            assert _wait(
                lambda: any(
                    _topic_count(p, topic) >= 20 for p in tmp_path.glob('gyro_*') if p != crashed
                ),
                60,
                second,
            ), second.log_path.read_text()
            assert second.poll() is None  # recording, not refusing the existing directory
            second.send_signal(signal.SIGTERM)
            assert second.wait(30) == 0
        finally:
            stop_processes([second])
    finally:
        stop_processes(procs)
    (resumed,) = [p for p in tmp_path.glob('gyro_*') if p != crashed]
    assert _opens_complete(resumed)[f'{ns}/gyrostabilizer/output'] > 0
    with pytest.raises(BagCorruptError, match='gyro-errors bag recover'):
        BagReader(crashed)  # the crashed one is left as it is, for bag recover
