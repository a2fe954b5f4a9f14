"""Offline replay of a bag: the instruments and the error estimator on recorded roll.

``gyro-errors replay BAG --out OUT_BAG`` reads the roll messages of a bag (``sensor_msgs/Imu``)
in blocks (:meth:`msgs_util.BagReader.read_raw`, :func:`msgs_util.decode_imu_batch`), runs
them through the instruments' and the estimator's pipelines (:mod:`gyro_nodes.pipeline`, the
code the nodes run) and writes what a live run publishes into a new bag:
``<ns>/<model>/output`` (``sensor_msgs/JointState``), ``/diagnostics``
(``diagnostic_msgs/DiagnosticArray``) and ``/estimator/<ns>/<model>/<channel>``
(``std_msgs/Float64MultiArray``), with the estimator's ``publish_hz`` on the roll's time.
There is no ROS transport: the samples never leave numpy, and the replay runs hundreds of
times faster than real time.

Roll input. By default every Imu topic named ``roll/imu`` (in any namespace ``<ns>``) is a
ship; ``--imu-topic`` takes any Imu topic instead, e.g. a real IMU's, whose instruments are
then in the root namespace. The roll angle is the Z-Y-X Euler angle of the orientation about
``--axis`` (roll for ``x``, pitch for ``y``: :func:`msgs_util.euler_angle`, so a quaternion
with yaw and pitch in it still gives the roll), the rate the angular velocity on that axis;
``orientation_covariance[0] = -1`` marks rate-only samples (the rate form).

Roll parameters (for the theory and the instruments' initial state): the bag's
``<ns>/roll/params`` when recorded (each later record starts a new stream at its first
sample, the record's ``t0_ns``, as the nodes start it: the instruments restart there and the
estimator takes the new theory with fresh statistics before its first output); else
``--roll KEY=VALUE`` and the roll keys of ``--param-file`` (the section of
``<ns>/roll_generator``, e.g. ``/**``), with the step from ``rate_hz`` or from the first two
stamps. A bag of an onboard run holds the ``roll/identified`` records its estimator
received: by default the replay takes the theory from them, each from its log time on, as
the live estimator did (:mod:`gyro_nodes.offline.identified`); ``--reidentify`` ignores
them. A ship with neither ``roll/params`` nor ``roll/identified`` (nor ``--roll``) is
identified from its own samples (:func:`gyro_nodes.offline.identification.identify_ship`).
The output says where each ship's theory came from.

Instrument and estimator parameters (:mod:`gyro_nodes.offline.params`): the bag's
``<ns>/<model>/params`` and ``/error_estimator/params`` records (what the live nodes
published and the estimator recorded, :mod:`gyro_nodes.pipeline.param_records`): their start values
and every change during the run, applied at the samples where the live nodes applied them,
so that the replay of a recorded run gives its statistics and counts. A value of the ROS 2
parameter file (``--param-file``, sections matched to the node names ``<ns>/<model>`` and
``/error_estimator`` as ``--params-file`` matches them, wildcards ``*`` and ``**``) overrides
the bag's, at the start and in every change; what neither gives is the nodes' default. The
output says which value came from where, and the replay writes its own records into
``OUT_BAG``, so that a replay of it repeats the replay.

This module imports rclpy only to serialize the few diagnostics messages.
"""

import functools
import json
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import ParameterError
from ..core.instruments import MODELS
from ..core.roll import RollProcess
from ..pipeline import (
    EstimatorPipeline,
    InstrumentPipeline,
    RollInfo,
    parse_limits,
    parse_roll_info,
    spectrum_node_params,
)
from ..pipeline.param_records import (
    ESTIMATOR_SETTINGS,
    describe_stamps,
    params_record_json,
    rebuild_input,
    same_values,
)
from .identification import identify_ship, replay_theory
from .identified import load_recorded, origin, refresh_predictions
from .params import (
    ROLL_PARAM_KEYS,
    ParamFile,
    bag_records,
    estimator_plan,
    floats,
    instrument_plan,
    plan_instrument,
)
from .records import IMU, QOS_DATA, QOS_LATCHED, STRING, chunk_ns, find_roll_topics
from .replay_blocks import axis_of, flush_blocks, publish_statistics, ship_label

