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
    ``std_ratio`` (std / theory_std), ``warn_std``, ``error_std``, ``model``, ``roll``;
    the interval's checks ``batch_lag1`` (lag-1 autocorrelation of the batch values),
    ``batch_lag1_limit``, ``batch_auto`` (1: automatic batches, no theory), ``tau_bias_s``
    (the bias correction applied), ``ci95_check`` (``ok``, ``lag1``: batches correlated,
    ``auto``: batches not checked against a correlation time, ``none``: no interval);
    health: ``good_age_s`` (time since the last good sample), ``window_received``,
    ``window_rejected``, ``window_rejected_share``, ``stale_s``, ``warn_rejected_share``,
    ``error_rejected_share``, ``rejected_bad_roll_params``, ``roll_error`` (why the last
    ``roll/params`` record was refused), ``last_rejection``, ``topic_token``;
    ``theory_source`` (``declared``, ``identified`` or ``''``), ``predicted_mean``,
    ``predicted_variance``, ``predicted_std``, ``predicted_std_ci95_low``,
    ``predicted_std_ci95_high`` (the roll of ``identified_topic``, :mod:`._identified`);
    ``nan`` where undefined. Level (:func:`gyro_nodes.pipeline.summary_status`; the message gives
    every reason): STALE before the first sample and after ``stale_s`` without a good
    sample; ERROR if the window std exceeds ``error_std`` or the window's rejected share
    ``error_rejected_share``; WARN for ``warn_std``, ``warn_rejected_share``, an interval
    that fails its lag-1 check or comes from automatic batches, or a refused ``roll/params``
    record; with ``limits_on_predicted``, the predicted std is judged against the limits
    too (a ``forecast:`` in the message); else OK. The window and the health are taken at
    the present: the input's latest stamp, advanced by the node clock since that message
    arrived.
``estimator/<instrument>/<channel>`` (std_msgs/Float64MultiArray)
    The same statistics for plotting, ``data`` in the order of :data:`STAT_FIELDS`
    (``layout.dim[0].label`` lists them, comma-separated).

