"""What a report shows, read from a bag of the suite or a roll record, as plain arrays.

:func:`load_input` reads a bag written by the suite (the demo, the estimator's logging, an
offline replay, ``roll-bag``), any bag with an Imu roll topic, or a CSV roll record
(``t_s,roll_rad[,roll_rate_rad_s]``) into a :class:`ReportData`:

- per ship (roll topic ``<ns>/roll/imu``): the roll samples and its declared law
  (``<ns>/roll/params``);
- per estimator channel (``/estimator/<ns>/<model>/<channel>``): the published statistics
  over time (the fields of :data:`gyro_nodes.pipeline.STAT_FIELDS`, read from the labels of
  the message itself);
- per instrument (``<ns>/<model>/output``): the output samples;
- per estimator input: the rejection counters and restarts over time, from
  ``/diagnostics``.

Bulk decoding. The output and statistics topics are decoded without rclpy: every message of
one topic has the same layout (the same names, frame id and counts), so the first message is
deserialized by rclpy, the place of its float64 block found in its bytes, and the same block
of every other message of that length and prefix is read as one numpy view; a message whose
bytes before the block differ from the first one's is deserialized by rclpy. This keeps the
report of an hour of the demo within a few seconds (``benchmarks/bench_report.py``).
"""

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

__all__ = ['ReportData', 'Ship', 'Channel', 'Health', 'load_input', 'read_csv_roll']

_NS = 1_000_000_000
_IMU = 'sensor_msgs/msg/Imu'
_JOINT_STATE = 'sensor_msgs/msg/JointState'
_STATS = 'std_msgs/msg/Float64MultiArray'
_STRING = 'std_msgs/msg/String'
_DIAGNOSTICS = 'diagnostic_msgs/msg/DiagnosticArray'


@dataclass
class Ship:
    """One roll stream.

    Attributes
    ----------
    ns : str
        Its namespace (``''`` for the root or a CSV record).
    topic : str or None
        The Imu topic (None for a CSV record).
    t_s : ndarray
        Times of the samples, s from the first one.
    angle, rate : ndarray
        Roll angle (rad, nan where the sample is rate-only) and rate (rad/s).
    roll : RollProcess or None
        The declared law (last ``roll/params`` record), None when the bag has none.
    rate_hz : float or None
        The declared sample rate.
    record : dict
        The ``roll/params`` record as recorded.
    t0_ns : int
        Stamp of the first sample.
    notes : list of str
    headings : dict
        ``'heading/gyrocompass'``, ``'heading/reference'``, ``'roll/imu'`` ->
        ``(t_ns, yaw_rad)``: the ship's headings where the input has a gyrocompass
        (an imported log), for its measured error.
    """

    ns: str
    topic: str = None
    t_s: np.ndarray = None
    angle: np.ndarray = None
    rate: np.ndarray = None
    roll: object = None
    rate_hz: float = None
    record: dict = field(default_factory=dict)
    t0_ns: int = 0
    notes: list = field(default_factory=list)
    headings: dict = field(default_factory=dict)

    @property
    def base(self):
        """The variable the instruments follow: ``'rate'`` for rate-only roll, else angle."""
        if self.roll is not None:
            return 'rate' if self.roll.form == 'rate' else 'angle'
        if self.angle is not None and self.angle.size and np.isnan(self.angle).all():
            return 'rate'
        return 'angle'

    @property
    def signal(self):
        """The samples of :attr:`base` (rad or rad/s)."""
        return self.rate if self.base == 'rate' else self.angle


@dataclass
class Channel:
    """One estimator channel ``<ns>/<model>/<channel>``.

    Attributes
    ----------
    name, ns, model, channel : str
    t_s : ndarray
        Times of the published statistics, s from the report's time origin.
    stats : dict
        field -> ndarray of its published values (``std``, ``ci95_variance_low``...).
    values : ndarray or None
        The instrument's output samples of this channel (None when not in the bag).
    values_t_s : ndarray or None
    """

    name: str
    ns: str
    model: str
    channel: str
    t_s: np.ndarray
    stats: dict
    values: np.ndarray = None
    values_t_s: np.ndarray = None

    def last(self, key):
        """The last published value of ``key`` (nan if never published)."""
        v = self.stats.get(key)
        return float(v[-1]) if v is not None and v.size else math.nan


