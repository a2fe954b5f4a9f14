"""The ship's motion sensor and gyrocompass over NMEA 0183: the executable ``motion_sensor``.

Reads attitude and heading sentences (:mod:`gyro_nodes.sensors`: ``PSXN,20/22/23/24``,
``HDT``, ``THS``, ``ROT``, ``PASHR``, ``PRDID``, TSS1, ``ZDA``/``GGA``) from ``source``
(:mod:`.nmea_sources`: ``udp://HOST:PORT``, ``tcp://HOST:PORT``,
``serial:///dev/ttyS0?baud=4800``, ``file://PATH``) and publishes, in REP-103:

``roll/imu`` (sensor_msgs/Imu)
    The attitude: orientation from roll, pitch and heading (``Rz(yaw) Ry(pitch) Rx(roll)``);
    angular velocity from the cycle's ``PSXN,24`` (or ``ROT``: z only, x and y with
    variance ``inf``), otherwise ``angular_velocity_covariance[0] = -1`` (REP-145: not
    provided); ``linear_acceleration_covariance[0] = -1`` always. The orientation
    covariance carries the device's accuracies where it sends them (``PASHR``), else zeros
    (unknown); a heading invalid or not sent (TSS1) gives yaw 0 with the yaw variance
    ``pi^2/3``, the variance of an angle uniform over a turn.
``heading/gyrocompass`` (sensor_msgs/Imu)
    The gyrocompass's ``HDT``/``THS`` (talkers in ``gyrocompass_talkers``): orientation the
    rotation by the yaw about z, roll and pitch not measured (variances ``pi^2/3`` and
    ``pi^2/12``, uniform over their ranges); angular velocity z from the same talker's
    ``ROT``, else not provided. An Imu rather than a ``std_msgs/Float64``: a header (the
    stamp is the point of the record), a covariance to say what is not measured, the same
    codec, bag records and readers as ``roll/imu`` (``imu_to_roll(msg, axis='z')`` reads the
    yaw back).
``heading/reference`` (sensor_msgs/Imu)
    The other talkers' headings (the INS's ``$INHDT``), the same way: the reference that
    the gyrocompass's measured error is taken against.
``<node name>/params`` (std_msgs/String JSON, latched; ``motion_sensor/params``)
    The record of the settings that shape the samples (the source's kind, the stamp mode,
    ``latency_s``, ``allow_missing_checksum``, the gyrocompass talkers, ``frame_id``,
    ``cycle_s``, ``device_max_age_s``) and the ``source`` URL, published once at start-up
    (every parameter is read-only): kind ``motion_sensor`` of
    :mod:`gyro_nodes.pipeline.param_records`, the record ``gyro-errors import`` writes into
    its bag, so that a bag recorded from the node (``bag_extra_topics`` of the error
    estimator) or imported says how its stamps were made.
``/diagnostics`` (diagnostic_msgs/DiagnosticArray), at ``publish_hz``
    One status: every line counted by outcome and reject reason (``lines = accepted +
    ignored + rejected``), the samples by quality, what was published, the source's
    connection counters, the stamp mode and latency. STALE while no line has been accepted
    for ``stale_s`` (before the first, a silent port, an unplugged cable), WARN when lines
    were rejected or samples of reduced quality came in the last period, else OK.

Stamps (``stamp``, recorded in ``motion_sensor/params`` and on ``/diagnostics``):
``receive`` (default) is the receive time (the wall clock at the read; for a logger file,
the logger's stamp) minus the fixed ``latency_s``; ``device`` is the cycle's ``ZDA``/``GGA``
UTC (a sample without one is not published and is counted, ``dropped_no_device_time``).

A logger file is replayed at its own stamps times ``speed`` (0: as fast as the node takes
it); the executable exits at its end. Every parameter is read-only (a new source is a new
node). The source reads in a thread; the lines are taken in, decoded and published on the
executor thread by a 10 ms steady timer.
"""