__all__ = ['ReplayResult', 'BadRecordError', 'replay_bag', 'ReplayPlan', 'open_bag', 'plan_replay',
           'plan_estimator', 'plan_ship', 'plan_roll', 'open_output', 'declare_topics',
           'run_replay', 'summarize']

_NS = 1_000_000_000
_JOINT_STATE = 'sensor_msgs/msg/JointState'
_DIAGNOSTICS = 'diagnostic_msgs/msg/DiagnosticArray'
_STATS = 'std_msgs/msg/Float64MultiArray'
_QOS_DEFAULT = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
                'durability': 'volatile'}


# ------------------------------------------------------------------------------------------
# parameter files
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# the replay
# ------------------------------------------------------------------------------------------
@dataclass
class _Ship:
    """One roll topic with its instruments."""

    imu_topic: str
    ns: str
    params_topic: str = None
    instruments: dict = field(default_factory=dict)   # model -> InstrumentPipeline
    inputs: dict = field(default_factory=dict)        # model -> EstimatorInput
    values: dict = field(default_factory=dict)        # model -> parameters
    log_t: list = field(default_factory=list)         # pending runs: log times, payloads
    payloads: list = field(default_factory=list)      # (rows arrays or lists of bytes)
    pending_out: dict = field(default_factory=dict)   # model -> [t, Y] not yet estimated
    roll_info: object = None
    axes: dict = field(default_factory=dict)          # model -> axis of its roll
    changes: dict = field(default_factory=dict)       # model -> [(after_ns, inst, values)]


@dataclass
class ReplayResult:
    """What :func:`replay_bag` did.

    Attributes
    ----------
    summaries : dict
        The estimator's final ``{'<ns>/<model>/<channel>': summary dict}``.
    instruments : dict
        ``'<ns>/<model>'`` -> the instrument pipeline's counts.
    roll_messages : int
        Imu messages read.
    written : dict
        Output topic -> messages written.
    seconds : float
        Wall time of the replay.
    roll_s : float
        Roll time covered (last stamp - first stamp).
    out : str
    params : dict
        Node -> ``{'values', 'sources', 'changes'}``: the start values of its parameters,
        where each came from (``bag``, ``file``, ``default``, ``command line``) and the number
        of changes replayed.
    sensors : dict
        Node -> ``{'params', 'sources', 'stamps', 'records'}`` of every motion sensor
        record of the bag (:mod:`gyro_nodes.pipeline.param_records`: how its stamps were
        made, ``stamps`` in words), the last one's; the records are copied into ``out``.
    stopped : str or None
        The signal that stopped the replay early (``'SIGTERM'``), None if it ran to the end.
    theory_origin : dict
        Ship namespace (``'/'`` for none) -> where its theory came from
        (:func:`gyro_nodes.offline.identified.origin`).
    """

    summaries: dict
    instruments: dict
    roll_messages: int
    written: dict
    seconds: float
    roll_s: float
    out: str
    theory: dict = None     # '<ns>/<model>/<channel>' -> theory_source, predicted_std, ...
    params: dict = field(default_factory=dict)
    sensors: dict = field(default_factory=dict)
    stopped: str = None
    theory_origin: dict = None  # ship namespace -> replay_identified.origin()


def _namespace(topic):
    if topic.endswith('roll/imu'):
        return topic[:-len('roll/imu')].rstrip('/')
    return ''


def _first_is_rate_only(reader, topic):
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import decode_imu_batch

    for m in reader.read_raw([topic]):
        return bool(decode_imu_batch([m.data], frame_ids=False).orientation_covariance[0, 0]
                    == -1.0)
    return False


def _steps_from_stamps(reader, topic):
    """The step of the first two finite samples with increasing stamps (s), or None."""
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import decode_imu_batch

    first = None
    for m in reader.read_raw([topic]):
        b = decode_imu_batch([m.data], frame_ids=False)
        if not (np.isfinite(b.angular_velocity).all() and np.isfinite(b.orientation).all()):
            continue
        t = int(b.stamp_ns[0])
        if first is not None and t > first:
            return (t - first) * 1e-9
        first = t
    return None