@dataclass
class Health:
    """Rejections and restarts of one estimator input over time (from ``/diagnostics``).

    Attributes
    ----------
    label : str
        ``<ns>/<model>``.
    t_s : ndarray
    counts : dict
        ``rejected_<reason>``, ``restarts``, ``samples`` -> ndarray (cumulative).
    """

    label: str
    t_s: np.ndarray
    counts: dict


@dataclass
class ReportData:
    """Everything a report draws, as arrays.

    Attributes
    ----------
    source : str
        The input path.
    kind : str
        ``'suite'`` (estimator statistics in it), ``'roll'`` (a roll record only) or
        ``'empty'``.
    t0_ns : int
        Time origin of every ``t_s`` (the first message's log time).
    ships : dict
        ns -> :class:`Ship`.
    channels : dict
        ``<ns>/<model>/<channel>`` -> :class:`Channel`, in the bag's order.
    health : dict
        ``<ns>/<model>`` -> :class:`Health`.
    status : dict
        ``<ns>/<model>/<channel>`` -> the key-values (str) of its last ``/diagnostics``
        status, with ``level`` and ``message``.
    messages : int
        Messages read.
    notes : list of str
        What the input lacks, said once for the page.
    sensors : dict
        Motion sensor node -> its record's JSON object (kind ``motion_sensor``,
        :mod:`gyro_nodes.pipeline.param_records`: how the stamps were made), the last of the
        bag's; for logger files, the reader's settings as ``import`` would record them.
    """

    source: str
    kind: str = 'empty'
    t0_ns: int = 0
    ships: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    health: dict = field(default_factory=dict)
    messages: int = 0
    notes: list = field(default_factory=list)
    status: dict = field(default_factory=dict)
    sensors: dict = field(default_factory=dict)

    def instruments(self):
        """``{(ns, model): [channel names]}`` of the channels, in order."""
        out = {}
        for c in self.channels.values():
            out.setdefault((c.ns, c.model), []).append(c.channel)
        return out


# ------------------------------------------------------------------------------------------
# CSV
# ------------------------------------------------------------------------------------------
def read_csv_roll(path):
    """Read a CSV roll record ``t_s,roll_rad[,roll_rate_rad_s]`` (header line required).

    Uses the identification's reader (:func:`gyro_nodes.offline.records.read_csv`)
    when it is there, so that the report accepts what ``identify`` accepts; otherwise numpy's text
    reader on the same header (a few lines: the format is three named float columns).

    Returns
    -------
    (t_s, angle, rate) : ndarrays; ``rate`` is None when the record has no rate column.

    Raises
    ------
    ValueError
        If the header lacks ``t_s`` or ``roll_rad``, or a value is not a number.
    """
    reader = _identify_csv_reader()
    if reader is not None:
        rec = reader(path)
        t, a, r = _record_arrays(rec)
        return t, a, r
    with open(path, encoding='utf-8') as f:
        header = f.readline().strip()
    names = [h.strip() for h in header.split(',')]
    if 't_s' not in names or 'roll_rad' not in names:
        raise ValueError(f'{path}: the header should be t_s,roll_rad[,roll_rate_rad_s], got '
                         f'{header!r}')
    try:
        table = np.loadtxt(path, delimiter=',', skiprows=1, ndmin=2)
    except ValueError as e:
        raise ValueError(f'{path}: {e}') from None
    if table.shape[1] != len(names):
        raise ValueError(f'{path}: {table.shape[1]} columns, the header names {len(names)}')
    col = {n: table[:, i] for i, n in enumerate(names)}
    return col['t_s'], col['roll_rad'], col.get('roll_rate_rad_s')


def _identify_csv_reader():
    try:
        # loaded when it runs, so start-up stays fast
        from ..offline.records import read_csv
    except ImportError:
        return None
    return read_csv


def _record_arrays(rec):
    if isinstance(rec, tuple):
        t, a = rec[0], rec[1]
        r = rec[2] if len(rec) > 2 else None
    else:
        t = getattr(rec, 't_s')
        a = getattr(rec, 'theta', None)
        if a is None:
            a = getattr(rec, 'roll_rad', None)
        r = getattr(rec, 'rate', getattr(rec, 'roll_rate_rad_s', None))
    t = np.asarray(t, dtype=float)
    a = np.asarray(a, dtype=float)
    return t, a, (None if r is None else np.asarray(r, dtype=float))


# ------------------------------------------------------------------------------------------
# bags
# ------------------------------------------------------------------------------------------
def _is_bag(path):
    p = os.fspath(path)
    return os.path.isdir(p) or p.endswith('.mcap')


