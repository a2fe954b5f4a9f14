"""One input's task of the fleet, run on a Dask worker: its rows of the table.

:func:`run_input` hashes the input (:func:`.inputs.content_hash`); if its hash and the
run's parameters already have rows (``known``), it returns at once, skipped. Otherwise:

- the statistics: by default as recorded, the last values that the bag's estimator published
  on ``/estimator/<ns>/<model>/<channel>`` (read by :func:`gyro_nodes.report.data.load_input`);
  with ``replay`` those of :func:`gyro_nodes.offline.replay.replay_bag` on the input, exactly
  what ``gyro-errors replay --json`` prints (a CSV record is first written as a bag by
  :func:`gyro_nodes.offline.records.write_csv_bag`, as ``roll-bag --from-csv`` does); the
  replay's bag goes to a scratch directory and is removed;
- with ``identify``, for each ship (roll topic) the identification and the predicted errors
  of ``gyro-errors identify --json``
  (:func:`gyro_nodes.offline.identification.prepare_record`,
  :func:`gyro_nodes.core.identify.identify_roll`,
  :func:`gyro_nodes.offline.identification.identification_document`).

One row per ship and channel (:data:`gyro_nodes.fleet.table.COLUMNS`). An input that is
missing, corrupt (:class:`msgs_util.BagCorruptError`), refused (a
:class:`~gyro_nodes.core.errors.ParameterError`, e.g. an identification refused) or that
raises anything else gives one error row with the stage and the reason instead; the task
itself never raises, so one input never stops the others. ``error_kind`` is ``'input'``
for what the input itself causes (a rerun skips it, as a row) and ``'run'`` for anything
else (a rerun tries it again).

Memory: the replay streams the bag in blocks; the identification holds the record's arrays
(about 50 bytes a sample: 3.6 MB for a day at 1 Hz, 17 MB for an hour at 100 Hz).

The replay imports rclpy to serialize its diagnostics messages (no node, no context, no
discovery); the task sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` where it is unset all
the same, before anything imports rclpy.
"""

import json
import math
import os
import shutil
import sys
import tempfile
import time

from .. import __version__
from .inputs import content_hash, local_copy

__all__ = ['run_input', 'MEASURED_FIELDS', 'IDENT_FIELDS', 'error_row', 'measured_note']

#: Fields of a replay summary (``replay --json`` ``summaries``) or of the recorded statistics
#: that the table keeps, one column each.
MEASURED_FIELDS = ('samples', 'rejected', 'restarts', 'mean', 'std', 'variance',
                   'ci95_variance_low', 'ci95_variance_high', 'n_eff', 'theory_mean',
                   'theory_std', 'std_ratio', 'theory_source', 'predicted_std',
                   'predicted_std_ci95_low', 'predicted_std_ci95_high', 'level', 'batches',
                   'batch_s', 'sampled_theory_std')
#: The identification's columns: ``ident_<key>`` of its document (``identify --json``) and
#: ``ident_<key>`` of its prediction for the channel.
IDENT_FIELDS = ('K', 'variance', 'n_used', 'duration_s')
IDENT_PREDICTED = ('mean', 'std', 'std_ci95_low', 'std_ci95_high', 'reason')