import math
import queue
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu

from gyro_nodes.pipeline.param_records import motion_sensor_params
from gyro_nodes.sensors.imu import (
    STAMP_MODES,
    attitude_imu_values,
    heading_imu_values,
    sample_stamp_ns,
)
from gyro_nodes.sensors.reader import MotionReader
from msgs_util.cdr import ImuCodec
from msgs_util.diagnostics import Status, serialize_diagnostic_array

from ._common import QOS_DATA, ROLL_IMU, run
from ._params import ParameterTable, ParamsRecordPublisher, Spec, float_spec
from .nmea_sources import make_source, parse_source

__all__ = [
    'MotionSensorNode',
    'SPECS',
    'HEADING_GYROCOMPASS',
    'HEADING_REFERENCE',
    'attitude_imu_values',
    'heading_imu_values',
    'main',
]

HEADING_GYROCOMPASS = 'heading/gyrocompass'
HEADING_REFERENCE = 'heading/reference'

SPECS = [
    Spec(
        'source',
        'udp://127.0.0.1:10110',
        'udp://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyS0?baud=4800 or file://PATH',
        read_only=True,
    ),
    Spec(
        'stamp',
        'receive',
        "'receive': receive time (a logger file's stamp) minus latency_s; 'device': the "
        "cycle's ZDA/GGA UTC",
        read_only=True,
    ),
    float_spec(
        'latency_s',
        0.0,
        'fixed latency of the device and link, subtracted from receive stamps (s)',
        0.0,
        60.0,
        read_only=True,
    ),
    float_spec(
        'speed',
        1.0,
        'file:// replay: this many times the logger time; 0 as fast as possible',
        0.0,
        read_only=True,
    ),
    Spec(
        'allow_missing_checksum',
        False,
        'accept NMEA sentences without a checksum (a wrong one is always refused)',
        read_only=True,
    ),
    Spec(
        'gyrocompass_talkers',
        'HE',
        'comma-separated talker ids whose HDT/THS is the gyrocompass (others: reference)',
        read_only=True,
    ),
    Spec('frame_id', 'base_link', 'header.frame_id of the published messages', read_only=True),
    float_spec(
        'cycle_s',
        0.5,
        'longest gap between an attitude and its rates (s)',
        0.0,
        60.0,
        low_open=True,
        read_only=True,
    ),
    float_spec(
        'device_max_age_s',
        2.0,
        'how long a ZDA/GGA dates later samples (s)',
        0.0,
        3600.0,
        low_open=True,
        read_only=True,
    ),
    float_spec(
        'publish_hz',
        1.0,
        'rate of /diagnostics (Hz)',
        0.0,
        100.0,
        low_open=True,
        read_only=True,
    ),
    float_spec(
        'stale_s',
        2.0,
        'no accepted line for this long: STALE (s)',
        0.0,
        3600.0,
        low_open=True,
        read_only=True,
    ),
    float_spec(
        'reconnect_min_s',
        0.5,
        'first backoff of a reconnect (s)',
        0.0,
        600.0,
        low_open=True,
        read_only=True,
    ),
    float_spec(
        'reconnect_max_s',
        8.0,
        'longest backoff of a reconnect (s)',
        0.0,
        3600.0,
        low_open=True,
        read_only=True,
    ),
]

_NS = 1_000_000_000
_POLL_S = 0.01
_BATCH = 5000  # lines taken in per timer call at most (keeps the executor fair)
_QUEUE = 20000
_LEVEL_OK, _LEVEL_WARN, _LEVEL_STALE = 0, 1, 3