def load_input(path):
    """Read a bag or a CSV roll record into a :class:`ReportData`.

    Raises
    ------
    FileNotFoundError
        If there is nothing at ``path``.
    ValueError
        If a CSV record is malformed, or ``path`` is neither a bag nor a ``.csv``.
    msgs_util.BagCorruptError
        If the bag is damaged (``gyro-errors bag recover`` rebuilds it).
    """
    if isinstance(path, (list, tuple)):
        if len(path) == 1:
            return load_input(path[0])
        return _load_logs([os.fspath(x) for x in path])
    p = os.fspath(path)
    if not os.path.exists(p):
        raise FileNotFoundError(f'{p}: no such file or directory')
    if p.lower().endswith('.csv'):
        return _load_csv(p)
    if not _is_bag(p):
        # loaded when it runs (the NMEA library), so start-up stays fast
        from ..offline.nmea_log import is_logger_file

        if is_logger_file(p):
            return _load_logs([p])
        raise ValueError(f'{p}: not a bag (a directory or .mcap), a .csv roll record nor a '
                         'logger file of NMEA sentences')
    return _load_bag(p)


def _load_logs(paths):
    """Logger files of the ship's sensors (:mod:`gyro_nodes.offline.nmea_log`): one ship."""
    # msgs_util and the logger files: only when logger files are read
    from msgs_util.convert import euler_angle

    # the logger files' reader: only when logger files are read
    from ..offline.nmea_log import ATTITUDE_TOPIC, read_log_headings, read_logs

    for p in paths:
        if not os.path.isfile(p):
            raise FileNotFoundError(f'{p}: no such file')
    log = read_logs(paths)
    data = ReportData(', '.join(paths), kind='roll')
    if ATTITUDE_TOPIC not in log.topics:
        data.kind = 'empty'
        data.notes.append('the logs have no attitude sentence the reader accepted')
        return data
    t_ns, v = log.topics[ATTITUDE_TOPIC]
    angle = np.asarray(euler_angle(v[:, 0:4], 'x'), dtype=float).reshape(-1)
    cov = v[:, 16:25]
    rate = np.where((cov[:, 0] == -1.0) | (cov[:, 0] == np.inf), np.nan, v[:, 13])
    data.t0_ns = int(t_ns[0])
    ship = Ship('', ATTITUDE_TOPIC, (t_ns - t_ns[0]) * 1e-9, angle, rate, t0_ns=int(t_ns[0]))
    ship.notes.append("logger files of the ship's sensors: no declared roll law")
    ship.headings = read_log_headings(log)
    data.ships[''] = ship
    data.messages = int(sum(c['lines'] for c in log.counts.values()))
    # the records' format: only when logger files are read
    from ..pipeline.param_records import motion_sensor_record_json

    # the record import would write (the reader's settings: stamps, latency, talkers)
    rec = json.loads(motion_sensor_record_json(
        '/motion_sensor', [f'file://{p}' for p in paths], stamp=log.stamp,
        latency_s=log.latency_s, frame_id='base_link', **log.settings))
    data.sensors[rec['node']] = rec
    return data


def _load_csv(path):
    t, a, r = read_csv_roll(path)
    data = ReportData(os.fspath(path), kind='roll')
    ok = np.isfinite(t) & np.isfinite(a)
    if not ok.all():
        data.notes.append(f'{int((~ok).sum())} rows with a non-finite time or angle left out')
    t, a = t[ok], a[ok]
    r = None if r is None else r[ok]
    if t.size:
        t = t - t[0]
    ship = Ship('', None, t, a, r if r is not None else np.full(t.size, np.nan))
    ship.notes.append('a CSV roll record: no declared roll law')
    data.ships[''] = ship
    data.messages = int(t.size)
    if not t.size:
        data.kind = 'empty'
        data.notes.append('the record has no sample')
    return data


def _namespace(topic, suffix):
    return topic[: -len(suffix)].strip('/')


