"""The instruments of MODELS.md section 2 as ROS 2 nodes, driven by ``roll/imu``.

One node class, :class:`InstrumentNode`, serves the four models; the executables
``gyrotachometer``, ``gyrostabilizer``, ``gyropendulum`` and ``gyrocompass`` run it with
their model (``python -m gyro_nodes.nodes.instrument MODEL [--ros-args ...]`` too).

Topics
------
``roll/imu`` (in, sensor_msgs/Imu)
    The roll angle is the Z-Y-X Euler angle of the orientation about the body axis
    ``axis`` (``x``: roll, the default; ``y``: pitch; ``z``: yaw; as
    :func:`msgs_util.euler_angle`, and as ``gyro-errors replay --axis``), the rate the
    ``angular_velocity`` on that axis. ``orientation_covariance[0] == -1`` (no orientation)
    marks the rate form: the instrument is then driven by the rate alone (``base='rate'``,
    only the gyrotachometer is defined there).
``roll/params`` (in, std_msgs/String JSON, latched)
    The roll's resolved parameters and sample step, from the roll generator. The core
    simulator is built with that step (``dt_s``) and that roll (its stationary law sets the
    instrument's initial state); without it the step is taken from the first two stamps.
    A later record (a new stream: the generator restarted or its roll changed) takes
    effect at the new stream's first sample (its ``t0_ns``), where the simulator restarts;
    the old stream's samples still queued are simulated with the old roll.
``<node name>/output`` (out, sensor_msgs/JointState)
    ``name`` = the model's channels (MODELS.md section 4), ``position`` = their values,
    ``velocity`` and ``effort`` empty; the stamp of the roll sample.
``<node name>/imu`` (out, gyrotachometer only, sensor_msgs/Imu)
    The reading ``u_m`` as ``angular_velocity.x``; orientation and linear acceleration
    flagged as not provided.
``<node name>/params`` (out, std_msgs/String JSON, latched)
    The node's parameters, at start-up and after every accepted change, with the stamp of
    the last roll sample processed before it (:mod:`gyro_nodes.pipeline.param_records`): what the
    error estimator follows and records, and what ``gyro-errors replay`` replays.
``/diagnostics`` (out, diagnostic_msgs/DiagnosticArray)
    At ``diagnostics_hz`` (wall time), the status ``<node name>/input`` of the roll input
    (:class:`gyro_nodes.pipeline.health.InputHealth`): the counters below, the last rejection's
    reason, WARN while rejections rise, STALE without a sample for ``stale_s``.

Samples are checked by :class:`gyro_nodes.core.stats.SampleGate`: non-finite values,
stamps out of order or repeated, and the first sample after a step longer than
``max_gap_s`` are counted and skipped; after a gap, and after a hole shorter than the gap
limit (a lost sample: the core's discretization assumes the nominal step), the simulator
restarts from the next sample. The outputs of the node for a run of samples are those of
:class:`gyro_nodes.core.simulate.SampledSimulation` for the same samples, called one sample
at a time.
"""

import math
import struct
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from gyro_nodes.core.errors import InfiniteVarianceError, ParameterError
from gyro_nodes.core.instruments import MODELS, make_instrument
from gyro_nodes.pipeline import InstrumentPipeline
from gyro_nodes.pipeline.health import HEALTH_SUFFIX, REJECTIONS, InputHealth
from gyro_nodes.pipeline.param_records import GROUPS
from msgs_util.cdr import IMU_ANGULAR_VELOCITY_COV0 as _RCOV0
from msgs_util.cdr import IMU_ANGULAR_VELOCITY_X as _RATE
from msgs_util.cdr import IMU_ORIENTATION_COV0 as _OCOV0
from msgs_util.cdr import ImuCodec, JointStateCodec, decode_imu
from msgs_util.diagnostics import Status, serialize_diagnostic_array

from ._common import QOS_DATA, QOS_LATCHED, ROLL_IMU, ROLL_PARAMS, parse_roll_info, run
from ._params import (
    ParameterCallbacks,
    ParameterTable,
    ParamsRecordPublisher,
    Spec,
    core_spec,
    float_spec,
)

__all__ = [
    'InstrumentNode',
    'GROUPS',
    'instrument_specs',
    'main',
    'main_gyrotachometer',
    'main_gyrostabilizer',
    'main_gyropendulum',
    'main_gyrocompass',
]