Theory. For every input the node follows the instrument's latched ``<instrument>/params``
record (model, parameters, ``roll_params_topic``: :mod:`gyro_nodes.pipeline.param_records`) and the
``roll/params`` it names. The theory of a channel (stationary mean and variance,
:func:`gyro_nodes.core.stationary_stats`; harmonic response under regular roll) is
recomputed whenever either changes, and the channel's statistics restart with a batch length
from the theory (:func:`channel_theory`). A change of the instrument's parameters takes
effect at the output where the instrument made it (the record's ``after_ns``), whatever the
order in which the record and the outputs arrive, so that a replay of the bag repeats the
run. Samples that arrive before the first theory is known are kept (up to a million per
input, or 10 s) and go into the statistics once it is; after a change of the instrument's
parameters or of the roll the statistics start afresh (the process changed). A change of
the estimator's own ``window_s``, ``max_gap_s``, ``settle_s`` or ``batch_factor`` restarts
every input's statistics and counts at once; the node publishes its parameters, with the
stamp of each input's last output before the change, on ``error_estimator/params``.

Health. The node keeps the ``<instrument>/input`` statuses that the instruments publish on
``/diagnostics`` (:meth:`ErrorEstimatorNode.health`; :mod:`gyro_nodes.pipeline.health`), and
marks the statuses of an input STALE when its instrument sent no output for ``stale_s``
(wall time).

Bad samples (non-finite values, stamps out of order or repeated, the first sample after a
gap longer than ``max_gap_s``, a message whose names are not the instrument's channels or
whose positions are not one per name) are counted in ``rejected`` and never enter a
statistic. Channel names that are not topic name tokens (``left-wheel``) are mapped to
tokens for the statistics topics (:func:`gyro_nodes.pipeline.validate.topic_tokens`); names that
cannot be mapped (given twice, or colliding) make every message of the input malformed,
with the reason. A bad ``roll/params`` record is refused with its reason (counted, logged
throttled, ``roll_error`` on ``/diagnostics``), and the roll in use is kept.

Logging (``bag_path``, default ``''``: off). The node records into a rosbag2 (MCAP) bag, with
:class:`msgs_util.BagWriter`, every topic it consumes (the instrument outputs, as received,
the ``roll/params`` and ``<instrument>/params`` records it follows, the latter at the log time
of the output after which it applied them, the ``roll/identified`` messages of
``identified_topic`` at the node clock of their arrival), its own
``error_estimator/params`` records, its statistics topics and ``/diagnostics``, as it
publishes them, and the topics of
``bag_extra_topics`` (``'TOPIC'``, its type and QoS taken from its publisher, or
``'TOPIC:pkg/msg/Type'``; e.g. the ``roll/imu`` of the ship, so that the bag can be
replayed). Log times are the header stamps of stamped messages (roll time),
``t0_ns`` for a ``roll/params`` record (the start of its stream, so that a replay takes it
before the stream's first sample), else the node clock. A chunk closes when its log times
span ``bag_chunk_s`` (default 1 s), and a timer flushes the chunk in progress every
``bag_chunk_s`` of wall time: a process killed with SIGKILL loses at most that much
(``gyro-errors bag recover``). SIGINT and SIGTERM finish the file (the spin of :func:`main`
stops between callbacks), as does destroying the node. Splitting (``bag_max_duration_s``,
``bag_max_size_mb``), retention (``bag_keep_mb``, ``bag_keep_files``), ``{time}`` in
``bag_path``, clock steps and disk errors: :mod:`gyro_nodes.nodes._bag_params`; the
recording's status is ``<node>/bag`` on ``/diagnostics``.

Limits (``limits``, string array), one entry per rule, the first whose pattern matches the
status name applies::

    '<pattern>: warn_std=<rad or model unit>, error_std=<...>'
    e.g. 'roitenberg/gyrostabilizer/alpha: warn_std=1.0e-3, error_std=2.0e-3'
         '*/deviation: error_std=0.05'        (fnmatch patterns; either key optional)
"""

import collections
import math
import struct
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_topic_name import validate_topic_name
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, String

from gyro_nodes.core.errors import ParameterError
from gyro_nodes.core.instruments import MODELS
from gyro_nodes.core.stats import ChannelStatistics
from gyro_nodes.pipeline import (
    BATCH_FACTOR_MIN,
    HEALTH_DEFAULTS,
    STAT_FIELDS,
    EstimatorInput,
    channel_theory,
    check_health,
    parse_limits,
    summary_status,
)
from gyro_nodes.pipeline.health import HEALTH_SUFFIX, parse_health
from gyro_nodes.pipeline.param_records import (
    ESTIMATOR_SETTINGS,
    ChangeQueue,
    parse_params_record,
    rebuild_input,
    same_values,
)
from msgs_util import message_class, serialize_message
from msgs_util.cdr import decode_joint_state
from msgs_util.diagnostics import (
    Status,
    serialize_diagnostic_array,
    serialize_float64_multi_array,
)

from . import _bag_params
from ._common import QOS_DATA, QOS_LATCHED, parse_roll_info, run
from ._params import ParameterCallbacks, ParameterTable, ParamsRecordPublisher, Spec, float_spec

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
        'batches of the confidence intervals are this many correlation times of the theory '
        f'long (at least {BATCH_FACTOR_MIN:g}: shorter ones make the 95 % interval cover less)',
        BATCH_FACTOR_MIN,
    ),
    float_spec(
        'stale_s',
        HEALTH_DEFAULTS['stale_s'],
        'a channel with no good sample for this long (stamp time), or an input whose '
        'instrument sent nothing for this long (wall time), is STALE (s)',
        0.0,
        low_open=True,
    ),
    float_spec(
        'warn_rejected_share',
        HEALTH_DEFAULTS['warn_rejected_share'],
        'WARN when more than this share of the samples in the window is rejected',
        0.0,
        1.0,
        low_open=True,
    ),
    float_spec(
        'error_rejected_share',
        HEALTH_DEFAULTS['error_rejected_share'],
        'ERROR when more than this share of the samples in the window is rejected',
        0.0,
        1.0,
        low_open=True,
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
        'gyrocompass_topic',
        'heading/gyrocompass',
        "the installed gyrocompass's heading (sensor_msgs/Imu, motion_sensor): its measured "
        "error against reference_topic, the channel measured/gyrocompass/heading_error; '': off",
        read_only=True,
    ),
    Spec(
        'reference_topic',
        'heading/reference',
        'the reference heading (the INS) the gyrocompass is measured against',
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
    # splitting and retention (gyro_nodes.nodes._bag_params): 0 is off
    *_bag_params.SPECS,
]

_REPLAY_MAX = 1_000_000
_THEORY_WAIT_S = 10.0
#: Held samples handed on per poll (every 0.2 s) and per message while a hold is released.
_RELEASE_PER_CALL = 2000
_RELEASE_PER_MESSAGE = 8
_STATS_QOS = 10
_STAMPED = ('std_msgs/Header', 'builtin_interfaces/Time')  # first field: the log time


# ------------------------------------------------------------------------------------------
# the bag
# ------------------------------------------------------------------------------------------
class _BagLog(_bag_params.BagLog):
    """The node's recording (:class:`gyro_nodes.nodes._bag_params.BagLog`)."""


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
    """The ROS side of one instrument output: subscriptions, publishers, the bag records.

    The samples go to a :class:`gyro_nodes.pipeline.EstimatorInput` (gate, settling,
    statistics, theory, summaries), the same code that replays a bag offline. The
    instrument's model and parameters come from its latched ``<instrument>/params`` record
    (:mod:`gyro_nodes.pipeline.param_records`), and a change takes effect at the sample where
    the instrument made it (:class:`~gyro_nodes.pipeline.param_records.ChangeQueue`). Samples
    that arrive before the first theory is known are held (up to a million, or 10 s) and then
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
            **node._health,
        )
        self._arrival_ns = None  # node clock at the message with the latest stamp
        self.roll_topic = None
        self.publishers = {}
        self.changes = ChangeQueue()
        self.last_ns = None  # stamp of the last output taken in
        self.last_wall = None  # time.monotonic() of the last output received
        self.messages = 0  # outputs received, over every rebuild of the pipeline
        self.health = None  # the instrument's <instrument>/input status, as received
        self._record = None  # the last params record received (its text)
        self._unlogged = []  # params records waiting for the first sample's stamp
        self._held = collections.deque()  # samples waiting for the first theory: (t_ns, values)
        self._held_since = None
        self._releasing = False  # the held samples are being handed on
        self.sub = node.create_subscription(JointState, topic, self.on_message, QOS_DATA, raw=True)
        self.params_sub = node.create_subscription(
            String, f'{base}/params', self.on_params, QOS_LATCHED
        )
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
        """Destroy the subscriptions and publishers of this input."""
        node = self.node
        self.flush_records()
        node.destroy_subscription(self.sub)
        node.destroy_subscription(self.params_sub)
        for pub in self.publishers.values():
            node.destroy_publisher(pub)

    # -- configuration ------------------------------------------------------------------
    def poll(self):
        """Hand on the held samples once there is a theory, or after waiting too long."""
        if self._held and (
            self._releasing
            or self.theory_known
            or time.monotonic() - self._held_since > _THEORY_WAIT_S
        ):
            self._release()

    def rebuild(self, settings):
        """New estimator settings: a fresh pipeline that keeps the model, parameters, roll."""
        self.pipe = rebuild_input(self.pipe, settings, self.node._log)

    def on_params(self, msg):
        """An ``<instrument>/params`` record: applied now, or at the sample it belongs to."""
        if msg.data == self._record:
            return  # the same record, delivered again
        try:
            rec = parse_params_record(msg.data)
            if rec.kind != 'instrument' or rec.model not in MODELS:
                raise ValueError(f'not an instrument record (kind {rec.kind}, model {rec.model})')
        except (ValueError, TypeError, KeyError) as e:
            self.node.get_logger().error(f'{self.instrument_node}/params: bad record: {e}')
            return
        self._record = msg.data
        values = {n: rec.params.get(n, math.nan) for n in MODELS[rec.model].PARAMS}
        roll_topic = rec.record.get('roll_params_topic')

        def apply():
            self._apply_record(rec.model, values, roll_topic)

        if self.pipe.model is None or self.pipe.values is None:  # the start values
            apply()
            at = rec.after_ns
        elif rec.after_ns is None or (self.last_ns is not None and self.last_ns >= rec.after_ns):
            at = self.last_ns  # a restarted instrument, or a record later than its samples
            apply()
        else:
            at = rec.after_ns
            self.changes.add(at, apply)
        self._log_record(msg, at)

    def _apply_record(self, model, values, roll_topic):
        pipe = self.pipe
        if pipe.model != model:
            pipe.set_model(model, values)
            self._make_publishers()
        elif not same_values(pipe.values, values):
            pipe.set_values(values)
        roll_topic = roll_topic or self.instrument_node.rsplit('/', 1)[0] + '/roll/params'
        if roll_topic != self.roll_topic:
            self.roll_topic = roll_topic
            self.node._follow_roll(roll_topic)
        self._after_theory()

    def _log_record(self, msg, at_ns):
        bag = self.node._bag
        if bag is None:
            return

        name = self.params_sub.topic_name
        bag.topic(name, 'std_msgs/msg/String', QOS_LATCHED)
        if at_ns is None or self.last_ns is None:
            self._unlogged.append((serialize_message(msg), at_ns))
        else:
            bag.write(name, serialize_message(msg), at_ns)

    def flush_records(self, first_ns=None):
        """Write the records that waited for the first sample: just before its stamp."""
        bag = self.node._bag
        if not self._unlogged or bag is None:
            return
        for data, at in self._unlogged:
            if first_ns is not None:
                t = first_ns - 1 if at is None else min(at, first_ns - 1)
            else:
                t = at
            bag.write(self.params_sub.topic_name, data, t)
        self._unlogged = []

    def on_roll(self, info):
        """A ``roll/params`` record: a new stream from its first sample (``t0_ns``) on."""
        if self.pipe.roll_info is not None and info.record == self.pipe.roll_info.record:
            return  # the same stream, delivered again

        def apply():
            self.pipe.set_roll(info)
            self._after_theory()

        # outputs of the old stream may still be on their way: the new roll (theory, fresh
        # statistics) applies before the first output of the new stream, as in a replay
        if self.pipe.roll_info is None or self.last_ns is None or self.last_ns >= info.t0_ns:
            apply()
        else:
            self.changes.add(info.t0_ns - 1, apply)

    def _after_theory(self):
        if self._held and self.theory_known:
            self._release()

    def _make_publishers(self):
        tokens = self.pipe.tokens or {}
        for ch in self.pipe.channels or ():
            if ch not in self.publishers:
                self.publishers[ch] = self.node.create_publisher(
                    Float64MultiArray, f'estimator/{self.label}/{tokens[ch]}', _STATS_QOS
                )

    def now_ns(self, clock_ns):
        """The present on this input's stamp axis: its latest stamp, advanced by the node
        clock's time since that message arrived (so that a silent input ages)."""
        seen = self.pipe.last_seen_ns
        if seen is None or self._arrival_ns is None or clock_ns <= 0:
            return seen  # (sim time not received yet: no clock to age by)
        return seen + max(0, clock_ns - self._arrival_ns)

    # -- samples ------------------------------------------------------------------------
    def on_message(self, raw):
        self.last_wall = time.monotonic()
        self.messages += 1
        bag = self.node._bag
        try:
            t_ns, names, pos = decode_joint_state(raw)
        except (ValueError, struct.error):
            if bag is not None:
                bag.write(self.sub.topic_name, raw)
            self.pipe.malformed(None)
            return
        if self._unlogged:
            self.flush_records(t_ns)
        if bag is not None:
            bag.write(self.sub.topic_name, raw, t_ns)
        if self.changes:
            self.changes.before(t_ns)
        self._take(t_ns, names, pos)
        self.last_ns = t_ns
        if self.changes:
            self.changes.after(t_ns)

    def _take(self, t_ns, names, pos):
        pipe = self.pipe
        seen = pipe.last_seen_ns
        if seen is None or t_ns > seen:
            clock_ns = self.node.get_clock().now().nanoseconds
            self._arrival_ns = clock_ns if clock_ns > 0 else None
        fresh = pipe.channels is None
        if not pipe.accept_message(t_ns, names, pos):
            return
        if fresh:
            self._make_publishers()
        if self._held is not None:
            if self._releasing:
                # behind the held samples, in stamp order; each message hands on more held
                # samples than it adds, so the backlog drains while the input goes on
                self._held.append((t_ns, pos))
                self._drain(_RELEASE_PER_MESSAGE)
                return
            if not self.theory_known:
                if not self._held:
                    self._held_since = time.monotonic()
                if len(self._held) < _REPLAY_MAX:
                    self._held.append((t_ns, pos))
                    return
            self._release()
            if self._held is not None:
                self._held.append((t_ns, pos))
                return
        pipe.process_sample(t_ns, pos)

    def _release(self, limit=_RELEASE_PER_CALL):
        """Start handing the held samples to the pipeline, ``limit`` now and the rest in
        later calls (:meth:`poll`, each message), so that a long hold (10 s at 1 kHz) never
        stalls the executor; once drained no sample is held again."""
        self._releasing = True
        self._drain(limit)

    def _drain(self, limit):
        held = self._held
        process = self.pipe.process_sample
        for _ in range(min(limit, len(held))):
            t_ns, pos = held.popleft()
            process(t_ns, pos)
        if not held:
            self._held = None

    def release_all(self):
        """Hand on every held sample now (the node's final summaries, a closing estimator)."""
        if self._held:
            self._release(len(self._held))

    def summaries(self, limits, now_ns=None, stale_s=math.inf):
        """``{status name: dict}`` of every channel (see the module's key list), the window
        anchored at ``now_ns`` (default: this input's present, :meth:`now_ns`); STALE too when
        the instrument sent nothing for ``stale_s`` (wall time)."""
        if now_ns is None:
            now_ns = self.now_ns(self.node.get_clock().now().nanoseconds)
        out = self.pipe.summaries(limits, now_ns)
        quiet = math.nan if self.last_wall is None else time.monotonic() - self.last_wall
        if quiet > stale_s:
            for d in out.values():
                d['level'] = 3
                d['message'] = f'stale: no output of {self.instrument_node} for {quiet:.1f} s'
        return out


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
        self._bag = None
        self._after = {}  # label -> last stamp taken in before the last change of settings
        values = self._table.values
        built = self._build(values)
        if values['bag_path']:
            self._bag = _BagLog.from_values(self, values)
        self._configure(built)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', _STATS_QOS)
        self._extras = [_Extra(self, e) for e in values['bag_extra_topics']] if self._bag else []
        self._flush_timer = None
        if self._bag is not None:
            self._flush_timer = self.create_timer(
                values['bag_chunk_s'], self._bag.flush, clock=self._steady_clock()
            )
            self.get_logger().info(f'recording into {self._bag.path}')
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self._identified = None
        if values['identified_topic']:
            # the identified follower: only when the node is made
            from ._identified import IdentifiedFollower

            self._identified = IdentifiedFollower(self, values['identified_topic'])
        self._heading = None
        if values['gyrocompass_topic'] and values['reference_topic']:
            self._follow_headings(
                values['gyrocompass_topic'],
                values['reference_topic'],
                values['max_gap_s'],
                values['window_s'],
            )
        self._poll_timer = self.create_timer(0.2, self._poll, clock=self._steady_clock())
        self._timer = None
        self._restart_timer()
        self._record = ParamsRecordPublisher(
            self, 'error_estimator', self._table, after=lambda: dict(self._after)
        )
        self._publish_record()
        self._callbacks = ParameterCallbacks(self, self._table, self._build, self._apply)

    def _log(self, level, text, throttle=False):
        log = getattr(self.get_logger(), level)
        if throttle:
            log(text, throttle_duration_sec=5.0)
        else:
            log(text)

    @staticmethod
    def _steady_clock():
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
        check_health(values)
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
        self._health = {k: float(values[k]) for k in HEALTH_DEFAULTS}
        self._stale_s = self._health['stale_s']
        rebuild = old and any(
            old.get(k) != values[k] for k in (*ESTIMATOR_SETTINGS, *HEALTH_DEFAULTS)
        )
        for topic in list(self._inputs):
            if topic not in inputs:
                self._inputs.pop(topic).destroy()
        self._after = {}
        for inp in self._inputs.values():
            self._after[inp.label] = inp.last_ns
            if rebuild:
                inp.rebuild(values)
        for topic in inputs:
            if topic not in self._inputs:
                self._inputs[topic] = _Input(self, topic)
                self._after[self._inputs[topic].label] = None
        for inp in self._inputs.values():
            inp.pipe.limits_on_predicted = bool(values['limits_on_predicted'])

    def _apply(self, built, params):
        self._configure(built)
        if any(p.name == 'publish_hz' for p in params):
            self._restart_timer()
        self._publish_record([p.name for p in params if p.name in self._table.specs])

    def _publish_record(self, changed=()):
        """``<node>/params`` (and into the bag): the settings and where they took effect."""
        text = self._record.publish(changed)
        if self._bag is not None:
            name = self._record.pub.topic_name
            self._bag.topic(name, 'std_msgs/msg/String', QOS_LATCHED)
            self._bag.write(name, serialize_message(String(data=text)))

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
        except ValueError as e:  # RollRecordError: the only failure of parse_roll_info
            self.get_logger().error(
                f'bad {topic} record refused (the roll in use is kept): {e}',
                throttle_duration_sec=5.0,
            )
            for inp in self._inputs.values():
                if inp.roll_topic == topic:
                    inp.pipe.bad_roll(e)
            return
        self._rolls[topic][1] = info
        if self._bag is not None:
            name = self._rolls[topic][0].topic_name
            self._bag.topic(name, 'std_msgs/msg/String', QOS_LATCHED)
            self._bag.write(name, serialize_message(msg), info.t0_ns)
        for inp in self._inputs.values():
            if inp.roll_topic == topic:
                inp.on_roll(info)

    def _follow_headings(self, gyro_topic, ref_topic, max_gap_s, window_s):
        """The measured gyrocompass channel (:mod:`gyro_nodes.pipeline.heading_error`)."""
        # the measured heading error: only when headings are followed
        from gyro_nodes.pipeline.heading_error import RunningHeadingError
        from msgs_util.cdr import decode_imu
        from msgs_util.convert import euler_angle

        self._heading = RunningHeadingError(max(float(max_gap_s), 5.0), float(window_s))
        self._heading_pub = None

        def on(add):
            def callback(raw):
                try:
                    t_ns, _, d = decode_imu(raw)
                except (ValueError, struct.error):
                    return
                if d[12] > 0.0:  # the yaw not measured (REP-145 by variance)
                    return
                add(t_ns, float(euler_angle(d[0:4], 'z')))

            return callback

        self.create_subscription(Imu, gyro_topic, on(self._heading.add_gyro), QOS_DATA, raw=True)
        self.create_subscription(
            Imu, ref_topic, on(self._heading.add_reference), QOS_DATA, raw=True
        )

    def heading_status(self):
        """The measured gyrocompass channel's ``Status`` fields, or None before any sample."""
        # the measured heading error: only when its status is asked
        from gyro_nodes.pipeline.heading_error import MEASURED_GYROCOMPASS

        h = self._heading
        if h is None or (not h.pending and h.t0_ns is None and not h.ref):
            return None
        d = h.summary()
        if d['samples'] == 0:
            level, message = 3, 'no aligned sample yet (the gyrocompass and the reference)'
        else:
            level = 0
            message = f'std {math.degrees(d["std"]):.3g} deg over {d["samples"]} samples, '
            if math.isnan(d['latency_s']):
                message += 'latency not estimated yet (fewer than 20 samples)'
            else:  # the iterated regression of the offline analysis, with its interval
                message += (
                    f'latency {d["latency_s"]:.3g} s [{d["latency_ci95_low"]:.3g}, '
                    f'{d["latency_ci95_high"]:.3g}], std '
                    f'{math.degrees(d["corrected_std"]):.3g} deg without it'
                )
        return MEASURED_GYROCOMPASS, level, message, self.get_fully_qualified_name(), d

    def _on_diagnostics(self, msg):
        """Keep the ``<instrument>/input`` statuses of the inputs' instruments."""
        for st in msg.status:
            if st.name.endswith(HEALTH_SUFFIX):
                for inp in self._inputs.values():
                    if st.hardware_id == inp.instrument_node:
                        inp.health = parse_health(st)
                        # an instrument deriving the rate: its sampled path is another
                        derived = inp.health.get('rate_derived', 0)
                        if isinstance(derived, int) and derived > 0:
                            inp.pipe.set_rate_derived(True)

    # -- output -------------------------------------------------------------------------
    def summaries(self, now_ns=None):
        """``{'<instrument>/<channel>': dict}`` of every channel seen so far.

        ``now_ns``: the present of the windows, on the stamp axis (default: each input's
        own, its latest stamp aged by the clock since it arrived; never before the latest
        stamp). The window statistics depend on it: a present past the last sample's bin
        completes that bin, and its group enters the window's batches.
        """
        out = {}
        for inp in self._inputs.values():
            out.update(inp.summaries(self._limits, now_ns=now_ns, stale_s=self._stale_s))
        return out

    def release_held(self):
        """Hand on now every sample held for a theory (before the final summaries of a run)."""
        for inp in self._inputs.values():
            inp.release_all()

    def health(self):
        """``{label: dict}``: the last ``<instrument>/input`` status of every input's
        instrument (:func:`gyro_nodes.pipeline.health.parse_health`; None where none came yet)."""
        return {inp.label: inp.health for inp in self._inputs.values()}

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
            prefix = len(inp.label) + 1
            now_ns = inp.now_ns(stamp_ns)
            for name, d in inp.summaries(self._limits, now_ns, self._stale_s).items():
                statuses.append(Status(*summary_status(name, d)))
                pub = inp.publishers.get(name[prefix:])
                if pub is None:  # the input's own status: nothing usable arrived
                    continue
                data = serialize_float64_multi_array([d[k] for k in STAT_FIELDS], STAT_FIELDS)
                pub.publish(data)
                if bag is not None:
                    bag.topic(pub.topic_name, 'std_msgs/msg/Float64MultiArray', _STATS_QOS)
                    bag.write(pub.topic_name, data, stamp_ns)
        hs = self.heading_status()
        if hs is not None:
            # the measured heading error: only when it is published
            from gyro_nodes.pipeline.heading_error import HEADING_ERROR_FIELDS

            statuses.append(Status(*hs))
            if self._heading_pub is None:
                self._heading_pub = self.create_publisher(
                    Float64MultiArray, f'estimator/{hs[0]}', _STATS_QOS
                )
            d = hs[4]
            self._heading_pub.publish(
                serialize_float64_multi_array(
                    [float(d[k]) for k in HEADING_ERROR_FIELDS], HEADING_ERROR_FIELDS
                )
            )
        if bag is not None:
            statuses.append(Status(*bag.status()))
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
            if not self._bag.writer.closed:
                for inp in self._inputs.values():
                    inp.flush_records()
            self._bag.close()

    def destroy_node(self):
        """Finish the bag, stop the prediction worker, then destroy the node."""
        self.close_bag()
        if getattr(self, '_identified', None) is not None:
            self._identified.shutdown()
        return super().destroy_node()


def main(args=None):
    """Executable ``error_estimator``; SIGINT and SIGTERM finish its bag before it exits
    (the spin stops between two callbacks, then the node is destroyed: :func:`run`)."""
    return run(ErrorEstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
