"""Onboard estimate of the instruments' dynamic errors: statistics, theory, diagnostics.

The node subscribes to the ``sensor_msgs/JointState`` outputs of instrument nodes (the
``inputs`` parameter), keeps a :class:`gyro_nodes.core.stats.ChannelStatistics` per channel
and publishes, at ``publish_hz`` on the node clock:

``/diagnostics`` (diagnostic_msgs/DiagnosticArray)
    One ``DiagnosticStatus`` per channel, named ``<instrument>/<channel>`` where
    ``<instrument>`` is the input topic without its ``/output`` suffix (e.g.
    ``roitenberg/gyrostabilizer/alpha``); ``hardware_id`` is the instrument node. Keys:
    ``samples``, ``rejected`` (and ``rejected_nonfinite``, ``rejected_out_of_order``,
    ``rejected_duplicate``, ``rejected_gap``, ``rejected_malformed``), ``restarts``,
    ``settling`` (good samples left out after a start, ``settle_s``), ``missed`` (samples
    missing inside accepted stamp steps: messages lost upstream),
    ``mean``, ``variance``, ``std``, ``ci95_mean_low``, ``ci95_mean_high``,
    ``ci95_variance_low``, ``ci95_variance_high``, ``n_eff``, ``batches``, ``batch_s``,
    ``window_samples``, ``window_mean``, ``window_std``, ``window_ci95_variance_low``,
    ``window_ci95_variance_high``, ``theory_mean``, ``theory_variance``, ``theory_std``,
    ``std_ratio`` (std / theory_std), ``warn_std``, ``error_std``, ``model``, ``roll``,
    ``theory_source`` (``declared``, ``identified`` or ``''``), ``predicted_mean``,
    ``predicted_variance``, ``predicted_std``, ``predicted_std_ci95_low``,
    ``predicted_std_ci95_high`` (the roll of ``identified_topic``, :mod:`._identified`);
    ``nan`` where undefined. Level: ERROR if the window std exceeds ``error_std``, WARN if
    it exceeds ``warn_std``, STALE before the first sample, else OK; with
    ``limits_on_predicted``, the predicted std is judged against the limits too (a
    ``forecast:`` in the message).
``estimator/<instrument>/<channel>`` (std_msgs/Float64MultiArray)
    The same statistics for plotting, ``data`` in the order of :data:`STAT_FIELDS`
    (``layout.dim[0].label`` lists them, comma-separated).

Theory. For every input the node reads the instrument's model and parameters with a
parameter client (parameters ``model``, ``roll_params_topic`` and the model's own), keeps
them current from ``/parameter_events``, and follows the instrument's ``roll/params``. The
theory of a channel (stationary mean and variance, :func:`gyro_nodes.core.stationary_stats`;
harmonic response under regular roll) is recomputed whenever either changes, and the
channel's statistics restart with a batch length from the theory
(:func:`channel_theory`). Samples that arrive before the first theory is known are kept
(up to a million per input, or 10 s) and go into the statistics once it is; after a change of the
instrument's parameters or of the roll the statistics start afresh (the process changed).

Bad samples (non-finite values, stamps out of order or repeated, the first sample after a
gap longer than ``max_gap_s``, a message whose names are not the instrument's channels)
are counted in ``rejected`` and never enter a statistic.

Logging (``bag_path``, default ``''``: off). The node records into a rosbag2 (MCAP) bag, with
:class:`msgs_util.BagWriter`, every topic it consumes (the instrument outputs, as received,
and the ``roll/params`` records it follows), its statistics topics and ``/diagnostics``, as it
publishes them, and the topics of ``bag_extra_topics`` (``'TOPIC'``, its type and QoS taken
from its publisher, or ``'TOPIC:pkg/msg/Type'``; e.g. the ``roll/imu`` of the ship, so that the
bag can be replayed). Log times are the header stamps of stamped messages (roll time),
``t0_ns`` for a ``roll/params`` record (the start of its stream, so that a replay takes it
before the stream's first sample), else the node clock. A chunk closes when its log times
span ``bag_chunk_s`` (default 1 s), and a timer flushes the chunk in progress every
``bag_chunk_s`` of wall time: a process killed with SIGKILL loses at most that much
(``gyro-errors bag recover``). SIGINT and SIGTERM finish the file (the handlers of
:func:`main`), as does destroying the node.

Limits (``limits``, string array), one entry per rule, the first whose pattern matches the
status name applies::

    '<pattern>: warn_std=<rad or model unit>, error_std=<...>'
    e.g. 'roitenberg/gyrostabilizer/alpha: warn_std=1.0e-3, error_std=2.0e-3'
         '*/deviation: error_std=0.05'        (fnmatch patterns; either key optional)
"""

