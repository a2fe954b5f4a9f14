"""Logger files of the ship's sensors offline: ``gyro-errors import`` and reading them as records.

A logger file holds one sentence a line behind the logger's receive stamp
(``2014-08-01T00:00:00.285000Z $PSXN,23,...``), the format of the shared Nathaniel B.
Palmer logs and of OpenRVDAS. :func:`read_logs` reads one or more such files, each with a
:class:`~gyro_nodes.sensors.reader.MotionReader` of its own (one file is one device's port:
its cycles and its clock are its own, as one ``motion_sensor`` node has one source), and
gives per topic the stamps and the 37 doubles of each ``sensor_msgs/Imu``
(:mod:`gyro_nodes.sensors.imu`: the values the node publishes, stamped as it stamps them):

``roll/imu``
    the attitudes (roll, pitch and heading; rates where the cycle sent them);
``heading/gyrocompass``, ``heading/reference``
    the gyrocompass's headings (talkers ``gyrocompass_talkers``, ``HE`` by default) and the
    other true headings (the INS's ``$INHDT``).

:func:`write_log_bag` writes them as a suite bag (log time = stamp; the files, the stamp
mode, the latency and every file's line counts in the bag's metadata; the record of the
motion sensor's settings, stamp mode first, on ``<namespace>/motion_sensor/params`` as the
node publishes it: :func:`gyro_nodes.pipeline.param_records.motion_sensor_record_json`),
which ``replay``, ``identify``, ``report`` and ``bag_player`` take as any bag of roll; the
same bytes and the same record as the node publishes from the same file
(``tests/test_nmea_import.py``).
:func:`read_log_record` gives the roll of logger files as ``(t_s, angle, rate)`` (rate None
when no cycle sent one) for ``identify`` and ``report``, and :func:`read_log_headings` the
two headings as arrays for the gyrocompass's measured error
(:func:`gyro_nodes.core.heading_error.heading_error`).
:func:`is_logger_file` tells a logger file from a CSV record by its first lines.

No rclpy; msgs_util only to write the bag.
"""

import contextlib
import gc
import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import ParameterError
from ..pipeline.param_records import motion_sensor_record_json
from ..sensors.imu import STAMP_MODES, attitude_imu_array, heading_imu_array
from ..sensors.nmea import parse_iso_stamp_ns
from ..sensors.reader import AttitudeSample, MotionReader
from .topics import IMU, QOS_DATA, QOS_LATCHED, STRING, chunk_ns, qos

__all__ = [
    'ATTITUDE_TOPIC',
    'GYROCOMPASS_TOPIC',
    'REFERENCE_TOPIC',
    'ImportedLog',
    'is_logger_file',
    'read_logs',
    'write_log_bag',
    'import_logs',
    'read_log_record',
    'read_log_headings',
]

ATTITUDE_TOPIC = 'roll/imu'
GYROCOMPASS_TOPIC = 'heading/gyrocompass'
REFERENCE_TOPIC = 'heading/reference'
_TOPICS = (ATTITUDE_TOPIC, GYROCOMPASS_TOPIC, REFERENCE_TOPIC)
_NS = 1_000_000_000
_SNIFF_LINES = 20
_BLOCK = 4096  # samples turned into arrays at once (bounds the memory of a long log)


@dataclass
class ImportedLog:
    """What :func:`read_logs` read.

    Attributes
    ----------
    paths : list of str
    topics : dict
        ``topic -> (stamps_ns int64 (n,), values (n, 37))``, in stamp order (the topics of
        ``_TOPICS`` that got a sample).
    counts : dict
        ``path -> {'lines', 'accepted', ..., 'quality_<key>'...}`` (the reader's counters).
    dropped_no_device_time : int
        Samples without a device time (``stamp='device'`` only): not written.
    stamp : str
    latency_s : float
    settings : dict
        The reader's other settings (``allow_missing_checksum``, ``gyrocompass_talkers``,
        ``cycle_s``, ``device_max_age_s``), for the bag's motion sensor record.
    """

    paths: list
    topics: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    dropped_no_device_time: int = 0
    stamp: str = 'receive'
    latency_s: float = 0.0
    settings: dict = field(default_factory=dict)

    def metadata(self):
        """The bag's ``custom_data`` (strings): the import's settings and counts."""
        return {
            'gyro_nodes': 'import',
            'import_files': json.dumps([os.path.basename(p) for p in self.paths]),
            'import_stamp': self.stamp,
            'import_latency_s': repr(float(self.latency_s)),
            'import_counts': json.dumps(self.counts, sort_keys=True),
        }


def is_logger_file(path):
    """Whether ``path`` is a logger file: among its first non-blank lines, one reads as
    ``<ISO 8601 stamp> $...`` (or a TSS1 ``:...``) and none as a CSV header."""
    try:
        with open(path, encoding='ascii', errors='replace') as f:
            seen = 0
            for line in f:
                line = line.strip()
                if not line:
                    continue
                seen += 1
                stamp, sep, rest = line.partition(' ')
                if sep and rest[:1] in ('$', ':'):
                    try:
                        parse_iso_stamp_ns(stamp)
                    except ValueError:
                        pass
                    else:
                        return True
                if seen >= _SNIFF_LINES:
                    break
    except (OSError, UnicodeError):
        return False
    return False