_NODE_SPECS = [
    float_spec(
        'max_gap_s',
        1.0,
        'a stamp step longer than this is a gap: the sample is '
        'skipped and the instrument restarts (s)',
        0.0,
        low_open=True,
    ),
    Spec(
        'axis',
        'x',
        'body axis of the roll in roll/imu: the angle is the Z-Y-X Euler angle of the '
        'orientation about it, the rate the angular_velocity on it (x, y or z)',
    ),
    float_spec(
        'diagnostics_hz',
        1.0,
        'rate of the <node>/input status on /diagnostics (Hz, wall time)',
        0.0,
        1000.0,
        low_open=True,
    ),
    float_spec(
        'stale_s',
        5.0,
        'the input status is STALE after this long without a roll sample (s, wall time)',
        0.0,
        low_open=True,
    ),
]
_AXES = ('x', 'y', 'z')

_ROLL_KEYS = ('form', 'variance', 'mu', 'lam', 'amplitude', 'omega', 'phase')


def instrument_specs(model):
    """Parameter specs of a model: the core's declarations, then the node's own."""
    cls = MODELS[model]
    member = {n: g for g, lists in GROUPS[model].items() for m in lists for n in m}
    return [core_spec(n, p, member.get(n)) for n, p in cls.PARAMS.items()] + _NODE_SPECS


# The Z-Y-X Euler angles of a quaternion, one sample at a time: the formulas of
# msgs_util.euler_angle (vectorized there, for the replay), written out for the callback.
def _roll(x, y, z, w):
    return math.atan2(2.0 * (w * x + y * z), w * w - x * x - y * y + z * z)


def _pitch(x, y, z, w):
    norm2 = w * w + x * x + y * y + z * z
    if norm2 == 0.0 or not math.isfinite(norm2):
        return math.nan
    return math.asin(min(1.0, max(-1.0, 2.0 * (w * y - z * x) / norm2)))


def _yaw(x, y, z, w):
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


_ANGLES = {'x': _roll, 'y': _pitch, 'z': _yaw}