def _load_bag(path):
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import BagReader

    data = ReportData(os.fspath(path))
    with BagReader(path) as reader:
        topics = reader.topics()
        types = {t.name: t.type for t in topics}
        counts = {t.name: t.count for t in topics}
        data.t0_ns = int(reader.start_ns or 0)
        stats_topics = [n for n, ty in types.items() if ty == _STATS
                        and n.strip('/').startswith('estimator/')
                        and len(n.strip('/').split('/')) >= 3]
        outputs = [n for n, ty in types.items() if ty == _JOINT_STATE
                   and n.endswith('/output')]
        imus = sorted(n for n, ty in types.items() if ty == _IMU)
        rolls = [n for n in imus if n.strip('/') == 'roll/imu' or n.endswith('/roll/imu')]
        if not rolls and len(imus) == 1:
            rolls = imus
        params = {n for n, ty in types.items() if ty == _STRING and n.endswith('roll/params')}
        heads = [n for n in imus if n.endswith(('heading/gyrocompass', 'heading/reference'))]
        records = {n for n, ty in types.items() if ty == _STRING and n.endswith('/params')
                   and n not in params}   # the nodes' records: the motion sensor's kept
        wanted = (set(stats_topics) | set(outputs) | set(rolls) | params | set(heads)
                  | records)
        if _DIAGNOSTICS in types.values():
            wanted |= {n for n, ty in types.items() if ty == _DIAGNOSTICS}
        raw = {n: ([], []) for n in wanted}
        for m in reader.read_raw(sorted(wanted)):
            lst = raw[m.topic]
            lst[0].append(m.log_time_ns)
            lst[1].append(m.data)
        data.messages = sum(counts.get(n, 0) for n in wanted)

    _fill_sensors(data, [raw[n][1] for n in sorted(records)])
    for topic in rolls:
        ns = _namespace(topic, 'roll/imu') if topic.endswith('roll/imu') else ''
        ship = Ship(ns, topic)
        _fill_roll(ship, raw[topic][1], data.t0_ns)
        pt = f'/{ns}/roll/params' if ns else '/roll/params'
        cand = [n for n in params if n.strip('/') == pt.strip('/')]
        if cand and raw[cand[0]][1]:
            _fill_params(ship, raw[cand[0]][1][-1])
            if len(raw[cand[0]][1]) > 1:
                ship.notes.append(f'{len(raw[cand[0]][1])} roll/params records: the report '
                                  'uses the last one')
        else:
            ship.notes.append('no roll/params in the bag: no declared roll law')
        _fill_headings(ship, raw, heads, ns, topic)
        data.ships[ns] = ship
    # a bag with roll/params but without the roll samples (an estimator bag without extras)
    for pt in sorted(params):
        ns = _namespace(pt, 'roll/params')
        if ns not in data.ships and raw[pt][1]:
            ship = Ship(ns, None, np.empty(0), np.empty(0), np.empty(0))
            _fill_params(ship, raw[pt][1][-1])
            ship.notes.append('the roll samples are not in the bag (only roll/params)')
            data.ships[ns] = ship

    outputs_by = {}
    for topic in outputs:
        ns_model = topic.strip('/')[: -len('/output')]
        t_ns, names, Y = _decode_joint_states(raw[topic][1])
        outputs_by[ns_model] = (t_ns, names, Y)

    for topic in sorted(stats_topics, key=_topic_order(stats_topics)):
        parts = topic.strip('/').split('/')[1:]
        ns, model, ch = '/'.join(parts[:-2]), parts[-2], parts[-1]
        name = '/'.join(parts)
        log_t, payloads = raw[topic]
        labels, V = _decode_stats(payloads)
        if V is None:
            continue
        t_s = (np.asarray(log_t, dtype=np.int64) - data.t0_ns) * 1e-9
        stats = {lab: V[:, i] for i, lab in enumerate(labels)}
        c = Channel(name, ns, model, ch, t_s, stats)
        key = f'{ns}/{model}'.strip('/')
        if key in outputs_by:
            t_ns, names, Y = outputs_by[key]
            if ch in names:
                c.values = Y[:, names.index(ch)]
                c.values_t_s = (t_ns - data.t0_ns) * 1e-9
        data.channels[name] = c

    diag = [n for n, ty in types.items() if ty == _DIAGNOSTICS and n in raw]
    if diag:
        data.health, data.status = _decode_health(raw[diag[0]], data.t0_ns)

    if data.channels:
        data.kind = 'suite'
    elif any(s.t_s is not None and s.t_s.size for s in data.ships.values()):
        data.kind = 'roll'
    else:
        data.kind = 'empty'
        data.notes.append('the bag has neither estimator statistics nor roll samples')
    if data.kind == 'suite' and not data.ships:
        data.notes.append('the bag has no roll (neither roll/imu nor roll/params): the roll '
                          'figures and every model curve that needs the roll are left out')
    return data


def _topic_order(topics):
    order = {t: i for i, t in enumerate(topics)}
    return lambda t: order[t]