class _Output:
    """Batches for the output bag, written by :meth:`msgs_util.BagWriter.write_many`."""

    def __init__(self, writer):
        self.writer = writer
        self.batches = []
        self.written = {}

    def topic(self, name, type_name, qos):
        # msgs_util (0.4 s): loaded when a bag is read or written
        from msgs_util.qos import default_qos_profile, qos_profile_dict

        if name not in self.written:
            self.writer.add_topic(name, type_name, [qos_profile_dict({
                **default_qos_profile(), **qos})])
            self.written[name] = 0

    def add(self, topic, times, payloads):
        n = len(times)
        if n:
            self.batches.append((topic, np.asarray(times, dtype=np.int64), payloads))
            self.written[topic] += n

    def flush(self):
        if self.batches:
            self.writer.write_many(self.batches)
            self.batches = []


def _one_blas_thread(function):
    """Run ``function`` with BLAS on one thread (``threadpoolctl``), restored after.

    A replay is one thread of many small array operations; its few BLAS calls of any size
    (the compass theory's Kronecker-sum solve, about 250 unknowns) on several BLAS threads
    spin while the other core is busy: measured on the 2-core machine beside another job,
    a 15-minute replay took 4.8-5.6 s of CPU time with the default threads and 3.7-4.0 s
    with one (bench_replay.py).
    """

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        # loaded when it runs, so start-up stays fast
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api='blas'):
            return function(*args, **kwargs)

    return wrapper


@_one_blas_thread
def replay_bag(bag, out, *, imu_topic=None, axis=None, models=None, param_file=None,
               roll=None, publish_hz=None, copy_input=False, chunk_s=1.0, block=65536,
               progress=None, split=None, stop=None, reidentify=False):
    """Replay the roll of ``bag`` through the instruments and the estimator into ``out``.

    The steps, each a function below: :func:`open_bag`; :func:`plan_replay` (the estimator,
    each ship's roll, instruments, parameters and identifications); :func:`open_output` and
    :func:`declare_topics`; :func:`run_replay`; :func:`summarize`.

    Parameters
    ----------
    bag : str or os.PathLike
        The input bag (directory or ``.mcap``).
    out : str or os.PathLike
        The output bag directory (must not exist, or be empty).
    imu_topic : str, optional
        The Imu topic of the roll (default: every ``roll/imu``; see the module notes).
    axis : {'x', 'y', 'z'}, optional
        The body axis of the roll for every instrument; default: each instrument's recorded
        ``axis`` (parameter file, bag record), else ``x``.
    models : sequence of str, optional
        Default: for each roll topic, the instruments whose ``<ns>/<model>/output`` the bag
        holds, else the four models (the gyrotachometer alone under rate-only roll).
    param_file : ParamFile or str, optional
    roll : dict, optional
        Roll parameters (section-4 names) used when the bag has no ``roll/params``;
        they override the parameter file's.
    publish_hz : float, optional
        Rate of ``/diagnostics`` and the statistics topics on the roll's time (default
        the estimator's ``publish_hz``, 1 Hz).
    copy_input : bool
        Also copy the roll topics (Imu and ``roll/params``) into ``out``.
    chunk_s : float
        Log time spanned by a chunk of ``out`` (what a crash of a recorder would lose; here
        longer chunks compress better).
    block : int
        Roll samples decoded and simulated at once.
    progress : callable, optional
        ``progress(done_messages, total_messages)`` after each block.
    split : dict, optional
        Split and retention of ``out``: :class:`msgs_util.BagWriter` keyword arguments
        (``max_duration_ns``, ``max_size_bytes``, ``keep_files``, ``keep_bytes``).
    stop : gyro_nodes.nodes.stop.StopSignals, optional
        When it is requested, the replay ends after the block in progress and ``out`` is
        finished with what was replayed (``ReplayResult.stopped``).
    reidentify : bool
        Ignore the bag's ``roll/identified`` records (by default the theory of the ships
        they describe: :mod:`gyro_nodes.offline.identified`) and identify the roll of a ship
        without ``roll/params`` from its samples.

    Returns
    -------
    ReplayResult

    Raises
    ------
    ParameterError
        For a parameter the core refuses, an unknown model or topic.
    msgs_util.BagCorruptError
        If the input bag is damaged (the output is finished with what was replayed).
    """
    wall0 = time.perf_counter()
    params = _check_arguments(axis, models, param_file)
    reader = open_bag(bag)
    try:
        plan = plan_replay(reader, params, imu_topic=imu_topic, axis=axis, models=models,
                           roll=roll, publish_hz=publish_hz, reidentify=reidentify)
        output = open_output(out, chunk_s, split)
        try:
            declare_topics(output, reader, plan, copy_input)
            state = run_replay(reader, plan, output, copy_input=copy_input, block=block,
                               progress=progress, stop=stop)
        finally:
            output.writer.close()
        summaries = plan.estimator.summaries()
    finally:
        reader.close()
    return summarize(plan, state, output, summaries, time.perf_counter() - wall0, stop,
                     reidentify)