def _file_samples(path, reader):
    """The samples of one logger file, in the order the reader gives them, in lists of
    about ``_BLOCK`` (the per-sample work is done on arrays of a block at once)."""
    block = _BLOCK
    feed = reader.feed_logger_line
    out = []
    extend = out.extend
    with open(path, encoding='ascii', errors='replace', newline=None) as f:
        for line in f:
            line = line.rstrip('\r\n')
            if not line.strip():
                continue  # blank lines are not lines (as the node's file source)
            samples = feed(line)
            if samples:
                extend(samples)
                if len(out) >= block:
                    yield out
                    out = []
                    extend = out.extend
    out.extend(reader.flush())
    yield out


def _stamped(samples, device, latency_ns):
    """``(stamps_ns int64, samples kept)``: :func:`sample_stamp_ns` of each (those without
    a device time dropped in ``device`` mode)."""
    if device:
        kept = [s for s in samples if s.device_ns is not None]
        t = np.fromiter((s.device_ns for s in kept), np.int64, len(kept))
        return t, kept
    t = np.fromiter((s.stamp_ns for s in samples), np.int64, len(samples))
    return t - np.int64(latency_ns), samples


def _read_file(path, reader, rows, device, latency_ns):
    """Append one file's stamps and values to ``rows`` (``topic -> (stamp arrays, value
    arrays)``), a block at a time; returns the samples dropped for want of a device time."""
    dropped = 0
    for block in _file_samples(path, reader):
        att = [s for s in block if type(s) is AttitudeSample]
        gyr = [s for s in block if type(s) is not AttitudeSample and s.gyrocompass]
        ref = [s for s in block if type(s) is not AttitudeSample and not s.gyrocompass]
        for topic, samples, values in (
            (ATTITUDE_TOPIC, att, attitude_imu_array),
            (GYROCOMPASS_TOPIC, gyr, heading_imu_array),
            (REFERENCE_TOPIC, ref, heading_imu_array),
        ):
            t, kept = _stamped(samples, device, latency_ns)
            dropped += len(samples) - len(kept)
            if kept:
                rows[topic][0].append(t)
                rows[topic][1].append(values(kept))
    return dropped


