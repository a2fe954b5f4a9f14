"""The ``<node>/params`` records: what determines an instrument's, the estimator's and the
motion sensor's outputs.

Every instrument node and the error estimator publish their parameters on ``<node>/params``
(``std_msgs/String``, one JSON object, reliable, transient local, depth 1), at start-up and
after every accepted change; the estimator records them into its bag, so that
``gyro-errors replay`` runs the recorded run again, with its start values and its changes at
the samples where they happened::

    {"node": "/roitenberg/gyropendulum", "kind": "instrument", "model": "gyropendulum",
     "seq": 1, "after_ns": 1700000012300000000, "changed": ["a_H"],
     "params": {"H": 8.0, ..., "a_H": 0.006, "max_gap_s": 1.0, "axis": "x"},
     "roll_params_topic": "/roitenberg/roll/params"}

    {"node": "/error_estimator", "kind": "error_estimator", "seq": 0, "changed": [],
     "after_ns": {"roitenberg/gyropendulum": null, ...},
     "params": {"inputs": [...], "window_s": 600.0, "settle_s": 5.0, ...}}

The ``motion_sensor`` node publishes one record at start-up (its parameters are read-only),
and ``gyro-errors import`` writes the same record into the bag it makes (its log time the
bag's first stamp): the settings that shape its data (:func:`motion_sensor_params`), above
all how its stamps were made, so that a replay or a report of the bag can say it::

    {"node": "/motion_sensor", "kind": "motion_sensor", "seq": 0, "after_ns": null,
     "changed": [], "sources": ["file://NBP1406_s330-2014-08-01"],
     "params": {"source_kind": "file", "stamp": "receive", "latency_s": 0.0,
                "allow_missing_checksum": false, "gyrocompass_talkers": ["HE"],
                "frame_id": "base_link", "cycle_s": 0.5, "device_max_age_s": 2.0}}

``sources`` are the node's ``source`` URL, or ``file://`` and each logger file as the import
was given it; the node's own pacing (``speed``, ``publish_hz``, ``stale_s``, the reconnect
backoff) changes no sample and is not in it.

``seq`` counts the records of one process (0: the start values); ``nan`` (a parameter not
given) is written ``null``. ``after_ns`` says where in the sample stream a change took
effect: for an instrument, the stamp of the last roll sample it processed with the old
values (``null`` before any); for the estimator, per input, the stamp of the last output it
took in with the old settings.

The rule that makes a live run and its replay agree (:class:`ChangeQueue`): a change at
``at_ns`` applies to an estimator input once a sample with a stamp ``>= at_ns`` has been
taken in, or before a sample with a later stamp is. The estimator records an instrument's
record with the log time ``at_ns`` it applied it at: the record's ``after_ns`` when the
record arrived in time (before the estimator had taken in a later output), else the stamp of
its last output at arrival; a record that came before the input's first sample is logged
just before that sample's stamp. The replay applies an instrument record to the
instrument's pipeline after ``after_ns`` and to the estimator's input at its log time.

This module imports no rclpy.
"""

import json
import math
from dataclasses import dataclass

from ..core.errors import ParameterError
from .channels import HEALTH_DEFAULTS
from .estimator import EstimatorInput

__all__ = [
    'GROUPS',
    'ESTIMATOR_SETTINGS',
    'MOTION_SENSOR_SETTINGS',
    'KINDS',
    'ParamsRecord',
    'params_record_json',
    'parse_params_record',
    'motion_sensor_params',
    'motion_sensor_record_json',
    'describe_stamps',
    'override_values',
    'ChangeQueue',
    'rebuild_input',
    'same_values',
]

#: Groups of alternative instrument parameters (MODELS.md section 4), as member lists: the
#: parameters of one list are given together, and giving one makes the others not given.
GROUPS = {
    'gyrotachometer': {'tacho': [['H', 'J0', 'c', 'b'], ['T', 'xi', 'k']]},
    'gyrostabilizer': {},
    'gyropendulum': {},
    'gyrocompass': {'k': [['k'], ['Tk']], 'n': [['n'], ['Tn']], 'zeta': [['zeta'], ['zeta_n']]},
}

#: The estimator parameters that shape its statistics (a change rebuilds every input).
ESTIMATOR_SETTINGS = ('window_s', 'max_gap_s', 'settle_s', 'batch_factor')