def _fill_roll(ship, payloads, t0_ns):
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import decode_imu_batch, imu_batch_to_roll

    batch = decode_imu_batch(payloads, frame_ids=False)
    t, angle, rate = imu_batch_to_roll(batch)
    ship.t0_ns = int(t[0]) if t.size else 0
    ship.t_s = (t - ship.t0_ns) * 1e-9
    ship.angle, ship.rate = angle, rate


def _fill_headings(ship, raw, heads, ns, roll_topic):
    """The ship's gyrocompass and reference headings (and the attitude's yaw) if it has a
    gyrocompass (``<ns>/heading/gyrocompass``)."""
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import decode_imu_batch
    from msgs_util.convert import euler_angle

    mine = {}
    for n in heads:
        suffix = 'heading/gyrocompass' if n.endswith('gyrocompass') else 'heading/reference'
        if _namespace(n, suffix) == ns:
            mine[suffix] = n
    if 'heading/gyrocompass' not in mine:
        return
    for key, topic in (*mine.items(), ('roll/imu', roll_topic)):
        if not raw[topic][1]:
            continue
        b = decode_imu_batch(raw[topic][1], frame_ids=False)
        yaw = np.asarray(euler_angle(b.orientation, 'z'), dtype=float).reshape(-1)
        yaw = np.where(b.orientation_covariance[:, 8] > 0.0, np.nan, yaw)
        ship.headings[key] = (np.asarray(b.stamp_ns, dtype=np.int64), yaw)


def _fill_sensors(data, payload_lists):
    """The motion sensors' records (kind ``motion_sensor``) among the nodes' records."""
    # rclpy: loaded only to (de)serialize, so start-up stays fast
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    # the records' format: only when a bag has records
    from ..pipeline.param_records import parse_params_record

    for payloads in payload_lists:
        for payload in payloads:
            try:
                rec = parse_params_record(deserialize_message(bytes(payload), String).data)
            except (ValueError, TypeError, KeyError):
                continue  # the replay reports a bad record; the report needs this kind only
            if rec.kind == 'motion_sensor':
                data.sensors[rec.node] = rec.record


def _fill_params(ship, payload):
    # rclpy: loaded only to (de)serialize, so start-up stays fast
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    # the pipeline: only when parameters are filled in
    from ..pipeline import parse_roll_info

    try:
        text = deserialize_message(bytes(payload), String).data
        ship.record = json.loads(text)
        info = parse_roll_info(text)
    except Exception as e:  # noqa: BLE001 - any bad record is reported, never raised
        ship.notes.append(f'roll/params not understood ({type(e).__name__}: {e}): no '
                          'declared roll law')
        return
    ship.roll = info.roll
    ship.rate_hz = info.rate_hz


def _block_offset(first, values):
    """Offset of the float64 block ``values`` in the bytes ``first`` (-1 if not found)."""
    blob = np.asarray(values, dtype='<f8').tobytes()
    if not blob:
        return -1
    return bytes(first).rfind(blob)


def _uniform_block(payloads):
    """``(buf, same)``: the bytes of the payloads of the first one's length as the rows of a
    uint8 array, and which payloads have that length."""
    k = len(payloads)
    L = len(payloads[0])
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=k)
    same = lengths == L
    if same.all():
        buf = np.frombuffer(b''.join(payloads), dtype=np.uint8).reshape(k, L)
    else:
        idx = np.flatnonzero(same)
        buf = np.frombuffer(b''.join(payloads[i] for i in idx), dtype=np.uint8).reshape(-1, L)
    return buf, same


def _decode_joint_states(payloads):
    """``(t_ns, names, Y)`` of JointState payloads (positions, one column per name)."""
    # rclpy: loaded only to (de)serialize, so start-up stays fast
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    if not payloads:
        return np.empty(0, np.int64), [], np.empty((0, 0))
    first = deserialize_message(bytes(payloads[0]), JointState)
    names = list(first.name)
    p = len(names)
    off = _block_offset(payloads[0], first.position) if p else -1
    k = len(payloads)
    t = np.empty(k, np.int64)
    Y = np.full((k, p), np.nan)
    if off >= 12:
        buf, same = _uniform_block(payloads)
        prefix = np.frombuffer(bytes(payloads[0]), dtype=np.uint8)
        head_ok = (buf[:, 12:off] == prefix[12:off]).all(axis=1)
        tail_ok = (buf[:, off + 8 * p:] == prefix[off + 8 * p:]).all(axis=1)
        good = head_ok & tail_ok
        idx = np.flatnonzero(same)
        words = np.ascontiguousarray(buf[:, 4:12]).view('<u4')
        t_u = words[:, 0].view('<i4').astype(np.int64) * _NS + words[:, 1].astype(np.int64)
        vals = np.ascontiguousarray(buf[:, off:off + 8 * p]).view('<f8')
        fast = np.zeros(k, bool)
        fast[idx[good]] = True
        t[idx[good]] = t_u[good]
        Y[idx[good]] = vals[good]
    else:
        fast = np.zeros(k, bool)
    for i in np.flatnonzero(~fast):
        msg = deserialize_message(bytes(payloads[i]), JointState)
        t[i] = msg.header.stamp.sec * _NS + msg.header.stamp.nanosec
        row = dict(zip(msg.name, msg.position))
        Y[i] = [row.get(nm, np.nan) for nm in names]
    return t, names, Y


