"""The instruments of MODELS.md section 2 as ROS 2 nodes, driven by ``roll/imu``.

One node class, :class:`InstrumentNode`, serves the four models; the executables
``gyrotachometer``, ``gyrostabilizer``, ``gyropendulum`` and ``gyrocompass`` run it with
their model (``python -m gyro_nodes.nodes.instrument MODEL [--ros-args ...]`` too).

Topics
------
``roll/imu`` (in, sensor_msgs/Imu)
    The roll angle is the rotation about x of the orientation, the rate
    ``angular_velocity.x``. ``orientation_covariance[0] == -1`` (no orientation) marks the
    rate form: the instrument is then driven by the rate alone (``base='rate'``, only the
    gyrotachometer is defined there).
``roll/params`` (in, std_msgs/String JSON, latched)
    The roll's resolved parameters and sample step, from the roll generator. The core
    simulator is built with that step (``dt_s``) and that roll (its stationary law sets the
    instrument's initial state); without it the step is taken from the first two stamps.
``<node name>/output`` (out, sensor_msgs/JointState)
    ``name`` = the model's channels (MODELS.md section 4), ``position`` = their values,
    ``velocity`` and ``effort`` empty; the stamp of the roll sample.
``<node name>/imu`` (out, gyrotachometer only, sensor_msgs/Imu)
    The reading ``u_m`` as ``angular_velocity.x``; orientation and linear acceleration
    flagged as not provided.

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

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from gyro_nodes.core.errors import InfiniteVarianceError, ParameterError
from gyro_nodes.core.instruments import MODELS, make_instrument
from gyro_nodes.pipeline import InstrumentPipeline
from msgs_util.cdr import IMU_ANGULAR_VELOCITY_X as _RATE
from msgs_util.cdr import IMU_ORIENTATION_COV0 as _OCOV0
from msgs_util.cdr import ImuCodec, JointStateCodec, decode_imu
from msgs_util.convert import euler_angle

from ._common import QOS_DATA, QOS_LATCHED, ROLL_IMU, ROLL_PARAMS, parse_roll_info, run
from ._params import ParameterTable, Spec, core_spec, float_spec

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

#: Groups of alternative parameters (MODELS.md section 4), as member lists.
GROUPS = {
    'gyrotachometer': {'tacho': [['H', 'J0', 'c', 'b'], ['T', 'xi', 'k']]},
    'gyrostabilizer': {},
    'gyropendulum': {},
    'gyrocompass': {'k': [['k'], ['Tk']], 'n': [['n'], ['Tn']], 'zeta': [['zeta'], ['zeta_n']]},
}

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
        "body axis of the roll in the Imu: 'x', 'y' or 'z' (the angle is the Z-Y-X Euler "
        'angle about it, the rate angular_velocity on it, as replay --axis)',
        read_only=True,
    ),
]

_ROLL_KEYS = ('form', 'variance', 'mu', 'lam', 'amplitude', 'omega', 'phase')


def instrument_specs(model):
    """Parameter specs of a model: the core's declarations, then the node's own."""
    cls = MODELS[model]
    member = {n: g for g, lists in GROUPS[model].items() for m in lists for n in m}
    return [core_spec(n, p, member.get(n)) for n, p in cls.PARAMS.items()] + _NODE_SPECS


def _angle_about_x(x, y, z, w):
    """Roll angle of a quaternion (its Z-Y-X Euler angle of x, as msgs_util.euler_angle)."""
    return math.atan2(2.0 * (w * x + y * z), w * w - x * x - y * y + z * z)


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
        instrument under rate-form roll), ``malformed``, ``restarts``.
    roll_info : RollInfo or None
        The last ``roll/params`` record.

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
        self._pending = None
        self.roll_info = None
        values, inst = self._build(self._table.values)
        self._pipe = InstrumentPipeline(inst, values['max_gap_s'], log=self._log)
        self._axis = values['axis']
        self._axis_index = 'xyz'.index(self._axis)
        self.instrument = inst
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
        self.add_pre_set_parameters_callback(self._table.pre_set)
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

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
        if values['axis'] not in ('x', 'y', 'z'):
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

    def _on_set(self, params):
        try:
            self._pending = self._build(self._table.prospective(params))
        except (ParameterError, InfiniteVarianceError, ValueError) as e:
            self._pending = None
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        if self._pending is None:
            return
        (values, inst), self._pending = self._pending, None
        self._table.commit(params)
        self.instrument = inst
        self._pipe.configure(inst, values['max_gap_s'])
        self.get_logger().info(f'parameters now {inst.as_dict()}')

    # -- roll ---------------------------------------------------------------------
    def _on_roll_params(self, msg):
        try:
            info = parse_roll_info(msg.data)
        except (ValueError, KeyError, ParameterError) as e:
            self.get_logger().error(f'bad roll/params ignored: {e}')
            return
        if self.roll_info is not None and info.record == self.roll_info.record:
            return  # the same stream, delivered again
        self.roll_info = info
        self._pipe.set_roll(info.roll, info.dt_s)

    # -- samples ------------------------------------------------------------------
    def _on_imu(self, raw):
        try:
            t_ns, frame, d = decode_imu(raw)
        except (ValueError, struct.error) as e:
            self._pipe.malformed()
            self.get_logger().warning(f'malformed Imu skipped: {e}', throttle_duration_sec=5.0)
            return
        if d[_OCOV0] == -1.0:  # REP-145: no orientation, the rate form
            angle = None
        elif self._axis_index == 0:
            angle = _angle_about_x(d[0], d[1], d[2], d[3])
        else:
            angle = float(euler_angle((d[0], d[1], d[2], d[3]), self._axis))
        self._pipe.process_sample(t_ns, angle, d[_RATE + self._axis_index], self._emit, frame)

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
    from rclpy.utilities import remove_ros_args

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