#: The motion sensor's settings that shape its samples (the record's ``params``).
MOTION_SENSOR_SETTINGS = ('source_kind', 'stamp', 'latency_s', 'allow_missing_checksum',
                          'gyrocompass_talkers', 'frame_id', 'cycle_s', 'device_max_age_s')

#: The kinds of record.
KINDS = ('instrument', 'error_estimator', 'motion_sensor')


def _encode(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (list, tuple)):
        return [_encode(v) for v in value]
    return value


def params_record_json(node, kind, params, *, seq, after_ns, changed=(), **extra):
    """The JSON text of a ``<node>/params`` record (see the module notes).

    Parameters
    ----------
    node : str
        Fully qualified node name.
    kind : {'instrument', 'error_estimator', 'motion_sensor'}
    params : dict
        Every parameter of the node's table (``nan``: not given).
    seq : int
    after_ns : int or None or dict
    changed : sequence of str
    **extra
        More top-level keys (``model``, ``roll_params_topic``, ``sources``).
    """
    if kind not in KINDS:
        raise ValueError(f'kind should be one of {KINDS}, got {kind!r}')
    rec = {'node': node, 'kind': kind, 'seq': int(seq), 'after_ns': after_ns,
           'changed': sorted(changed), 'params': {k: _encode(v) for k, v in params.items()}}
    rec.update(extra)
    return json.dumps(rec, sort_keys=True, allow_nan=False)


@dataclass(frozen=True)
class ParamsRecord:
    """A parsed ``<node>/params`` record.

    Attributes
    ----------
    node, kind : str
    model : str or None
        The instrument's model.
    seq : int
    after_ns : int or None or dict
    changed : tuple of str
    params : dict
        ``null`` made ``nan``.
    record : dict
        The JSON object as published.
    """

    node: str
    kind: str
    model: str
    seq: int
    after_ns: object
    changed: tuple
    params: dict
    record: dict


def parse_params_record(text):
    """Parse a ``<node>/params`` record; raises ValueError if it is not one."""
    rec = json.loads(text)
    if not isinstance(rec, dict) or rec.get('kind') not in KINDS:
        raise ValueError('a params record should be a JSON object with kind '
                         f'{" or ".join(KINDS)}')
    params = rec.get('params')
    if not isinstance(params, dict) or not isinstance(rec.get('node'), str):
        raise ValueError('a params record needs node and params')
    params = {k: (math.nan if v is None else v) for k, v in params.items()}
    after = rec.get('after_ns')
    if rec['kind'] in ('instrument', 'motion_sensor'):
        after = None if after is None else int(after)
    elif after is not None:
        after = {str(k): (None if v is None else int(v)) for k, v in dict(after).items()}
    return ParamsRecord(rec['node'], rec['kind'], rec.get('model'), int(rec.get('seq', 0)),
                        after, tuple(rec.get('changed') or ()), params, rec)


def motion_sensor_params(sources, *, stamp, latency_s, allow_missing_checksum,
                         gyrocompass_talkers, frame_id, cycle_s, device_max_age_s):
    """The ``params`` of a motion sensor's record (:data:`MOTION_SENSOR_SETTINGS`).

    Parameters
    ----------
    sources : sequence of str
        Source URLs (``udp://``, ``tcp://``, ``serial://``, ``file://``): ``source_kind`` is
        their scheme (``'file'``, ...; several kinds joined by ``+``).
    stamp : {'receive', 'device'}
    latency_s : float
    allow_missing_checksum : bool
    gyrocompass_talkers : str or sequence of str
        Talker ids (a comma-separated string, as the node's parameter, or a sequence).
    frame_id : str
    cycle_s, device_max_age_s : float
    """
    if isinstance(gyrocompass_talkers, str):
        gyrocompass_talkers = gyrocompass_talkers.split(',')
    kinds = []
    for src in sources:
        kind = str(src).partition('://')[0]
        if kind not in kinds:
            kinds.append(kind)
    return {
        'source_kind': '+'.join(kinds),
        'stamp': str(stamp),
        'latency_s': float(latency_s),
        'allow_missing_checksum': bool(allow_missing_checksum),
        'gyrocompass_talkers': [t.strip() for t in gyrocompass_talkers if t.strip()],
        'frame_id': str(frame_id),
        'cycle_s': float(cycle_s),
        'device_max_age_s': float(device_max_age_s),
    }