# ------------------------------------------------------------------------------------------
# the steps of replay_bag, in their order
# ------------------------------------------------------------------------------------------
def _check_arguments(axis, models, param_file):
    """The arguments checked before the bag is opened; returns the :class:`ParamFile`."""
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util.convert import axis_index

    if axis is not None:
        axis_index(axis)
    params = param_file if isinstance(param_file, ParamFile) else ParamFile(param_file)
    if models is not None:
        for m in models:
            if m not in MODELS:
                raise ParameterError('models', m, f'must be among {", ".join(MODELS)}')
    return params


def open_bag(bag):
    """The reader of the input bag (:class:`msgs_util.BagReader`)."""
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import BagReader

    return BagReader(bag)


@dataclass
class ReplayPlan:
    """What :func:`plan_replay` decided: the ships with their instruments, the estimator,
    each node's parameter plan and the changes to replay."""

    ships: dict                 # roll topic -> _Ship
    estimator: object           # EstimatorPipeline
    est_node: str
    plans: dict                 # node -> params.Plan
    est_changes: dict           # input label -> [(after_ns or None, apply)]
    period_ns: int              # of /diagnostics and the statistics topics
    recorded: dict              # ship namespace -> the recorded identifications it follows
    refused_ids: dict
    by_params: dict = field(default_factory=dict)   # roll/params topic -> _Ship
    sensors: dict = field(default_factory=dict)     # node -> [(log_ns, motion sensor record)]


def plan_replay(reader, params, *, imu_topic=None, axis=None, models=None, roll=None,
                publish_hz=None, reidentify=False):
    """Plan the replay of the bag of ``reader``: the estimator and its parameters
    (:func:`plan_estimator`), each ship's instruments and their parameters
    (:func:`plan_ship`), the recorded identifications the estimator followed
    (:func:`gyro_nodes.offline.identified.load_recorded`), the roll of a ship without
    ``roll/params`` (:func:`plan_roll`) and the estimator's recorded changes of settings."""
    roll_topics, types = find_roll_topics(reader.topics(), imu_topic)
    records = bag_records(reader, types)
    est_node, est_plan, estimator, period_ns = plan_estimator(records, params, publish_hz)
    plans = {est_node: est_plan}
    est_changes = {}
    ships = {topic: plan_ship(reader, topic, types, records, params, models, axis, estimator,
                              plans, est_changes)
             for topic in roll_topics}
    refused_ids = {}
    recorded = ({} if reidentify
                else load_recorded(reader, types, ships.values(), refused_ids))
    for ship in ships.values():
        if ship.params_topic is None:
            plan_roll(reader, ship, params, roll, axis or next(iter(ship.axes.values()), 'x'),
                      identify=ship.ns not in recorded)
    _plan_settings_changes(estimator, ships, est_plan, est_changes)
    sensors = {n: recs for n, recs in records.items() if recs[0][1].kind == 'motion_sensor'}
    return ReplayPlan(ships, estimator, est_node, plans, est_changes, period_ns, recorded,
                      refused_ids, {s.params_topic: s for s in ships.values() if s.params_topic},
                      sensors)