import struct
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterEvent, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_parameter_events
from rclpy.validate_topic_name import validate_topic_name
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from gyro_nodes.core.errors import ParameterError
from gyro_nodes.core.instruments import MODELS
from gyro_nodes.core.stats import ChannelStatistics
from gyro_nodes.pipeline import (
    STAT_FIELDS,
    EstimatorInput,
    channel_theory,
    parse_limits,
    summary_status,
)
from msgs_util.cdr import decode_joint_state
from msgs_util.diagnostics import (
    Status,
    serialize_diagnostic_array,
    serialize_float64_multi_array,
)

from ._common import QOS_DATA, QOS_LATCHED, parse_roll_info, run
from ._params import ParameterTable, Spec, float_spec

__all__ = ['ErrorEstimatorNode', 'STAT_FIELDS', 'SPECS', 'channel_theory', 'parse_limits', 'main']

DEFAULT_INPUTS = [
    'gyrotachometer/output',
    'gyrostabilizer/output',
    'gyropendulum/output',
    'gyrocompass/output',
]

SPECS = [
    Spec(
        'inputs',
        list(DEFAULT_INPUTS),
        'JointState output topics of the instrument nodes '
        "(<node>/output; relative names resolve in this node's namespace)",
    ),
    float_spec(
        'publish_hz',
        1.0,
        'rate of /diagnostics and the statistics topics (Hz, node clock)',
        0.0,
        1000.0,
        low_open=True,
    ),
    float_spec(
        'window_s',
        600.0,
        'length of the sliding window of the window statistics and of the level (s)',
        0.0,
        low_open=True,
    ),
    float_spec('max_gap_s', 1.0, 'a stamp step longer than this is a gap (s)', 0.0, low_open=True),
    float_spec(
        'settle_s',
        0.0,
        'samples within this long after an instrument output starts '
        '(its first sample, or the first after a gap) are left out of the statistics '
        '(s; counted in settling)',
        0.0,
    ),
    float_spec(
        'batch_factor',
        20.0,
        'batches of the confidence intervals are this many correlation times of the theory long',
        1.0,
    ),
    Spec(
        'limits',
        [],
        "per-channel std limits, entries '<pattern>: warn_std=X, error_std=Y' "
        '(fnmatch pattern on <instrument>/<channel>; the first match applies)',
    ),
    Spec(
        'bag_path',
        '',
        'record the inputs, the roll/params followed, the statistics and /diagnostics into '
        "this rosbag2 (MCAP) directory (must not exist or be empty); '': no recording",
        read_only=True,
    ),
    float_spec(
        'bag_chunk_s',
        1.0,
        'longest log time in a bag chunk, and period of the flush timer (s of wall time): '
        'what a killed process may lose',
        0.0,
        3600.0,
        low_open=True,
        read_only=True,
    ),
    Spec(
        'bag_extra_topics',
        [],
        "more topics to record: 'TOPIC' (type and QoS of its publisher) or 'TOPIC:pkg/msg/Type'",
        read_only=True,
    ),
    Spec(
        'identified_topic',
        'roll/identified',
        'the identified roll (roll_identifier): the theory of instruments whose roll is not '
        "declared, a prediction beside it where it is; '': not followed",
        read_only=True,
    ),
    Spec(
        'limits_on_predicted',
        False,
        'judge warn_std/error_std on the predicted std too (a forecast for this sea)',
    ),
    Spec(
        'bag_fsync',
        True,
        'fsync each chunk of the bag (for power loss; a killed process loses no more without)',
        read_only=True,
    ),
]