class MotionSensorNode(Node):
    """Publishes ``roll/imu`` and the headings from a NMEA source (module notes).

    Parameters
    ----------
    node_name : str, optional
    **kwargs
        Passed to :class:`rclpy.node.Node`.

    Raises
    ------
    ValueError
        At start-up, for a ``source`` or ``stamp`` it cannot take (the message names it).
    """

    def __init__(self, node_name='motion_sensor', **kwargs):
        super().__init__(node_name, **kwargs)
        self._table = ParameterTable(self, SPECS)
        v = self._table.check(dict(self._table.values))
        parse_source(v['source'])  # refuses a bad URL here
        if v['stamp'] not in STAMP_MODES:
            raise ValueError(f"stamp should be 'receive' or 'device', got {v['stamp']!r}")
        self._values = v
        self._device_stamps = v['stamp'] == 'device'
        self._latency_ns = int(round(v['latency_s'] * _NS))
        self._stale_ns = int(round(v['stale_s'] * _NS))
        talkers = [t.strip() for t in v['gyrocompass_talkers'].split(',') if t.strip()]
        self.reader = MotionReader(
            allow_missing_checksum=v['allow_missing_checksum'],
            gyrocompass_talkers=talkers,
            cycle_s=v['cycle_s'],
            device_max_age_s=v['device_max_age_s'],
        )
        self._codec = ImuCodec(v['frame_id'])
        self._pub_att = self.create_publisher(Imu, ROLL_IMU, QOS_DATA)
        self._pub_gyro = self.create_publisher(Imu, HEADING_GYROCOMPASS, QOS_DATA)
        self._pub_ref = self.create_publisher(Imu, HEADING_REFERENCE, QOS_DATA)
        # ROS: only when the node is made
        from diagnostic_msgs.msg import DiagnosticArray

        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.published = {'attitude': 0, 'gyrocompass': 0, 'reference': 0}
        self.dropped_no_device_time = 0
        self.queue_overflow = 0
        self._last_accepted = None  # monotonic ns of the last accepted line
        self._period_base = (0, 0)  # (rejected, reduced) at the last /diagnostics
        self.finished = False
        self._queue = queue.Queue(maxsize=_QUEUE)
        self._closing = False
        self._is_file = v['source'].startswith('file:')
        self.source = make_source(
            v['source'],
            self._sink,
            speed=v['speed'],
            reconnect_min_s=v['reconnect_min_s'],
            reconnect_max_s=v['reconnect_max_s'],
        )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._steady = steady
        self.create_timer(_POLL_S, self.take_in, clock=steady)
        self.create_timer(1.0 / v['publish_hz'], self.publish_diagnostics, clock=steady)
        self._record = ParamsRecordPublisher(
            self,
            'motion_sensor',
            self._table,
            params=lambda: motion_sensor_params(
                [v['source']],
                stamp=v['stamp'],
                latency_s=v['latency_s'],
                allow_missing_checksum=v['allow_missing_checksum'],
                gyrocompass_talkers=talkers,
                frame_id=v['frame_id'],
                cycle_s=v['cycle_s'],
                device_max_age_s=v['device_max_age_s'],
            ),
            extra=lambda: {'sources': [v['source']]},
        )
        self.record = self._record.publish()
        self.get_logger().info(
            f'source {v["source"]}, stamp {v["stamp"]} (latency_s {v["latency_s"]})'
        )
        self.source.start()

    # -- the source's thread ----------------------------------------------------------
    def _sink(self, recv_ns, line):
        """Called in the source's thread: queue the line (a file waits for room)."""
        item = (recv_ns, line)
        if self._is_file:
            while not self._closing:
                try:
                    self._queue.put(item, timeout=0.2)
                    return
                except queue.Full:
                    continue
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.queue_overflow += 1

    # -- the executor thread ----------------------------------------------------------
    def take_in(self):
        """Decode and publish the queued lines (at most a batch); returns how many."""
        reader = self.reader
        counts = reader.counts
        accepted0 = counts.accepted
        n = 0
        get = self._queue.get_nowait
        while n < _BATCH:
            try:
                recv_ns, line = get()
            except queue.Empty:
                break
            n += 1
            if recv_ns is None:
                samples = reader.feed_logger_line(line)
            else:
                samples = reader.feed(line, recv_ns)
            for s in samples:
                self._publish(s)
        if counts.accepted != accepted0:
            self._last_accepted = time.monotonic_ns()
        if self._is_file:
            if n == 0 and self.source.finished and self._queue.empty() and not self.finished:
                for s in reader.flush():
                    self._publish(s)
                self.finished = True
                self.get_logger().info(f'end of {self._values["source"]}: {counts.as_dict()}')
        else:
            for s in reader.flush(self._recv_now()):
                self._publish(s)
        return n

    def _recv_now(self):
        return time.time_ns()

    def _publish(self, s):
        t = sample_stamp_ns(s, self._device_stamps, self._latency_ns)
        if t is None:
            self.dropped_no_device_time += 1
            return
        if hasattr(s, 'roll'):
            self._pub_att.publish(self._codec.encode(t, attitude_imu_values(s)))
            self.published['attitude'] += 1
        elif s.gyrocompass:
            self._pub_gyro.publish(self._codec.encode(t, heading_imu_values(s)))
            self.published['gyrocompass'] += 1
        else:
            self._pub_ref.publish(self._codec.encode(t, heading_imu_values(s)))
            self.published['reference'] += 1

    # -- diagnostics --------------------------------------------------------------------
    def status(self):
        """The ``(name, level, message, hardware_id, values)`` of the node's status."""
        r = self.reader
        c = r.counts
        q = r.quality.counts
        now = time.monotonic_ns()
        age = (now - self._last_accepted) / _NS if self._last_accepted is not None else math.nan
        values = {
            'source': self._values['source'],
            'stamp': self._values['stamp'],
            'latency_s': float(self._values['latency_s']),
            **c.as_dict(),
            **{f'quality_{k}': v for k, v in q.items()},
            **{f'published_{k}': v for k, v in self.published.items()},
            'dropped_no_device_time': self.dropped_no_device_time,
            'queue_overflow': self.queue_overflow,
            'last_accepted_age_s': age,
            'rates_after_attitude': r.expect_rates,
            **self.source.status(),
        }
        reduced = q['attitude_reduced'] + q['heading_reduced']
        rejected0, reduced0 = self._period_base
        self._period_base = (c.rejected, reduced)
        if self._last_accepted is None or now - self._last_accepted > self._stale_ns:
            level = _LEVEL_STALE
            state = 'connected' if self.source.connected else 'not connected'
            message = (
                'no line yet' if self._last_accepted is None else f'silent for {age:.3g} s'
            ) + f' ({state}; {c.lines} lines)'
            if self.source.last_error:
                message += f'; last error {self.source.last_error}'
        elif c.rejected > rejected0 or reduced > reduced0:
            level = _LEVEL_WARN
            message = (
                f'{c.rejected - rejected0} lines rejected, {reduced - reduced0} samples of '
                'reduced quality in the last period'
            )
        else:
            level, message = _LEVEL_OK, f'{c.accepted} lines accepted'
        if self.finished:
            message += '; end of file'
        name = self.get_fully_qualified_name()
        return name.lstrip('/'), level, message, self._values['source'], values

    def publish_diagnostics(self):
        """Publish the node's ``/diagnostics`` status now; returns the serialized array."""
        arr = serialize_diagnostic_array(time.time_ns(), [Status(*self.status())])
        self._diag_pub.publish(arr)
        return arr

    def destroy_node(self):
        """Stop the source's thread, then destroy the node."""
        self._closing = True
        self.source.stop()
        return super().destroy_node()


def main(args=None):
    """Executable ``motion_sensor``: runs until stopped (a ``file://`` source: its end)."""
    return run(
        MotionSensorNode,
        args,
        finished=lambda node: node.finished,
        logger='motion_sensor',
    )


if __name__ == '__main__':
    raise SystemExit(main())