def plan_estimator(records, params, publish_hz):
    """The estimator's node name, plan (bag records, parameter file, defaults), pipeline and
    publication period (ns)."""
    est_node = next((n for n, recs in records.items()
                     if recs[0][1].kind == 'error_estimator'), '/error_estimator')
    est_plan = estimator_plan(params.params_for(est_node), records.get(est_node, ()))
    est_p = est_plan.values
    hz = float(publish_hz if publish_hz is not None else est_p['publish_hz'])
    if not (math.isfinite(hz) and hz > 0):
        raise ParameterError('publish_hz', hz, 'must be a finite number > 0')
    period_ns = max(1, int(round(_NS / hz)))
    estimator = EstimatorPipeline(
        est_p['window_s'], est_p['max_gap_s'], est_p['settle_s'], est_p['batch_factor'],
        list(est_p['limits']))
    return est_node, est_plan, estimator, period_ns


def plan_ship(reader, topic, types, records, params, models, axis, estimator, plans,
              est_changes):
    """The ship of roll topic ``topic``: its instruments (``models``, else those the bag
    recorded, else all four; the gyrotachometer alone under rate-only roll), each with its
    plan in ``plans`` and its input of ``estimator``, their recorded changes queued."""
    ns = _namespace(topic)
    ship = _Ship(topic, ns)
    pt = f'{ns}/roll/params'
    if types.get(pt) == STRING:
        ship.params_topic = pt
    chosen = models
    if chosen is None:        # the instruments recorded with this roll, else all
        chosen = [m for m in MODELS if types.get(f'{ns}/{m}/output') == _JOINT_STATE]
    if not chosen:
        rate_only = _first_is_rate_only(reader, topic)
        chosen = ['gyrotachometer'] if rate_only else list(MODELS)
    for model in chosen:
        node = f'{ns}/{model}'
        plan = instrument_plan(model, params.params_for(node), records.get(node, ()))
        if axis is not None:
            plan.values['axis'], plan.sources['axis'] = axis, 'command line'
        plans[node] = plan
        values = {k: plan.values[k] for k in MODELS[model].PARAMS}
        inst = plan_instrument(model, values)
        ship.instruments[model] = InstrumentPipeline(inst, plan.values['max_gap_s'])
        ship.axes[model] = axis_of(plan.values)
        label = ship_label(ns, model)
        inp = estimator.add_input(label, node)
        inp.set_model(model, values)
        ship.inputs[model] = inp
        ship.values[model] = values
        ship.pending_out[model] = []
        ship.changes[model] = []
        est_changes[label] = []
        for after, at, v in plan.changes:
            if axis is not None:
                v['axis'] = axis
            mv = {k: v[k] for k in MODELS[model].PARAMS}
            ship.changes[model].append((after, plan_instrument(model, mv), v))
            est_changes[label].append((at, _values_change(ship, model, mv)))
    return ship


def _plan_settings_changes(estimator, ships, est_plan, est_changes):
    """Queue the estimator's recorded changes of settings for every input; apply what comes
    before the first sample."""
    settings = dict(est_plan.values)
    for after, values in est_plan.changes:
        changed = any(values[k] != settings[k] for k in ESTIMATOR_SETTINGS)
        settings = values
        for label in est_changes:
            est_changes[label].append(
                (after.get(label), _settings_change(estimator, ships, label, values, changed)))
    _sort_changes(est_changes)


def open_output(out, chunk_s, split):
    """The output bag, as batches for its writer (:class:`_Output`)."""
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import BagWriter

    # zstd level -1 (its fast mode: 2-3 % larger than level 1, a quarter less time) and
    # metadata.yaml rewritten every 30 s of wall time (not 1 s): the bag is as
    # standard, its writing cheaper (docs/benchmarks.md; bench_replay.py)
    writer = BagWriter(out, chunk_duration_ns=chunk_ns(chunk_s), fsync=False,
                       compression_level=-1, metadata_period_ns=30 * _NS,
                       custom_data={'gyro_nodes': 'replay'}, **(split or {}))
    return _Output(writer)