_REPLAY_MAX = 1_000_000
_THEORY_WAIT_S = 10.0
_STATS_QOS = 10
_STAMPED = ('std_msgs/Header', 'builtin_interfaces/Time')  # first field: the log time


# ------------------------------------------------------------------------------------------
# the bag
# ------------------------------------------------------------------------------------------
class _BagLog:
    """The node's recording: a :class:`msgs_util.BagWriter` and the topics added to it."""

    def __init__(self, node, path, chunk_s, fsync):
        from msgs_util import BagWriter

        self.node = node
        self.path = path
        self.writer = BagWriter(
            path,
            chunk_duration_ns=int(round(chunk_s * 1e9)),
            fsync=fsync,
            custom_data={'gyro_nodes': f'error_estimator {node.get_fully_qualified_name()}'},
        )
        self.count = 0
        self._topics = set()

    def topic(self, name, type_name, qos):
        """Add topic ``name`` (once) with the QoS profile (or depth) it is offered with."""
        if name not in self._topics:
            self.writer.add_topic(
                name, type_name, [{'depth': qos} if isinstance(qos, int) else qos]
            )
            self._topics.add(name)

    def log_time(self, stamp_ns=None):
        """The stamp if there is one, else the node clock, else (sim time not yet received)
        the system clock."""
        if stamp_ns is not None and stamp_ns > 0:
            return stamp_ns
        now = self.node.get_clock().now().nanoseconds
        return now if now > 0 else time.time_ns()

    def write(self, name, data, stamp_ns=None):
        if self.writer.closed:
            return
        try:
            self.writer.write(name, data, self.log_time(stamp_ns))
        except (OSError, ValueError) as e:
            self.node.get_logger().error(f'bag {self.path}: recording stopped: {e}')
            self.close()
            return
        self.count += 1

    def flush(self):
        if not self.writer.closed:
            try:
                self.writer.flush()
            except (OSError, ValueError) as e:
                self.node.get_logger().error(f'bag {self.path}: recording stopped: {e}')
                self.close()

    def close(self):
        self.writer.close()


def _stamp_of(raw):
    """The stamp (ns) in the first 8 bytes after the encapsulation of a CDR message."""
    sec = int.from_bytes(raw[4:8], 'little', signed=True)
    return sec * 1_000_000_000 + int.from_bytes(raw[8:12], 'little')