def _decode_stats(payloads):
    """``(labels, V)`` of ``Float64MultiArray`` payloads (V: one row per message)."""
    # rclpy: loaded only to (de)serialize, so start-up stays fast
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    if not payloads:
        return [], None
    first = deserialize_message(bytes(payloads[0]), Float64MultiArray)
    labels = first.layout.dim[0].label.split(',') if first.layout.dim else []
    n = len(first.data)
    if len(labels) != n:
        labels = [f'field{i}' for i in range(n)]
    k = len(payloads)
    V = np.full((k, n), np.nan)
    off = _block_offset(payloads[0], first.data) if n else -1
    fast = np.zeros(k, bool)
    if off >= 4 and off + 8 * n == len(payloads[0]):
        buf, same = _uniform_block(payloads)
        prefix = np.frombuffer(bytes(payloads[0]), dtype=np.uint8)
        good = (buf[:, :off] == prefix[:off]).all(axis=1)
        idx = np.flatnonzero(same)
        vals = np.ascontiguousarray(buf[:, off:]).view('<f8')
        fast[idx[good]] = True
        V[idx[good]] = vals[good]
    for i in np.flatnonzero(~fast):
        msg = deserialize_message(bytes(payloads[i]), Float64MultiArray)
        labs = msg.layout.dim[0].label.split(',') if msg.layout.dim else []
        row = dict(zip(labs, msg.data))
        V[i] = [row.get(lab, np.nan) for lab in labels]
    return labels, V


_HEALTH_KEYS = ('samples', 'rejected', 'rejected_nonfinite', 'rejected_out_of_order',
                'rejected_duplicate', 'rejected_gap', 'rejected_malformed', 'restarts')


#: At most this many ``/diagnostics`` messages are decoded, evenly spread, the last always.
HEALTH_POINTS = 400


def _decode_health(raw, t0_ns):
    """Counters of every estimator input over time, from ``/diagnostics``.

    The counters are cumulative, so a subsample of the messages (:data:`HEALTH_POINTS`,
    evenly spread, the last always) gives their exact values at those times; rclpy takes
    about 1 ms to deserialize one message of the demo's eight statuses.
    """
    # rclpy: loaded only to (de)serialize, so start-up stays fast
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    log_t, payloads = raw
    n = len(payloads)
    pick = np.unique(np.linspace(0, n - 1, min(n, HEALTH_POINTS)).round().astype(int))
    series = {}        # label -> (times, {key: list})
    last = {}
    for i in pick.tolist():
        t_ns, payload = log_t[i], payloads[i]
        try:
            msg = deserialize_message(bytes(payload), DiagnosticArray)
        except Exception:  # noqa: BLE001 - a bad message is skipped, never raised
            continue
        seen = set()
        for st in msg.status:
            label = st.name.rsplit('/', 1)[0] if '/' in st.name else st.name
            kv = {k.key: k.value for k in st.values}
            last[st.name.strip('/')] = {**kv, 'level': int.from_bytes(st.level, 'little')
                                        if isinstance(st.level, bytes) else int(st.level),
                                        'message': st.message}
            if label in seen:
                continue          # the channels of one input share its counters
            if 'rejected' not in kv:
                continue
            seen.add(label)
            times, vals = series.setdefault(label, ([], {k: [] for k in _HEALTH_KEYS}))
            times.append(t_ns)
            for k in _HEALTH_KEYS:
                try:
                    vals[k].append(float(kv.get(k, 'nan')))
                except ValueError:
                    vals[k].append(math.nan)
    out = {}
    for label, (times, vals) in series.items():
        t = (np.asarray(times, dtype=np.int64) - t0_ns) * 1e-9
        out[label] = Health(label, t, {k: np.asarray(v) for k, v in vals.items()})
    return out, last