def _finite(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


#: Complete batches a 95% interval needs (:class:`gyro_nodes.core.stats.ChannelStatistics`).
MIN_BATCHES = 10


def measured_note(row):
    """What the measured std of ``row`` cannot say, or None.

    A std without a 95% interval comes from a record too short for the channel: fewer than
    :data:`MIN_BATCHES` complete batches of its correlation time, so the number is not an
    estimate of the channel's std to compare with theory (on a 300 s record the compass's
    deviation, of batches of about 43 000 s, reads an order of magnitude below theory). The
    row says so beside the number, in the words of the report page; and, where the replay
    found the roll's sampling too slow for the channel (``sampling_note`` of its summary),
    that too: the std then estimates the sampled path (``sampled_theory_std``), not the
    theory.
    """
    notes = []
    if row.get('std') is not None and row.get('ci95_variance_low') is None:
        b, b_s = row.get('batches'), row.get('batch_s')
        if b_s is None:
            notes.append('no 95% interval: not a random roll or no batch length')
        else:
            notes.append(f'no 95% interval: record too short for this channel (needs '
                         f'{MIN_BATCHES} batches of {b_s:.0f} s, has {int(b or 0)})')
    if row.get('sampling_note'):
        notes.append(row['sampling_note'])
    return '; '.join(notes) or None


def error_row(source, stage, kind, reason, base=None):
    """The one row of an input that gave no result."""
    return {**(base or {'input': source}), 'status': 'error', 'stage': stage,
            'error_kind': kind, 'reason': reason}


def _ship_of(instrument, model):
    ship = instrument[: -len(model) - 1] if instrument.endswith('/' + model) else ''
    return ship or '/'


def _report(source, out_dir, **kwargs):
    """The report page of one input (:func:`gyro_nodes.report.make_report`) into ``out_dir``:
    its path, or ``'failed: ...'`` (the rows stand whatever the report does)."""
    from ..report import make_report  # matplotlib: only with --report

    try:
        rep = make_report(source, out_dir, **kwargs)
    except Exception as exc:  # noqa: BLE001 - the input's rows stand without its page
        return f'failed: {type(exc).__name__}: {exc}'
    return rep.files[0]


def _replayed(path, opts, scratch, report_to=None):
    """``{(ship, model, channel): fields}``, the replay's parameters and theory origin, and
    the report page's path (with ``report_to``: the report of the replay's bag, its roll read
    from the input, as ``replay --report`` draws it)."""
    # the engine: the worker imports it when the task runs
    from ..offline.records import write_csv_bag
    from ..offline.replay import replay_bag

    tmp = tempfile.mkdtemp(prefix='fleet-replay-', dir=scratch)
    try:
        bag = path
        if os.path.isfile(path) and not path.endswith('.mcap'):      # a CSV record
            bag = os.path.join(tmp, 'record')
            write_csv_bag(bag, path)
        result = replay_bag(bag, os.path.join(tmp, 'out'), imu_topic=opts['imu_topic'],
                            axis=opts['axis'], models=opts['models'],
                            param_file=opts['param_file_parsed'], roll=opts['roll'] or None,
                            publish_hz=opts['publish_hz'], reidentify=opts['reidentify'])
        page = None
        if report_to is not None:
            pf = opts['param_file_parsed']
            page = _report(os.path.join(tmp, 'out'), report_to, roll_from=bag,
                           param_file=None if pf is None else pf.path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out = {}
    for name, d in result.summaries.items():
        d = {**d, **(result.theory or {}).get(name, {})}
        model = d['model']
        out[(_ship_of(d['instrument'], model), model, name.rsplit('/', 1)[1])] = {
            **{k: _finite(d.get(k)) for k in MEASURED_FIELDS},
            'sampling_note': d.get('sampling_note') or None}
    params = {node: {'values': {k: _finite(v) for k, v in p['values'].items()},
                     'sources': p['sources'], 'changes': p['changes']}
              for node, p in result.params.items()}
    return out, params, result.theory_origin, page


def _recorded(path):
    """``{(ship, model, channel): fields}``: the last published statistics of the bag."""
    # the report's reader: the worker imports it when the task runs
    from ..core.errors import ParameterError
    from ..report.data import load_input

    data = load_input(path)
    if not data.channels:
        raise ParameterError('INPUT', path, 'has no estimator statistics '
                             '(/estimator/<ns>/<model>/<channel>): use --replay or --identify')
    out = {}
    for name, ch in data.channels.items():
        row = {}
        for k in MEASURED_FIELDS:
            v = ch.stats.get(k)
            row[k] = None if v is None or not v.size else _finite(float(v[-1]))
        # what the statistics topics do not carry, from the channel's last /diagnostics
        status = data.status.get(name) or {}
        for k in ('batches', 'batch_s', 'sampled_theory_std'):
            if row[k] is None and status.get(k):
                try:
                    row[k] = _finite(float(status[k]))
                except ValueError:
                    pass
        row['sampling_note'] = status.get('sampling_note') or None
        for k in ('samples', 'rejected', 'restarts', 'level', 'batches'):
            if row[k] is not None:
                row[k] = int(row[k])
        out[('/' + ch.ns.strip('/'), ch.model, ch.channel)] = row   # '/ship', as replay's
    return out


def _ships(path, imu_topic):
    """``{ship namespace: Imu topic}`` of a bag (the topic rules of ``replay``); ``{'/':
    None}`` for a CSV record."""
    if os.path.isfile(path) and not path.endswith('.mcap'):
        return {'/': None}
    # msgs_util: the worker imports it when the task runs
    from msgs_util import BagReader

    # the record readers: the worker imports them when the task runs
    from ..offline.records import find_roll_topics

    with BagReader(path) as reader:
        topics, _ = find_roll_topics(reader.topics(), imu_topic)
    if imu_topic is not None:
        return {'/': topics[0]}
    return {(t[: -len('/roll/imu')] or '/') if t.endswith('/roll/imu') else '/': t
            for t in topics}


def _identified(path, opts):
    """``{ship: identification document}`` (``identify --json``'s, without ``input``).

    On one BLAS thread, whatever the worker's environment (a Dask nanny sets
    ``OPENBLAS_NUM_THREADS=1``, a bare ``dask worker`` does not): the intervals of the
    identification come from a numerical Hessian, whose last digits (2e-11 relative, measured)
    follow the BLAS's order of summation, so that the table does not depend on the cluster.
    """
    # threadpoolctl: the worker imports it when the task runs
    from threadpoolctl import threadpool_limits

    # the fit and the record readers: the worker imports them when the task runs
    from ..core.identify import identify_roll
    from ..offline.identification import identification_document, prepare_record

    docs = {}
    with threadpool_limits(limits=1, user_api='blas'):
        for ship, topic in _ships(path, opts['imu_topic']).items():
            t, theta, rate = prepare_record(path, topic, opts['axis'] or 'x',
                                            opts['froude_scale'], opts['window'])
            ident = identify_roll(t, theta, rate, max_components=opts['max_components'])
            docs[ship] = identification_document(ident)
    return docs


def _span(path):
    """``(t_start_ns, t_end_ns, span_s)``: a bag's log times; a CSV record's ``t_s``."""
    if os.path.isfile(path) and not path.endswith('.mcap'):
        # the record readers: the worker imports them when the task runs
        from ..offline.records import read_csv

        t = read_csv(path)[0]
        t = t[t == t]
        return None, None, (float(t.max() - t.min()) if t.size else None)
    # msgs_util: the worker imports it when the task runs
    from msgs_util import BagReader

    with BagReader(path) as reader:
        a, b = reader.start_ns, reader.end_ns
    return int(a), int(b), (b - a) * 1e-9


def _ident_columns(doc, model, channel):
    row = {f'ident_{k}': _finite(doc.get(k)) for k in IDENT_FIELDS}
    pred = doc['predicted'].get(model, {}).get(channel)
    for k in IDENT_PREDICTED:
        row[f'ident_predicted_{k}'] = None if pred is None else _finite(pred.get(k))
    return row


def run_input(source, opts, known=frozenset(), scratch=None):
    """Run one input's task (module notes).

    Parameters
    ----------
    source : str
        The input (a path or a URL).
    opts : dict
        The run's options (:meth:`gyro_nodes.fleet.run.FleetOptions.task_options`), with
        ``params_key``, the hash of the parameters.
    known : frozenset of (str, str)
        ``(content_hash, params_key)`` pairs that already have rows.
    scratch : str, optional
        Directory for the replay's bag and copies of URL inputs (default: the temp dir).

    Returns
    -------
    dict
        ``input``, ``content_hash``, ``key`` (``(content_hash, params_key)``), ``skipped``,
        ``ok`` (False for error rows), ``rows`` (list of dicts), ``pid``, ``seconds``.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    wall0 = time.perf_counter()
    base = {'input': source, 'ship': None, 'model': None, 'channel': None,
            'content_hash': None, 'params_key': opts['params_key'], 'version': __version__,
            'params': opts['params_json'], 'worker_pid': os.getpid()}

    def done(rows, ok, skipped=False):
        seconds = time.perf_counter() - wall0
        for r in rows:
            r['task_s'] = seconds
        return {'input': source, 'content_hash': base['content_hash'],
                'key': (base['content_hash'], opts['params_key']), 'skipped': skipped,
                'ok': ok, 'rows': rows, 'pid': os.getpid(), 'seconds': seconds}

    stage = 'read'
    try:
        # msgs_util: the worker imports it when the task runs
        from msgs_util import BagCorruptError

        # the engine: the worker imports it when the task runs
        from ..core.errors import ParameterError
        from ..offline.replay import BadRecordError

        base['content_hash'] = content_hash(source)
        if (base['content_hash'], opts['params_key']) in known:
            return done([], True, skipped=True)
        report_to = None
        if opts.get('report_dir'):
            name = os.path.basename(os.path.normpath(source.split('://')[-1])) or 'input'
            report_to = os.path.join(opts['report_dir'], f'{name}-{base["content_hash"][:12]}')
        with local_copy(source, scratch) as path:
            t0, t1, span = _span(path)
            base.update(t_start_ns=t0, t_end_ns=t1, span_s=span)
            measured, replay_params, origin, page = {}, None, None, None
            if opts['replay']:
                stage = 'replay'
                measured, replay_params, origin, page = _replayed(path, opts, scratch,
                                                                  report_to)
            elif not opts['identify']:
                stage = 'recorded'
                measured = _recorded(path)
            docs = {}
            if opts['identify']:
                stage = 'identify'
                docs = _identified(path, opts)
            if report_to is not None and page is None:
                page = _report(path, report_to)
            base['report_page'] = page
    except (BagCorruptError, BadRecordError) as exc:
        return done([error_row(source, stage, 'input', f'corrupt: {exc}', base)], False)
    except ParameterError as exc:
        return done([error_row(source, stage, 'input', f'refused: {exc}', base)], False)
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError) as exc:
        return done([error_row(source, stage, 'input', f'unreadable: {exc}', base)], False)
    except Exception as exc:  # noqa: BLE001 - any failure is this input's error row
        print(f'gyro-errors fleet: {source}: {type(exc).__name__}: {exc}', file=sys.stderr)
        return done([error_row(source, stage, 'run', f'{type(exc).__name__}: {exc}', base)],
                    False)
    keys = list(measured)
    for ship, doc in docs.items():
        for model, chans in doc['predicted'].items():
            keys += [(ship, model, ch) for ch in chans if (ship, model, ch) not in measured]
    rows = []
    for ship, model, channel in keys:
        row = {**base, 'ship': ship, 'model': model, 'channel': channel, 'status': 'ok',
               'stage': None, 'error_kind': None, 'reason': None,
               'measured_source': ('replayed' if opts['replay'] else 'recorded')
               if (ship, model, channel) in measured else None,
               'replay_params': None if replay_params is None else json.dumps(
                   replay_params, sort_keys=True, allow_nan=False),
               'theory_origin': None if origin is None else json.dumps(
                   origin.get(ship), sort_keys=True, default=str)}
        row.update({k: None for k in MEASURED_FIELDS})
        row.update(measured.get((ship, model, channel), {}))
        row['measured_note'] = measured_note(row)
        if ship in docs:
            row.update(_ident_columns(docs[ship], model, channel))
        rows.append(row)
    if not rows:
        return done([error_row(source, stage, 'input', 'no channel: the input gave no '
                               'statistics and no prediction', base)], False)
    return done(rows, True)