@contextlib.contextmanager
def _collector_paused():
    """The cyclic garbage collector off for the read (and on again after, if it was on).

    The reader makes some ten tracked tuples and lists a line and keeps a block of samples
    alive: the collector's passes over them were a tenth of the import's time (0.5 us of
    4.9 us a line, the 1 h benchmark log), and none of them is ever part of a cycle.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def read_logs(
    paths,
    *,
    stamp='receive',
    latency_s=0.0,
    allow_missing_checksum=False,
    gyrocompass_talkers=('HE',),
    cycle_s=0.5,
    device_max_age_s=2.0,
):
    """Read logger files (module notes): an :class:`ImportedLog`.

    The parameters are the ``motion_sensor`` node's of the same names.

    Raises
    ------
    ParameterError
        For a ``stamp`` not in :data:`~gyro_nodes.sensors.imu.STAMP_MODES`, a negative
        ``latency_s`` or no file.
    FileNotFoundError
        For a file that is not there.
    """
    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise ParameterError('LOG', None, 'give at least one logger file')
    if stamp not in STAMP_MODES:
        raise ParameterError('stamp', stamp, f'must be one of {", ".join(STAMP_MODES)}')
    latency_s = float(latency_s)
    if not latency_s >= 0.0:
        raise ParameterError('latency_s', latency_s, 'must be >= 0')
    for p in paths:
        if not os.path.isfile(p):
            raise FileNotFoundError(f'{p}: no such file')
    device = stamp == 'device'
    latency_ns = int(round(latency_s * _NS))
    log = ImportedLog(paths, stamp=stamp, latency_s=latency_s)
    log.settings = {
        'allow_missing_checksum': allow_missing_checksum,
        'gyrocompass_talkers': tuple(gyrocompass_talkers),
        'cycle_s': cycle_s,
        'device_max_age_s': device_max_age_s,
    }
    readers = [
        MotionReader(
            allow_missing_checksum=allow_missing_checksum,
            gyrocompass_talkers=gyrocompass_talkers,
            cycle_s=cycle_s,
            device_max_age_s=device_max_age_s,
        )
        for _ in paths
    ]
    rows = {t: ([], []) for t in _TOPICS}
    dropped = 0
    with _collector_paused():
        for path, reader in zip(paths, readers, strict=True):
            dropped += _read_file(path, reader, rows, device, latency_ns)
            log.counts[path] = {
                **reader.counts.as_dict(),
                **{f'quality_{k}': v for k, v in reader.quality.as_dict().items()},
            }
    log.dropped_no_device_time = dropped
    for topic, (ts, vs) in rows.items():
        if not ts:
            continue
        t = np.concatenate(ts)
        v = np.concatenate(vs)
        if (t[1:] < t[:-1]).any():  # several files: one time line per topic
            order = np.argsort(t, kind='stable')
            t, v = t[order], v[order]
        log.topics[topic] = (t, v)
    return log


def write_log_bag(out, log, *, frame_id='base_link', namespace='', chunk_s=10.0):
    """Write an :class:`ImportedLog` as a bag at ``out``: ``<namespace>/<topic>`` for each
    of its topics, log time = stamp, in chunks of ``chunk_s`` of log time (10 s: a bag
    written at once needs no 1 s chunks of a recorder, and its writing costs a third of
    theirs). Returns ``{topic: messages}``."""
    # rclpy's String: loaded only when a bag is written
    from std_msgs.msg import String

    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import BagWriter, serialize_message
    from msgs_util.cdr import ImuCodec

    if ATTITUDE_TOPIC not in log.topics:
        raise ParameterError(
            'LOG',
            ', '.join(log.paths),
            'has no attitude sentence (PSXN,23, PASHR, PRDID or TSS1) the reader accepted: '
            'no roll to write',
        )
    ns = namespace.rstrip('/')
    if ns and not ns.startswith('/'):
        ns = '/' + ns
    codec = ImuCodec(frame_id)
    written = {}
    with BagWriter(
        out, chunk_duration_ns=chunk_ns(chunk_s), fsync=False, custom_data=log.metadata()
    ) as bag:
        # the motion sensor's record, as the node publishes it, at the first stamp
        record = motion_sensor_record_json(
            f'{ns}/motion_sensor',
            [f'file://{p}' for p in log.paths],
            stamp=log.stamp,
            latency_s=log.latency_s,
            frame_id=frame_id,
            **log.settings,
        )
        bag.add_topic(f'{ns}/motion_sensor/params', STRING, [qos(QOS_LATCHED)])
        t0 = min(int(t[0]) for t, _ in log.topics.values())
        bag.write(f'{ns}/motion_sensor/params', serialize_message(String(data=record)), t0)
        batches = []
        for topic, (t, v) in log.topics.items():
            name = f'{ns}/{topic}'
            bag.add_topic(name, IMU, [qos(QOS_DATA)])
            batches.append((name, t, codec.encode_batch(t, v)))
            written[name] = int(t.size)
        bag.write_many(batches)  # cut into chunks by log time across the topics
    return written


def import_logs(paths, out, *, frame_id='base_link', namespace='', chunk_s=10.0, **reader):
    """:func:`read_logs` then :func:`write_log_bag`: ``(ImportedLog, {topic: messages})``."""
    log = read_logs(paths, **reader)
    return log, write_log_bag(out, log, frame_id=frame_id, namespace=namespace, chunk_s=chunk_s)


def _axis_columns(values, axis):
    # msgs_util: only when logger files are read
    from msgs_util.convert import axis_index, euler_angle

    index = axis_index(axis)
    angle = np.asarray(euler_angle(values[:, 0:4], axis), dtype=float).reshape(-1)
    cov = values[:, 16:25]
    unknown = (cov[:, 0] == -1.0) | (cov[:, 4 * index] == np.inf)
    rate = np.where(unknown, np.nan, values[:, 13 + index])
    return angle, rate


def read_log_record(paths, axis='x', **reader):
    """The roll of logger files as a record: ``(t_s, angle, rate)``, ``t_s`` from the first
    attitude, ``rate`` None when no cycle sent one (an angle-only record).

    Raises
    ------
    ParameterError
        When the files hold no attitude.
    """
    log = read_logs([paths] if isinstance(paths, (str, os.PathLike)) else paths, **reader)
    if ATTITUDE_TOPIC not in log.topics:
        raise ParameterError(
            'INPUT', ', '.join(log.paths), 'has no attitude sentence the reader accepted'
        )
    t, v = log.topics[ATTITUDE_TOPIC]
    angle, rate = _axis_columns(v, axis)
    if not np.isfinite(rate).any():
        rate = None
    return (t - t[0]) * 1e-9, angle, rate


def read_log_headings(log):
    """``{topic: (t_ns, yaw_rad)}`` of an :class:`ImportedLog`'s two heading topics and
    the attitude's yaw (``roll/imu``, nan where the heading was invalid or not sent)."""
    # msgs_util: only when logger files are read
    from msgs_util.convert import euler_angle

    out = {}
    for topic in _TOPICS:
        if topic not in log.topics:
            continue
        t, v = log.topics[topic]
        yaw = np.asarray(euler_angle(v[:, 0:4], 'z'), dtype=float).reshape(-1)
        yaw = np.where(v[:, 12] > 0.0, np.nan, yaw)  # unknown yaw: pi^2/3 (sensors.imu)
        out[topic] = (t, yaw)
    return out