def declare_topics(output, reader, plan, copy_input):
    """The topics of the output bag, with the records written before any sample: every
    node's parameters (:func:`_write_records`) and the recorded identifications."""
    ships, estimator = plan.ships, plan.estimator
    with output.writer.adding_topics():  # one metadata.yaml for all (BagWriter)
        _write_records(output, reader, ships, plan.plans, plan.est_node)
        _copy_sensor_records(output, reader, plan.sensors)
        for rec in {r.topic: r for r in plan.recorded.values()}.values():   # as recorded
            output.topic(rec.topic, STRING, _qos_of(reader, rec.topic, QOS_LATCHED))
            output.add(rec.topic, [t for t, _ in rec.raw], [d for _, d in rec.raw])
        output.flush()
        if copy_input:
            for ship in ships.values():
                output.topic(ship.imu_topic, IMU, _qos_of(reader, ship.imu_topic))
                if ship.params_topic:
                    output.topic(ship.params_topic, STRING,
                                 _qos_of(reader, ship.params_topic, QOS_LATCHED))
        for ship in ships.values():
            for model in ship.instruments:
                output.topic(f'{ship.ns}/{model}/output', _JOINT_STATE, QOS_DATA)
        output.topic('/diagnostics', _DIAGNOSTICS, _QOS_DEFAULT)
        for inp in estimator.inputs.values():
            for ch in inp.channels:
                output.topic(f'/estimator/{inp.label}/{ch}', _STATS, _QOS_DEFAULT)


def run_replay(reader, plan, output, *, copy_input=False, block=65536, progress=None,
               stop=None):
    """Read the roll in runs, simulate the instruments, estimate and publish, block by block
    (:func:`flush_blocks`), each new roll stream and change applied where the nodes applied it;
    returns the run's state (counts, first and last stamps)."""
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import decode_imu_batch, encode_joint_state_batch

    ships, estimator, by_params = plan.ships, plan.estimator, plan.by_params
    state = {'next_pub': None, 'last_pub': None, 'last_t': None, 'first_t': None,
             'count': 0}
    total = sum(t.count for t in reader.topics() if t.name in ships)

    state['changes'] = plan.est_changes
    state['taken'] = {}
    state['recorded'], state['predictions'] = plan.recorded, {}

    def flush():
        flush_blocks(ships, estimator, output, state, plan.period_ns, copy_input,
               decode_imu_batch, encode_joint_state_batch)
        if progress is not None:
            progress(state['count'], total)

    # the first roll/params of each ship before any sample (a recorder may have
    # logged it after the stream's first samples: log time = t0_ns = their stamp);
    # every later one from its stream's first sample on (_schedule_rolls)
    bad_rolls = {topic: _schedule_rolls(reader, ship, plan.est_changes)
                 for topic, ship in by_params.items()}
    _sort_changes(plan.est_changes)
    seen_rolls = dict.fromkeys(by_params, 0)
    wanted = list(ships) + list(by_params)
    pending = 0
    # runs of a topic; the roll's messages as rows of a uint8 array (one length)
    for topic, log_times, datas in reader.read_raw_runs(wanted, rows=True):
        ship = ships.get(topic)
        if ship is not None:
            ship.payloads.append(datas)
            ship.log_t.append(log_times)
            pending += len(datas)
            if pending >= block:
                flush()
                pending = 0
                if stop is not None and stop.requested:
                    break
            continue
        for log_time, data in zip(log_times.tolist(), datas):
            flush()
            pending = 0
            if seen_rolls[topic] == bad_rolls[topic][0]:
                raise bad_rolls[topic][1]          # what came before it is replayed
            seen_rolls[topic] += 1
            if copy_input:
                output.add(topic, [log_time], [data])
    flush()
    if plan.recorded:       # the final statistics: every recorded identification
        refresh_predictions(ships.values(), plan.recorded, None, state['predictions'])
    if state['last_t'] is not None and state['last_pub'] != state['last_t']:
        publish_statistics(estimator, output, state['last_t'])
    output.flush()
    return state


def summarize(plan, state, output, summaries, seconds, stop, reidentify):
    """The :class:`ReplayResult` of a finished replay."""
    ships = plan.ships
    instruments = {f'{s.ns}/{m}': dict(p.counts) for s in ships.values()
                   for m, p in s.instruments.items()}
    roll_s = (0.0 if state['first_t'] is None
              else (state['last_t'] - state['first_t']) * 1e-9)
    described = {node: {'values': dict(p.values), 'sources': dict(p.sources),
                        'changes': len(p.changes)} for node, p in plan.plans.items()}
    return ReplayResult(summaries, instruments, state['count'], dict(output.written), seconds,
                        roll_s, os.fspath(output.writer.path), replay_theory(ships, summaries),
                        params=described, sensors=_sensors(plan.sensors),
                        stopped=stop.name if stop is not None and stop.requested else None,
                        theory_origin={s.ns or '/': origin(s, plan.recorded, reidentify,
                                                          plan.refused_ids)
                                       for s in ships.values()})