class _Extra:
    """One topic of ``bag_extra_topics``: subscribed once its publisher (or type) is known."""

    def __init__(self, node, entry):
        topic, _, type_name = str(entry).partition(':')
        self.node = node
        self.topic = node.resolve_topic_name(topic.strip())
        self.type_name = type_name.strip() or None
        self.sub = None

    def poll(self):
        """Subscribe once a publisher is there: its type (if not given) and its QoS."""
        if self.sub is not None:
            return
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from msgs_util import message_class

        infos = self.node.get_publishers_info_by_topic(self.topic)
        if not infos:
            return
        type_name = self.type_name or infos[0].topic_type
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        qos = QoSProfile(
            depth=1 if latched else 1000,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        cls = message_class(type_name)
        fields = list(cls.get_fields_and_field_types().values())
        stamped = bool(fields) and fields[0] in _STAMPED
        bag = self.node._bag
        bag.topic(self.topic, type_name, qos)
        self.sub = self.node.create_subscription(
            cls,
            self.topic,
            lambda raw: bag.write(self.topic, raw, _stamp_of(raw) if stamped else None),
            qos,
            raw=True,
        )


# ------------------------------------------------------------------------------------------
# one input (an instrument's output topic)
# ------------------------------------------------------------------------------------------
class _Input:
    """The ROS side of one instrument output: subscription, parameter client, publishers.

    The samples go to a :class:`gyro_nodes.pipeline.EstimatorInput` (gate, settling,
    statistics, theory, summaries), the same code that replays a bag offline. Samples that
    arrive before the first theory is known are held (up to a million, or 10 s) and then
    handed on, so that they enter statistics with the theory's batches.
    """

    def __init__(self, node, topic):
        self.node = node
        self.topic = topic
        resolved = node.resolve_topic_name(topic)
        base = resolved[: -len('/output')] if resolved.endswith('/output') else resolved
        self.instrument_node = base
        label = topic[: -len('/output')] if topic.endswith('/output') else topic
        self.label = label.lstrip('/') or base.lstrip('/')
        self.pipe = EstimatorInput(
            self.label,
            base,
            window_s=node._window_s,
            max_gap_s=node._max_gap_s,
            settle_s=node._settle_s,
            batch_factor=node._batch_factor,
            log=node._log,
        )
        self.roll_topic = None
        self.publishers = {}
        self.client = None
        self._requested = False
        self._held = []  # samples waiting for the first theory: (t_ns, values)
        self._held_since = None
        self.sub = node.create_subscription(JointState, topic, self.on_message, QOS_DATA, raw=True)
        if node._bag is not None:
            node._bag.topic(self.sub.topic_name, 'sensor_msgs/msg/JointState', QOS_DATA)

    # the pipeline's state, for the node and its tests
    counts = property(lambda self: self.pipe.counts)
    theory = property(lambda self: self.pipe.theory)
    values = property(lambda self: self.pipe.values)
    model = property(lambda self: self.pipe.model)
    channels = property(lambda self: self.pipe.channels)
    roll_info = property(lambda self: self.pipe.roll_info)
    gate = property(lambda self: self.pipe.gate)
    rejected = property(lambda self: self.pipe.rejected)
    restarts = property(lambda self: self.pipe.restarts)

    @property
    def held(self):
        """Samples held until the first theory."""
        return len(self._held or ())

    @property
    def theory_known(self):
        return bool(self.pipe.theory) or self.pipe.theory_error is not None

    def destroy(self):
        """Destroy the subscription, publishers and service clients of this input."""
        node = self.node
        node.destroy_subscription(self.sub)
        for pub in self.publishers.values():
            node.destroy_publisher(pub)
        if self.client is not None:
            for name in (
                'get_parameter',
                'list_parameter',
                'set_parameter',
                'get_parameter_types',
                'describe_parameters',
                'set_parameters_atomically',
            ):
                client = getattr(self.client, f'_{name}_client', None)
                if client is not None:
                    node.destroy_client(client)

    # -- configuration ------------------------------------------------------------------
    def poll(self):
        """Ask the instrument node for its model and parameters (until it answers); hand on
        the held samples once there is a theory, or after waiting too long for it."""
        if self._held and (
            self.theory_known or time.monotonic() - self._held_since > _THEORY_WAIT_S
        ):
            self._release()
        if self._requested:
            return
        if self.client is None:
            self.client = AsyncParameterClient(self.node, self.instrument_node)
        if not self.client.services_are_ready():
            return
        self._requested = True
        fut = self.client.get_parameters(['model', 'roll_params_topic'])
        fut.add_done_callback(self._on_model)

    def _on_model(self, fut):
        try:
            values = [parameter_value_to_python(v) for v in fut.result().values]
        except Exception as e:  # noqa: BLE001 - a failed service call: ask again later
            self.node.get_logger().warning(f'{self.instrument_node}: parameters: {e}')
            self._requested = False
            return
        model, roll_topic = (values + [None, None])[:2]
        if model not in MODELS:
            self.node.get_logger().error(
                f'{self.instrument_node} has model {model!r}, not one of {", ".join(MODELS)}:'
                ' no theory'
            )
            return
        self.pipe.set_model(model)
        self._make_publishers()
        names = list(MODELS[model].PARAMS)
        fut2 = self.client.get_parameters(names)
        fut2.add_done_callback(lambda f: self._on_values(f, names))
        self.roll_topic = roll_topic or self.instrument_node.rsplit('/', 1)[0] + '/roll/params'
        self.node._follow_roll(self.roll_topic)

    def _on_values(self, fut, names):
        try:
            values = [parameter_value_to_python(v) for v in fut.result().values]
        except Exception as e:  # noqa: BLE001
            self.node.get_logger().warning(f'{self.instrument_node}: parameters: {e}')
            self._requested = False
            return
        self.pipe.set_values(dict(zip(names, values, strict=True)))
        self._after_theory()

    def on_parameter_event(self, event):
        changes = {
            p.name: parameter_value_to_python(p.value)
            for p in list(event.new_parameters) + list(event.changed_parameters)
        }
        if self.pipe.change_values(changes):
            self._after_theory()

    def on_roll(self, info):
        if self.pipe.roll_info is not None and info.record == self.pipe.roll_info.record:
            return  # the same stream, delivered again
        self.pipe.set_roll(info)
        self._after_theory()

    def _after_theory(self):
        if self._held and self.theory_known:
            self._release()

    def _make_publishers(self):
        for ch in self.pipe.channels or ():
            if ch not in self.publishers:
                self.publishers[ch] = self.node.create_publisher(
                    Float64MultiArray, f'estimator/{self.label}/{ch}', _STATS_QOS
                )

    # -- samples ------------------------------------------------------------------------
    def on_message(self, raw):
        pipe = self.pipe
        bag = self.node._bag
        try:
            t_ns, names, pos = decode_joint_state(raw)
        except (ValueError, struct.error):
            if bag is not None:
                bag.write(self.sub.topic_name, raw)
            pipe.malformed(None)
            return
        if bag is not None:
            bag.write(self.sub.topic_name, raw, t_ns)
        if pipe.channels is None:
            pipe.set_channels(n.decode('utf-8', 'replace') for n in names)
            self._make_publishers()
        if names != pipe.channel_bytes:
            pipe.malformed(t_ns)
            return
        if self._held is not None and not self.theory_known:
            if not self._held:
                self._held_since = time.monotonic()
            if len(self._held) < _REPLAY_MAX:
                self._held.append((t_ns, pos))
                return
            self._release()
        pipe.process_sample(t_ns, pos)

    def _release(self):
        """Hand the held samples to the pipeline; from now on no sample is held."""
        held, self._held = self._held, None
        for t_ns, pos in held:
            self.pipe.process_sample(t_ns, pos)

    def summaries(self, limits):
        """``{status name: dict}`` of every channel (see the module's key list)."""
        return self.pipe.summaries(limits)


# ------------------------------------------------------------------------------------------
# the node
# ------------------------------------------------------------------------------------------
class ErrorEstimatorNode(Node):
    """Statistics of the instruments' outputs against the theory, on ``/diagnostics``.

    Parameters
    ----------
    node_name : str, optional
    **kwargs
        Passed to :class:`rclpy.node.Node`.

    Raises
    ------
    ParameterError
        At start-up, for a parameter that is refused (the message names it).
    """

    def __init__(self, node_name='error_estimator', **kwargs):
        super().__init__(node_name, **kwargs)
        self._table = ParameterTable(self, SPECS)
        self._inputs = {}
        self._rolls = {}
        self._pending = None
        self._bag = None
        values = self._table.values
        built = self._build(values)
        if values['bag_path']:
            try:
                self._bag = _BagLog(
                    self, values['bag_path'], values['bag_chunk_s'], values['bag_fsync']
                )
            except OSError as e:  # it exists and is not empty, no permission...
                raise ParameterError('bag_path', values['bag_path'], str(e)) from None
        self._configure(built)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', _STATS_QOS)
        self._extras = [_Extra(self, e) for e in values['bag_extra_topics']] if self._bag else []
        self._flush_timer = None
        if self._bag is not None:
            self._flush_timer = self.create_timer(
                values['bag_chunk_s'], self._bag.flush, clock=self._steady_clock()
            )
            self.get_logger().info(f'recording into {values["bag_path"]}')
        self.create_subscription(
            ParameterEvent,
            '/parameter_events',
            self._on_parameter_event,
            qos_profile_parameter_events,
        )
        self._identified = None
        if values['identified_topic']:
            from ._identified import IdentifiedFollower

            self._identified = IdentifiedFollower(self, values['identified_topic'])
        self._poll_timer = self.create_timer(0.2, self._poll, clock=self._steady_clock())
        self._timer = None
        self._restart_timer()
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

    def _log(self, level, text, throttle=False):
        log = getattr(self.get_logger(), level)
        if throttle:
            log(text, throttle_duration_sec=5.0)
        else:
            log(text)

    @staticmethod
    def _steady_clock():
        from rclpy.clock import Clock, ClockType

        return Clock(clock_type=ClockType.STEADY_TIME)

    # -- parameters ---------------------------------------------------------------------
    def _build(self, values):
        self._table.check(values)
        inputs = list(values['inputs'])
        if not inputs:
            raise ParameterError('inputs', inputs, 'give at least one instrument output topic')
        if len(set(inputs)) != len(inputs):
            raise ParameterError('inputs', inputs, 'a topic is given twice')
        for topic in inputs:
            try:
                validate_topic_name(topic)
            except Exception as e:  # noqa: BLE001 - rclpy raises its own exception types
                raise ParameterError('inputs', topic, f'not a valid topic name: {e}') from None
        limits = parse_limits(values['limits'])
        ChannelStatistics(values['window_s'])
        for entry in values['bag_extra_topics']:
            topic = str(entry).partition(':')[0].strip()
            try:
                validate_topic_name(topic)
            except Exception as e:  # noqa: BLE001
                raise ParameterError('bag_extra_topics', entry, f'not a topic: {e}') from None
        return values, inputs, limits

    def _configure(self, built):
        values, inputs, limits = built
        old = dict(self._values) if hasattr(self, '_values') else {}
        self._values = dict(values)
        self._limits = limits
        self._window_s = float(values['window_s'])
        self._max_gap_s = float(values['max_gap_s'])
        self._batch_factor = float(values['batch_factor'])
        self._settle_s = float(values['settle_s'])
        rebuild = any(
            old.get(k) != values[k] for k in ('window_s', 'max_gap_s', 'batch_factor', 'settle_s')
        )
        for topic in list(self._inputs):
            if topic not in inputs or rebuild:
                self._inputs.pop(topic).destroy()
        for topic in inputs:
            if topic not in self._inputs:
                self._inputs[topic] = _Input(self, topic)
        for inp in self._inputs.values():
            inp.pipe.limits_on_predicted = bool(values['limits_on_predicted'])

    def _on_set(self, params):
        try:
            self._pending = self._build(self._table.prospective(params))
        except ParameterError as e:
            self._pending = None
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        if self._pending is None:
            return
        pending, self._pending = self._pending, None
        self._table.commit(params)
        self._configure(pending)
        if any(p.name == 'publish_hz' for p in params):
            self._restart_timer()

    def _restart_timer(self):
        if self._timer is not None:
            self.destroy_timer(self._timer)
        self._timer = self.create_timer(1.0 / self._values['publish_hz'], self.publish_now)

    # -- discovery ----------------------------------------------------------------------
    def _poll(self):
        for inp in self._inputs.values():
            inp.poll()
        for extra in self._extras:
            extra.poll()
        if self._identified is not None:
            self._identified.poll()

    def _follow_roll(self, topic):
        if topic in self._rolls:
            info = self._rolls[topic][1]
            if info is not None:
                for inp in self._inputs.values():
                    if inp.roll_topic == topic:
                        inp.on_roll(info)
            return
        sub = self.create_subscription(
            String, topic, lambda m: self._on_roll(topic, m), QOS_LATCHED
        )
        self._rolls[topic] = [sub, None]

    def _on_roll(self, topic, msg):
        try:
            info = parse_roll_info(msg.data)
        except (ValueError, KeyError, ParameterError) as e:
            self.get_logger().error(f'bad {topic} ignored: {e}')
            return
        self._rolls[topic][1] = info
        if self._bag is not None:
            from msgs_util import serialize_message

            name = self._rolls[topic][0].topic_name
            self._bag.topic(name, 'std_msgs/msg/String', QOS_LATCHED)
            self._bag.write(name, serialize_message(msg), info.t0_ns)
        for inp in self._inputs.values():
            if inp.roll_topic == topic:
                inp.on_roll(info)

    def _on_parameter_event(self, event):
        for inp in self._inputs.values():
            if inp.instrument_node == event.node:
                inp.on_parameter_event(event)

    # -- output -------------------------------------------------------------------------
    def summaries(self):
        """``{'<instrument>/<channel>': dict}`` of every channel seen so far."""
        out = {}
        for inp in self._inputs.values():
            out.update(inp.summaries(self._limits))
        return out

    @property
    def inputs(self):
        return dict(self._inputs)

    def publish_now(self):
        """Publish ``/diagnostics`` and the statistics topics now (and record them).

        The messages are built from the summary dicts by :mod:`msgs_util.diagnostics`, as the
        offline replay builds them, and published serialized.

        Returns
        -------
        bytes
            The serialized ``DiagnosticArray``.
        """
        stamp_ns = self.get_clock().now().nanoseconds
        bag = self._bag
        statuses = []
        for inp in self._inputs.values():
            for name, d in inp.summaries(self._limits).items():
                statuses.append(Status(*summary_status(name, d)))
                ch = name.rsplit('/', 1)[1]
                data = serialize_float64_multi_array([d[k] for k in STAT_FIELDS], STAT_FIELDS)
                pub = inp.publishers[ch]
                pub.publish(data)
                if bag is not None:
                    bag.topic(pub.topic_name, 'std_msgs/msg/Float64MultiArray', _STATS_QOS)
                    bag.write(pub.topic_name, data, stamp_ns)
        arr = serialize_diagnostic_array(stamp_ns, statuses)
        self._diag_pub.publish(arr)
        if bag is not None:
            bag.topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', _STATS_QOS)
            bag.write('/diagnostics', arr, stamp_ns)
        return arr

    @property
    def bag(self):
        """The :class:`msgs_util.BagWriter` of ``bag_path`` (None when not recording)."""
        return None if self._bag is None else self._bag.writer

    @property
    def recording_ready(self):
        """Whether every topic of ``bag_extra_topics`` is subscribed (True when not recording)."""
        return all(e.sub is not None for e in self._extras)

    def close_bag(self):
        """Finish the bag file now (idempotent; safe from a signal handler)."""
        if self._bag is not None:
            self._bag.close()

    def destroy_node(self):
        """Finish the bag, stop the prediction worker, then destroy the node."""
        self.close_bag()
        if getattr(self, '_identified', None) is not None:
            self._identified.shutdown()
        return super().destroy_node()


def _finish_bag_on_signals(node):
    """SIGINT and SIGTERM: finish ``node``'s bag at once, then stop as Ctrl-C does.

    These replace rclpy's handlers (which would only shut the context down). A signal that
    arrives inside a write of the bag finishes the file when that write returns
    (:meth:`msgs_util.BagWriter.close`), never in the middle of a record.
    """
    import signal

    def handler(signum, frame):
        node.close_bag()
        raise KeyboardInterrupt(signal.Signals(signum).name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return node


def main(args=None):
    """Executable ``error_estimator``; SIGINT and SIGTERM finish its bag before it exits."""
    return run(lambda: _finish_bag_on_signals(ErrorEstimatorNode()), args)


if __name__ == '__main__':
    raise SystemExit(main())