class InstrumentNode(Node):
    """One instrument of MODELS.md section 2, driven by the roll samples of ``roll/imu``.

    The node decodes the messages and publishes the outputs; the samples go through
    :class:`gyro_nodes.pipeline.InstrumentPipeline` (gate, core simulator, restarts), the
    same code that replays a bag offline.

    Parameters
    ----------
    model : str
        ``gyrotachometer``, ``gyrostabilizer``, ``gyropendulum`` or ``gyrocompass``.
    node_name : str, optional
        Default: the model's name.
    **kwargs
        Passed to :class:`rclpy.node.Node`.

    Attributes
    ----------
    counts : dict
        ``received``, ``processed``, the rejections of the gate (``nonfinite``,
        ``out_of_order``, ``duplicate``, ``gap``), ``missed`` (samples lost inside accepted
        steps), ``unsupported`` (samples the model cannot take, e.g. an angle-driven
        instrument under rate-form roll), ``malformed``, ``restarts``,
        ``bad_roll_params`` (``roll/params`` records refused; the roll in use is kept).
    roll_info : RollInfo or None
        The ``roll/params`` record in use (a later one waits for its first sample).

    Raises
    ------
    ParameterError
        At start-up, for a parameter the core refuses (the message names it).
    """

    def __init__(self, model, node_name=None, **kwargs):
        if model not in MODELS:
            raise ParameterError('model', model, f'must be one of {", ".join(MODELS)}')
        super().__init__(node_name or model, **kwargs)
        self.model = model
        self.channels = MODELS[model].channels
        self.declare_parameter(
            'model',
            model,
            ParameterDescriptor(
                description='the instrument model (MODELS.md section 4)', read_only=True
            ),
            ignore_override=True,
        )
        self._table = ParameterTable(self, instrument_specs(model), GROUPS[model])
        self._model_names = list(MODELS[model].PARAMS)
        self.roll_info = None
        self._last_ns = None  # stamp of the last roll sample received
        self._rolls_due = []  # roll/params records waiting for their stream's first sample
        values, inst = self._build(self._table.values)
        self._pipe = InstrumentPipeline(inst, values['max_gap_s'], log=self._log)
        self.instrument = inst
        self._set_axis(values['axis'])
        self._sub_params = self.create_subscription(
            String, ROLL_PARAMS, self._on_roll_params, QOS_LATCHED
        )
        self._sub = self.create_subscription(Imu, ROLL_IMU, self._on_imu, QOS_DATA, raw=True)
        self._js = JointStateCodec(self.channels)
        self._imu_codecs = {}
        self.declare_parameter(
            'roll_params_topic',
            self._sub_params.topic_name,
            ParameterDescriptor(
                description='resolved roll/params topic this instrument follows (for the '
                'error estimator)',
                read_only=True,
            ),
            ignore_override=True,
        )
        self._out = self.create_publisher(JointState, f'{self.get_name()}/output', QOS_DATA)
        self._imu_out = (
            self.create_publisher(Imu, f'{self.get_name()}/imu', QOS_DATA)
            if model == 'gyrotachometer'
            else None
        )
        self._record = ParamsRecordPublisher(
            self,
            'instrument',
            self._table,
            extra=lambda: {
                'model': self.model,
                'roll_params_topic': self._sub_params.topic_name,
            },
            after=lambda: self._last_ns,
        )
        self._record.publish()
        self._health = InputHealth(
            self.get_fully_qualified_name().lstrip('/') + HEALTH_SUFFIX,
            self.get_fully_qualified_name(),
            values['stale_s'],
        )
        self._rejections = dict.fromkeys(REJECTIONS + ('unsupported',), 0)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._diag_timer = None
        self._restart_health_timer(values['diagnostics_hz'])
        self._callbacks = ParameterCallbacks(
            self, self._table, self._build, self._apply, (InfiniteVarianceError, ValueError)
        )

    @property
    def counts(self):
        return self._pipe.counts

    @property
    def unsupported_reason(self):
        return self._pipe.unsupported_reason

    def _log(self, level, text, throttle=False):
        log = getattr(self.get_logger(), level)
        if throttle:
            log(text, throttle_duration_sec=5.0)
        else:
            log(text)

    # -- parameters ---------------------------------------------------------------
    def _build(self, values):
        """Validate by building the core objects: ``(values, instrument)``.

        The instrument must also be one the sampled simulation can run (a compass with an
        undamped gyrosphere oscillation, ``zeta = 0``, has no stationary state), under the
        current roll when it is known and the instrument is defined there.
        """
        self._table.check(values)
        if values['axis'] not in _AXES:
            raise ParameterError('axis', values['axis'], "must be 'x', 'y' or 'z'")
        inst = make_instrument(self.model, ParameterTable.given(values, self._model_names))
        info = self.roll_info
        InstrumentPipeline.validate(
            inst,
            values['max_gap_s'],
            None if info is None else info.roll,
            None if info is None else info.dt_s,
        )
        return values, inst

    def _apply(self, built, params):
        values, inst = built
        self.instrument = inst
        self._pipe.configure(inst, values['max_gap_s'])
        self._set_axis(values['axis'])
        self._health.stale_s = float(values['stale_s'])
        if any(p.name == 'diagnostics_hz' for p in params):
            self._restart_health_timer(values['diagnostics_hz'])
        self._record.publish(changed=[p.name for p in params if p.name in self._table.specs])
        self.get_logger().info(f'parameters now {inst.as_dict()}, axis {values["axis"]}')

    def _set_axis(self, axis):
        self.axis = axis
        self._angle = _ANGLES[axis]
        self._rate_index = _RATE + _AXES.index(axis)
        self._rate_var_index = _RCOV0 + 4 * _AXES.index(axis)

    # -- health -------------------------------------------------------------------
    def _restart_health_timer(self, hz):
        if self._diag_timer is not None:
            self.destroy_timer(self._diag_timer)
        self._diag_timer = self.create_timer(
            1.0 / float(hz), self.publish_health, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def health_status(self):
        """The ``<node>/input`` status now: ``(name, level, message, hardware_id, values)``."""
        extra = {
            'dt_s': math.nan if self._pipe.dt_s is None else self._pipe.dt_s,
            'axis': self.axis,
            'model': self.model,
        }
        return self._health.status(self._pipe.counts, time.monotonic(), extra)

    def publish_health(self):
        """Publish the input status on ``/diagnostics`` now; returns the status tuple."""
        st = self.health_status()
        stamp = self.get_clock().now().nanoseconds
        self._diag_pub.publish(serialize_diagnostic_array(stamp, [Status(*st)]))
        return st

    def _note_rejection(self, t_ns):
        counts = self._pipe.counts
        for k, seen in self._rejections.items():
            if counts[k] != seen:
                self._rejections[k] = counts[k]
                self._health.rejected(k, t_ns)

    # -- roll ---------------------------------------------------------------------
    def _on_roll_params(self, msg):
        try:
            info = parse_roll_info(msg.data)
        except ValueError as e:  # RollRecordError: the only failure of parse_roll_info
            self._pipe.counts['bad_roll_params'] += 1
            self.get_logger().error(
                f'bad roll/params refused (the roll in use is kept): {e}',
                throttle_duration_sec=5.0,
            )
            return
        if any(i.record == info.record for i in [self.roll_info, *self._rolls_due] if i):
            return  # the same stream, delivered again
        late = self._last_ns is not None and self._last_ns < info.t0_ns
        if self.roll_info is not None and late:
            # samples of the old stream may still be queued: the new stream starts at its
            # first sample (t0_ns), as a replay of the bag starts it
            self._rolls_due.append(info)
            return
        self._set_roll(info)

    def _set_roll(self, info):
        self.roll_info = info
        self._pipe.set_roll(info.roll, info.dt_s)

    # -- samples ------------------------------------------------------------------
    def _on_imu(self, raw):
        self._health.sample(time.monotonic())
        try:
            t_ns, frame, d = decode_imu(raw)
        except (ValueError, struct.error) as e:
            self._pipe.malformed()
            self._note_rejection(None)
            self.get_logger().warning(f'malformed Imu skipped: {e}', throttle_duration_sec=5.0)
            return
        if d[_OCOV0] == -1.0:  # REP-145: no orientation, the rate form
            angle = None
        else:
            angle = self._angle(d[0], d[1], d[2], d[3])
        while self._rolls_due and t_ns >= self._rolls_due[0].t0_ns:
            self._set_roll(self._rolls_due.pop(0))
        self._last_ns = t_ns
        counts = self._pipe.counts
        processed = counts['processed']
        given = not (d[_RCOV0] == -1.0 or d[self._rate_var_index] == math.inf)
        # REP-145: not provided, or not measured on this axis (with an angle, the pipeline
        # derives it from the angles)
        rate = d[self._rate_index] if given else math.nan
        self._pipe.process_sample(t_ns, angle, rate, self._emit, frame, rate_given=given)
        if counts['processed'] == processed:
            self._note_rejection(t_ns)

    def _emit(self, t_ns, frame, y):
        self._out.publish(self._js.encode(t_ns, frame, y))
        if self._imu_out is not None:
            codec = self._imu_codecs.get(frame)
            if codec is None:
                codec = self._imu_codecs[frame] = ImuCodec(frame.decode('utf-8', 'replace'))
            self._imu_out.publish(codec.encode(t_ns, codec.roll(None, y[1])))


def _main_for(model, args=None):
    return run(lambda: InstrumentNode(model), args)


def main_gyrotachometer(args=None):
    """Executable ``gyrotachometer``."""
    return _main_for('gyrotachometer', args)


def main_gyrostabilizer(args=None):
    """Executable ``gyrostabilizer``."""
    return _main_for('gyrostabilizer', args)


def main_gyropendulum(args=None):
    """Executable ``gyropendulum``."""
    return _main_for('gyropendulum', args)


def main_gyrocompass(args=None):
    """Executable ``gyrocompass``."""
    return _main_for('gyrocompass', args)


def main(args=None):
    """``python -m gyro_nodes.nodes.instrument MODEL [--ros-args ...]``."""
    argv = list(sys.argv if args is None else args)

    plain = remove_ros_args(argv)[1:]
    if len(plain) != 1 or plain[0] not in MODELS:
        print(
            f'usage: python -m gyro_nodes.nodes.instrument {{{",".join(MODELS)}}} '
            '[--ros-args ...]',
            file=sys.stderr,
        )
        return 2
    return _main_for(plain[0], argv)


if __name__ == '__main__':
    raise SystemExit(main())