def _sensors(sensors):
    """``ReplayResult.sensors``: the last record of each motion sensor."""
    out = {}
    for node, recs in sensors.items():
        rec = recs[-1][1]
        out[node] = {'params': dict(rec.params), 'sources': list(rec.record.get('sources') or []),
                     'stamps': describe_stamps(rec.params), 'records': len(recs)}
    return out


def _copy_sensor_records(output, reader, sensors):
    """The motion sensors' records into the output as recorded (the same text at the same log
    time), so that the replay's bag says how the roll's stamps were made."""
    # rclpy: loaded only to (de)serialize, so start-up stays fast
    from std_msgs.msg import String

    # msgs_util: only when records are written
    from msgs_util import serialize_message

    for node, recs in sensors.items():
        topic = f'{node}/params'
        output.topic(topic, STRING, _qos_of(reader, topic, QOS_LATCHED))
        output.add(topic, [t for t, _ in recs],
                   [serialize_message(String(data=json.dumps(r.record, sort_keys=True,
                                                             allow_nan=False)))
                    for _, r in recs])


def _values_change(ship, model, values):
    """The estimator input's side of an instrument's change (as the node applies it)."""
    def apply():
        inp = ship.inputs[model]
        if not same_values(inp.values, values):
            inp.set_values(values)
    return apply


def _settings_change(estimator, ships, label, values, rebuild):
    """A change of the estimator's settings, for input ``label`` (as the node applies it)."""
    def apply():
        estimator.limits = parse_limits(values['limits'])
        if not rebuild:
            return
        new = rebuild_input(estimator.inputs[label], values)
        estimator.inputs[label] = new
        for ship in ships.values():
            for model, inp in ship.inputs.items():
                if inp.label == label:
                    ship.inputs[model] = new
    return apply


def _write_records(output, reader, ships, plans, est_node):
    """The ``<node>/params`` records of the replay's nodes: the values it used (start values
    just before the first roll sample, each change at the sample it took effect at)."""
    # rclpy: loaded only to (de)serialize, so start-up stays fast
    from std_msgs.msg import String

    # msgs_util: only when records are written
    from msgs_util import serialize_message

    first = next(iter(reader.read_raw(list(ships))), None)
    t0 = (first.log_time_ns if first is not None else 1) - 1

    def write(topic, text, t):
        output.topic(topic, STRING, QOS_LATCHED)
        output.add(topic, [t], [serialize_message(String(data=text))])

    for ship in ships.values():
        for model in ship.instruments:
            node = f'{ship.ns}/{model}'
            plan = plans[node]
            extra = {'model': model, 'roll_params_topic': f'{ship.ns}/roll/params'}
            write(f'{node}/params', params_record_json(node, 'instrument', plan.values, seq=0,
                                                       after_ns=None, **extra), t0)
            for k, (after, at, v) in enumerate(plan.changes, 1):
                write(f'{node}/params', params_record_json(node, 'instrument', v, seq=k,
                                                           after_ns=after, **extra), at)
    plan = plans[est_node]
    write(f'{est_node}/params', params_record_json(est_node, 'error_estimator', plan.values,
                                                   seq=0, after_ns={}), t0)
    for k, (after, v) in enumerate(plan.changes, 1):
        t = max([a for a in after.values() if a is not None], default=t0)
        write(f'{est_node}/params', params_record_json(est_node, 'error_estimator', v, seq=k,
                                                       after_ns=after), t)
    output.flush()


def _qos_of(reader, topic, default=None):
    for t in reader.topics():
        if t.name == topic and t.qos_profiles:
            return t.qos_profiles[0]
    return default or QOS_DATA


