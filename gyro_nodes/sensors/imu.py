"""The ``sensor_msgs/Imu`` content of the reader's samples and their stamp: 37 doubles.

The ``motion_sensor`` node publishes these, a message at a time
(:func:`attitude_imu_values`, :func:`heading_imu_values`), and ``gyro-errors import``
writes them into a bag, a block of samples at a time (:func:`attitude_imu_array`,
:func:`heading_imu_array`: the same bits row for row, tests/test_nmea_import_arrays.py; the
message-by-message lists, and the collector's passes over them, cost the import 2.8 us a
line of its log, three quarters of the bare parse), so the two give the same bytes
(:mod:`gyro_nodes.nodes.motion_sensor` documents the fields; no ROS here, the message
layout is :mod:`msgs_util.cdr`'s, ``orientation`` (4),
``orientation_covariance`` (9), ``angular_velocity`` (3) and its covariance (9),
``linear_acceleration`` (3) and its covariance (9)).

REP-145 flags: ``angular_velocity_covariance[0] = -1`` when no rate came in the cycle, a
component's variance ``inf`` when that one was not measured (a ``ROT``: z only);
``linear_acceleration_covariance[0] = -1`` always. An unknown yaw is 0 with the variance
``pi^2/3`` of an angle uniform over a turn; a heading's roll and pitch, not measured, have
``pi^2/3`` and ``pi^2/12``.
"""

import math
import operator

import numpy as np

from .conventions import quaternion_from_euler
from .reader import AttitudeSample, HeadingSample

__all__ = [
    'STAMP_MODES',
    'attitude_imu_values',
    'heading_imu_values',
    'attitude_imu_array',
    'heading_imu_array',
    'sample_stamp_ns',
]

#: ``receive``: the receive (logger) time minus the fixed latency; ``device``: the cycle's
#: ZDA/GGA UTC.
STAMP_MODES = ('receive', 'device')

_UNIFORM_TURN = math.pi**2 / 3.0  # variance of an angle uniform on (-pi, pi]
_UNIFORM_HALF = math.pi**2 / 12.0  # ... on [-pi/2, pi/2]
_INF = math.inf


def attitude_imu_values(sample):
    """The 37 doubles of the ``roll/imu`` message of an :class:`AttitudeSample`."""
    v = [0.0] * 37
    yaw = sample.yaw
    unknown_yaw = yaw != yaw
    v[0:4] = quaternion_from_euler(sample.roll, sample.pitch, 0.0 if unknown_yaw else yaw)
    if sample.std is not None:
        for i, s in enumerate(sample.std):
            if s == s:
                v[4 + 4 * i] = s * s
    if unknown_yaw:
        v[12] = _UNIFORM_TURN
    _rates(v, sample.rates)
    v[28] = -1.0
    return v


def heading_imu_values(sample):
    """The 37 doubles of a ``heading/*`` message of a :class:`HeadingSample`."""
    v = [0.0] * 37
    half = 0.5 * sample.yaw
    v[2], v[3] = math.sin(half), math.cos(half)
    v[4], v[8] = _UNIFORM_TURN, _UNIFORM_HALF
    wz = sample.rate_z
    _rates(v, None if wz != wz else (math.nan, math.nan, wz))
    v[28] = -1.0
    return v


# the samples' fields by index (a tuple's item is faster than its name)
_ATT = {k: i for i, k in enumerate(AttitudeSample._fields)}
_HDG = {k: i for i, k in enumerate(HeadingSample._fields)}
_ATT_RATES = operator.itemgetter(_ATT['rates'])
_ATT_STD = operator.itemgetter(_ATT['std'])


def _column(samples, i):
    return np.fromiter(map(operator.itemgetter(i), samples), float, len(samples))


