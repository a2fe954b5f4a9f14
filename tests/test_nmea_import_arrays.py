"""``gyro-errors import`` builds its messages on arrays: the same bags, byte for byte, as
the message-by-message path (the node's :func:`attitude_imu_values` and
:func:`heading_imu_values` of every sample, the import as it was written first).

The reference here is that first import, kept in :func:`_reference_log`; the bags of both
are compared by their SHA-256 on the shared logs (skipped where absent), on a generated
Seapath log of 10 minutes, and on a log of every sentence kind with a third of its lines
mutated (reduced and invalid qualities, PASHR accuracies, TSS1, ROT rates, THS, samples
without a device time), in both stamp modes. No ROS (tests/test_nmea_import.py runs the
node itself against an import). Cost: about 4 s.
"""

import hashlib
import os
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from gyro_nodes.offline import nmea_log
from gyro_nodes.sensors.imu import (
    attitude_imu_array,
    attitude_imu_values,
    heading_imu_array,
    heading_imu_values,
    sample_stamp_ns,
)
from gyro_nodes.sensors.reader import AttitudeSample, MotionReader, read_logger_lines
from test_sensors_nmea import _GOOD, _mutations, nmea

REPO = Path(__file__).resolve().parents[1]
NBP = REPO / '..' / 'shared' / 'data' / 'nbp1406'
S330 = NBP / 'NBP1406_s330-2014-08-01'
GYR1 = NBP / 'NBP1406_gyr1-2014-08-01'


def _reference_log(paths, stamp='receive', latency_s=0.0, **reader):
    """The import's first form: one list of 37 doubles per sample, as the node makes it."""
    log = nmea_log.ImportedLog([os.fspath(p) for p in paths], stamp=stamp, latency_s=latency_s)
    # the motion sensor's record of the bag: read_logs' defaults, as the import writes it
    log.settings = {'allow_missing_checksum': False, 'gyrocompass_talkers': ('HE',),
                    'cycle_s': 0.5, 'device_max_age_s': 2.0}
    log.settings.update({k: v for k, v in reader.items() if k in log.settings})
    device = stamp == 'device'
    latency_ns = int(round(latency_s * 1e9))
    rows = {t: ([], []) for t in nmea_log._TOPICS}
    for path in log.paths:
        r = MotionReader(**reader)
        with open(path, encoding='ascii', errors='replace', newline=None) as f:
            lines = [line.rstrip('\r\n') for line in f]
        for s in read_logger_lines([line for line in lines if line.strip()], r):
            t = sample_stamp_ns(s, device, latency_ns)
            if t is None:
                log.dropped_no_device_time += 1
            elif isinstance(s, AttitudeSample):
                rows[nmea_log.ATTITUDE_TOPIC][0].append(t)
                rows[nmea_log.ATTITUDE_TOPIC][1].append(attitude_imu_values(s))
            else:
                topic = nmea_log.GYROCOMPASS_TOPIC if s.gyrocompass else nmea_log.REFERENCE_TOPIC
                rows[topic][0].append(t)
                rows[topic][1].append(heading_imu_values(s))
        log.counts[path] = {
            **r.counts.as_dict(),
            **{f'quality_{k}': v for k, v in r.quality.as_dict().items()},
        }
    for topic, (ts, vs) in rows.items():
        if ts:
            t = np.asarray(ts, dtype=np.int64)
            order = np.argsort(t, kind='stable')
            log.topics[topic] = (t[order], np.asarray(vs, dtype=float).reshape(-1, 37)[order])
    return log


def _digest(bag):
    h = hashlib.sha256()
    for name in sorted(os.listdir(bag)):
        h.update(name.encode())
        h.update((Path(bag) / name).read_bytes())
    return h.hexdigest()


def _generated_log(path, minutes=10.0):
    sys.path.insert(0, str(REPO / 'benchmarks'))
    try:
        from bench_nmea import seapath_lines
    finally:
        sys.path.remove(str(REPO / 'benchmarks'))
    path.write_text('\n'.join(seapath_lines(minutes / 60.0)) + '\n')
    return path