def plan_roll(reader, ship, params, roll, axis='x', identify=True):
    """Roll law and step of a ship whose bag has no roll/params (CLI, parameter file), else
    the roll identified from the ship's own samples (:func:`.identification.identify_ship`) if
    ``identify`` (not when the bag's ``roll/identified`` records give the theory)."""
    section = params.params_for(f'{ship.ns}/roll_generator')
    given = {k: v for k, v in section.items() if k in ROLL_PARAM_KEYS + ('rate_hz',)}
    if section.get('form') == 'spectrum':     # the node's spectrum_* arrays
        given = {**spectrum_node_params(section),
                 **floats(given, ('rate_hz', 'noise_variance'))}
    else:
        given = floats(given, ROLL_PARAM_KEYS + ('rate_hz',))
    given.update(roll or {})
    rate_hz = given.pop('rate_hz', None)
    if not any(k in given for k in ROLL_PARAM_KEYS):
        if not identify:
            return
        info = identify_ship(reader, ship, axis)   # None (refused): no theory
        if info is not None:
            _set_roll(ship, info)
        return
    if 'lam' in given and 'nu' in given:
        given.pop('nu' if 'lam' in (roll or {}) else 'lam')
    law = RollProcess.from_params(given)
    dt = 1.0 / float(rate_hz) if rate_hz else _steps_from_stamps(reader, ship.imu_topic)
    if dt is None:
        return
    info = RollInfo(law, 1.0 / dt, dt, 0, 0, {'form': law.form, 'source': 'command line'})
    _set_roll(ship, info)


def _set_roll(ship, info):
    """A new roll stream for the instruments of ``ship`` and their estimator inputs."""
    ship.roll_info = info
    for model, pipe in ship.instruments.items():
        pipe.set_roll(info.roll, info.dt_s)
        ship.inputs[model].set_roll(info)


def _parse_roll_params(ship, data):
    # rclpy: loaded only to (de)serialize, so start-up stays fast
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    try:
        text = deserialize_message(bytes(data), String).data
    except Exception as e:  # noqa: BLE001 - rclpy's deserializer raises its own types
        raise BadRecordError(f'{ship.params_topic}: a record is not a std_msgs/String: '
                             f'{e}') from None
    try:
        return parse_roll_info(text)
    except ValueError as e:  # RollRecordError, the only failure of parse_roll_info
        raise BadRecordError(f'{ship.params_topic}: {e}') from None


def _schedule_rolls(reader, ship, est_changes):
    """Apply the first ``roll/params`` record of ``ship`` now, and queue every later new
    stream at its first sample (``t0_ns``), as the nodes take it: the instruments restart
    before their first sample with a stamp ``>= t0_ns``, the estimator's inputs take the
    new roll (theory, fresh statistics) before their first output of the new stream (the
    per-block loop, :func:`~gyro_nodes.offline.replay_blocks.flush_blocks`). A record
    equal to the one before it is the same stream delivered again.

    Returns
    -------
    tuple
        ``(index, BadRecordError)`` of the first record that cannot be used (the replay
        stops when it reaches it), else ``(None, None)``.
    """
    last = ship.roll_info
    for k, m in enumerate(reader.read_raw([ship.params_topic])):
        try:
            info = _parse_roll_params(ship, m.data)
        except BadRecordError as e:
            if k == 0:
                raise
            return k, e
        if last is not None and info.record == last.record:
            continue
        if k == 0:
            _set_roll(ship, info)
        else:
            after = int(info.t0_ns) - 1
            for model in ship.instruments:
                ship.changes[model].append((after, None, info))
                est_changes[ship_label(ship.ns, model)].append(
                    (after, _roll_change(ship, model, info)))
        last = info
    for model in ship.instruments:      # in stamp order with the parameter changes
        ship.changes[model].sort(key=lambda c: c[0])
    return None, None


def _roll_change(ship, model, info):
    """The estimator input's side of a new roll stream (as the node applies it)."""
    def apply():
        ship.roll_info = info
        ship.inputs[model].set_roll(info)
    return apply


def _sort_changes(est_changes):
    """Order each input's changes by stamp; apply those before the first sample."""
    for changes in est_changes.values():
        changes.sort(key=lambda c: -(2**63) if c[0] is None else c[0])
        while changes and changes[0][0] is None:     # before the first sample
            changes.pop(0)[1]()


class BadRecordError(ValueError):
    """A record of the bag that the replay cannot use (a bad ``roll/params``)."""


# ------------------------------------------------------------------------------------------
# roll bags
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# command line
# ------------------------------------------------------------------------------------------