def _half_cos_sin(angle):
    """``cos(angle / 2), sin(angle / 2)`` by ``math`` (libm), element by element: numpy's
    own sin and cos may take other (SIMD) kernels on some machines, and these must be the
    bits of :func:`quaternion_from_euler`."""
    half = (0.5 * angle).tolist()
    n = len(half)
    return (
        np.fromiter(map(math.cos, half), float, n),
        np.fromiter(map(math.sin, half), float, n),
    )


def _rates_columns(v, rates):
    """:func:`_rates` over rows: ``rates`` a sequence of None or ``(wx, wy, wz)``."""
    n = len(rates)
    present = np.fromiter((r is not None for r in rates), bool, n)
    if present.all():
        w = np.array(rates, dtype=float).reshape(n, 3)
    else:
        w = np.full((n, 3), np.nan)
        if present.any():
            w[present] = np.array([r for r in rates if r is not None], dtype=float)
    known = w == w
    v[:, 13:16] = np.where(known, w, 0.0)
    for i in range(3):
        v[:, 16 + 4 * i] = np.where(known[:, i] | ~present, 0.0, _INF)
    v[~present, 16] = -1.0


def attitude_imu_array(samples):
    """:func:`attitude_imu_values` of many :class:`AttitudeSample`: ``(n, 37)``, the same
    bits row for row (the trigonometry by ``math``, the products in the same order)."""
    n = len(samples)
    v = np.zeros((n, 37))
    if n == 0:
        return v
    roll = _column(samples, _ATT['roll'])
    pitch = _column(samples, _ATT['pitch'])
    yaw = _column(samples, _ATT['yaw'])
    unknown_yaw = yaw != yaw
    cr, sr = _half_cos_sin(roll)
    cp, sp = _half_cos_sin(pitch)
    cy, sy = _half_cos_sin(np.where(unknown_yaw, 0.0, yaw))
    v[:, 0] = sr * cp * cy - cr * sp * sy
    v[:, 1] = cr * sp * cy + sr * cp * sy
    v[:, 2] = cr * cp * sy - sr * sp * cy
    v[:, 3] = cr * cp * cy + sr * sp * sy
    stds = list(map(_ATT_STD, samples))
    if any(s is not None for s in stds):
        rows = [i for i, s in enumerate(stds) if s is not None]
        std = np.array([stds[i] for i in rows], dtype=float).reshape(len(rows), 3)
        for i in range(3):
            v[rows, 4 + 4 * i] = np.where(std[:, i] == std[:, i], std[:, i] * std[:, i], 0.0)
    v[unknown_yaw, 12] = _UNIFORM_TURN
    _rates_columns(v, list(map(_ATT_RATES, samples)))
    v[:, 28] = -1.0
    return v


def heading_imu_array(samples):
    """:func:`heading_imu_values` of many :class:`HeadingSample`: ``(n, 37)``, the same
    bits row for row."""
    n = len(samples)
    v = np.zeros((n, 37))
    if n == 0:
        return v
    c, s = _half_cos_sin(_column(samples, _HDG['yaw']))
    v[:, 2], v[:, 3] = s, c
    v[:, 4], v[:, 8] = _UNIFORM_TURN, _UNIFORM_HALF
    wz = _column(samples, _HDG['rate_z'])
    known = wz == wz
    v[:, 15] = np.where(known, wz, 0.0)
    v[:, 16] = np.where(known, _INF, -1.0)
    v[:, 20] = np.where(known, _INF, 0.0)
    v[:, 28] = -1.0
    return v


def _rates(v, rates):
    if rates is None:
        v[16] = -1.0
        return
    for i, w in enumerate(rates):
        if w == w:
            v[13 + i] = w
        else:
            v[16 + 4 * i] = _INF


def sample_stamp_ns(sample, device, latency_ns):
    """The published stamp of a sample: its device time (``device``; None without one,
    the sample is then not published) or its receive time minus ``latency_ns``."""
    if device:
        return sample.device_ns
    return sample.stamp_ns - latency_ns