def _mixed_log(path, n=20_000):
    """Every sentence kind, qualities reduced and invalid, a third of the lines mutated."""
    rng = random.Random(5)
    good = [
        *_GOOD,
        nmea('PSXN,20,0,1,1,1'),
        nmea('PSXN,20,0,0,2,0'),
        nmea('PSXN,20,0,0,0,2'),
        nmea('INZDA,000001.17,01,08,2014,,'),
        nmea('HEROT,3.5,A'),
        nmea('GPTHS,12.5,E'),
    ]
    lines = []
    for i in range(n):
        line = next(_mutations(rng, 1)) if i % 3 == 0 else rng.choice(good)
        line = line.replace('\n', ' ').replace('\r', ' ')
        lines.append(f'2014-08-01T00:{i // 600 % 60:02d}:{i // 10 % 60:02d}.{i % 10}00000Z {line}')
    path.write_text('\n'.join(lines) + '\n')
    return path


def _cases(tmp_path):
    gen = _generated_log(tmp_path / 'seapath.log')
    mixed = _mixed_log(tmp_path / 'mixed.log')
    cases = [
        ([gen], {}),
        ([gen], {'latency_s': 0.125}),
        ([mixed], {}),
        ([mixed], {'stamp': 'device', 'allow_missing_checksum': True}),
    ]
    if S330.is_file():
        cases += [([S330], {}), ([S330, GYR1], {}), ([S330, GYR1], {'stamp': 'device'})]
    return cases


def test_the_bags_are_the_bytes_of_the_message_by_message_import(tmp_path):
    for k, (paths, kw) in enumerate(_cases(tmp_path)):
        ref = tmp_path / f'ref{k}' / 'bag'  # one name: the bag's files are named after it
        got = tmp_path / f'got{k}' / 'bag'
        want = _reference_log(paths, **kw)
        nmea_log.write_log_bag(ref, want)
        log, _ = nmea_log.import_logs(paths, got, **kw)
        assert _digest(got) == _digest(ref), (paths, kw)
        assert log.dropped_no_device_time == want.dropped_no_device_time


def test_arrays_row_for_row_bit_for_bit(tmp_path):
    """The two array functions against the per-message ones, on the samples of the mixed
    log (NaN rates of a ROT, PASHR accuracies, unknown yaw) and on blocks split anywhere."""
    r = MotionReader(allow_missing_checksum=True)
    with open(_mixed_log(tmp_path / 'mixed.log')) as f:
        samples = list(read_logger_lines(f, r))
    att = [s for s in samples if isinstance(s, AttitudeSample)]
    hdg = [s for s in samples if not isinstance(s, AttitudeSample)]
    # the kinds the columns handle separately are all there
    assert any(s.rates is None for s in att) and any(s.std is not None for s in att)
    assert any(s.rates is not None and s.rates[0] != s.rates[0] for s in att)
    assert any(s.yaw != s.yaw for s in att)
    assert any(h.rate_z == h.rate_z for h in hdg) and any(h.rate_z != h.rate_z for h in hdg)
    for got, want in (
        (attitude_imu_array(att), [attitude_imu_values(s) for s in att]),
        (heading_imu_array(hdg), [heading_imu_values(s) for s in hdg]),
    ):
        want = np.asarray(want, dtype=float)
        assert got.shape == want.shape and got.tobytes() == want.tobytes()
    # a block of one, and of none
    assert (
        attitude_imu_array(att[:1]).tobytes()
        == np.asarray([attitude_imu_values(att[0])]).tobytes()
    )
    assert attitude_imu_array([]).shape == heading_imu_array([]).shape == (0, 37)


@pytest.mark.parametrize('block', [1, 7, 1000])
def test_blocks_do_not_change_the_log(tmp_path, block, monkeypatch):
    """The samples are turned into arrays a block at a time: any block size, one log."""
    path = _mixed_log(tmp_path / 'mixed.log', n=6000)
    want = nmea_log.read_logs([path])
    monkeypatch.setattr(nmea_log, '_BLOCK', block)
    got = nmea_log.read_logs([path])
    assert got.counts == want.counts and got.topics.keys() == want.topics.keys()
    for topic, (t, v) in want.topics.items():
        assert np.array_equal(got.topics[topic][0], t)
        assert got.topics[topic][1].tobytes() == v.tobytes()