def motion_sensor_record_json(node, sources, **settings):
    """The JSON text of a motion sensor's record (the module notes): node ``node``,
    ``sources`` and the settings of :func:`motion_sensor_params`."""
    return params_record_json(node, 'motion_sensor', motion_sensor_params(sources, **settings),
                              seq=0, after_ns=None, sources=[str(s) for s in sources])


def describe_stamps(params):
    """How a motion sensor's record says its stamps were made, in words: ``'receive time
    minus latency_s 0.125 s'`` or ``"the device's UTC (ZDA/GGA of the cycle)"``."""
    stamp = params.get('stamp')
    if stamp == 'device':
        return "the device's UTC (ZDA/GGA of the cycle)"
    if stamp == 'receive':
        lat = params.get('latency_s')
        return f'receive time minus latency_s {lat:g} s' if lat is not None else 'receive time'
    return f'{stamp!r} (not a stamp mode of this version)'


def override_values(values, overrides, groups=None):
    """``values`` with ``overrides`` applied, groups of alternatives resolved.

    A parameter given in ``overrides`` that belongs to a group makes the members of the
    group's other lists not given (``nan``), unless ``overrides`` gives them too, as a
    parameter file does on a node.
    """
    out = dict(values)
    out.update(overrides)
    for lists in (groups or {}).values():
        for members in lists:
            if any(m in overrides and _given(overrides[m]) for m in members):
                for other in lists:
                    if other is not members:
                        for n in other:
                            if n not in overrides and n in out:
                                out[n] = math.nan
    return out


def _given(v):
    return not (isinstance(v, float) and math.isnan(v))


def same_values(a, b):
    """Whether two parameter dicts are equal (``nan`` equal to ``nan``)."""
    if a is None or b is None or a.keys() != b.keys():
        return False
    return all(x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x)
                          and math.isnan(y)) for x, y in ((a[k], b[k]) for k in a))


class ChangeQueue:
    """Changes of one estimator input that take effect at stamps (the rule of the module).

    :meth:`before` is called with a sample's stamp before the sample is taken in, and
    :meth:`after` after it; a change at ``at_ns`` runs in the first of these calls with
    ``at_ns < t`` (before) or ``at_ns <= t`` (after), in the order of ``at_ns``.
    """

    def __init__(self):
        self._items = []

    def __len__(self):
        return len(self._items)

    def add(self, at_ns, action):
        """Queue ``action()`` at ``at_ns`` (None: at once, returns True)."""
        if at_ns is None:
            action()
            return True
        self._items.append((int(at_ns), action))
        self._items.sort(key=lambda item: item[0])
        return False

    def before(self, t_ns):
        while self._items and self._items[0][0] < t_ns:
            self._items.pop(0)[1]()

    def after(self, t_ns):
        while self._items and self._items[0][0] <= t_ns:
            self._items.pop(0)[1]()


def rebuild_input(old, settings, log=None):
    """A fresh :class:`EstimatorInput` with new ``settings`` (:data:`ESTIMATOR_SETTINGS`)
    that keeps ``old``'s model, parameters and roll: its statistics, counts and gate start
    afresh, as when the estimator's settings change at run time."""
    for key in ESTIMATOR_SETTINGS:
        v = float(settings[key])
        if not math.isfinite(v) or v < 0 or (v == 0 and key != 'settle_s'):
            raise ParameterError(key, v, 'must be a finite number > 0')
    # the health parameters (levels only) from the settings where given, else kept
    health = {k: float(settings.get(k, old.health[k])) for k in HEALTH_DEFAULTS}
    new = EstimatorInput(old.label, old.instrument_node, log=log or old.log,
                         **{k: float(settings[k]) for k in ESTIMATOR_SETTINGS}, **health)
    if old.model is not None:
        new.set_model(old.model)
    elif old.channels is not None:
        new.set_channels(old.channels)
    if old.values is not None:
        new.values = dict(old.values)
    if old.roll_info is not None:
        new.set_roll(old.roll_info)
    else:
        new.update_theory()
    return new
