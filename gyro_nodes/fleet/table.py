"""The fleet's table: its columns, reading an earlier run's, writing it atomically.

One row per input, ship and channel (``status = 'ok'``), or one row per input that gave no
result (``status = 'error'``, with ``stage``, ``error_kind`` and ``reason``). The columns, in
order (:data:`COLUMNS`):

- the input: ``input`` (its path or URL as given), ``ship`` (namespace, ``/`` for the root),
  ``model``, ``channel``, ``t_start_ns``, ``t_end_ns`` (the bag's first and last log times;
  empty for a CSV record), ``span_s``, ``content_hash`` (SHA-256 of its bytes);
- what produced the row: ``version`` (``gyro_nodes.__version__``), ``params`` (JSON of
  every option of the run that changes a row: mode, topic, axis, models, the parameter
  file's path and SHA-256 and its parsed sections, the roll, the identification's options),
  ``params_key`` (the SHA-256 of ``params`` and ``version``, first 16 hex digits),
  ``replay_params`` (JSON of the replay's parameters per node, as ``replay --json``'s
  ``params``: values, where each came from, changes replayed), ``theory_origin`` (JSON);
- the statistics: ``measured_source`` (``recorded`` or ``replayed``) and the fields of
  :data:`gyro_nodes.fleet.task.MEASURED_FIELDS`, as ``replay --json`` prints them, and
  ``measured_note``: why a std has no 95% interval, where it has none (the record is too
  short for the channel: :func:`gyro_nodes.fleet.task.measured_note`);
- the identification (``--identify``): ``ident_K``, ``ident_variance``, ``ident_n_used``,
  ``ident_duration_s`` and the channel's ``ident_predicted_mean``, ``ident_predicted_std``,
  ``ident_predicted_std_ci95_low``, ``ident_predicted_std_ci95_high``,
  ``ident_predicted_reason`` (``identify --json``'s ``predicted``);
- the task: ``status``, ``stage``, ``error_kind``, ``reason``, ``report_page`` (with
  ``--report``: the input's page, ``failed: ...`` if its report failed), ``worker_pid``,
  ``task_s``.

Writing (:func:`write_table`): ``fleet.parquet`` and ``fleet.csv`` are each written to a
temporary file in the same directory, flushed and fsynced, then renamed over the old one
(:func:`os.replace`, atomic on POSIX), so that a crash leaves the old table or the new one,
never a part.
"""

import csv
import os
import tempfile

from .task import IDENT_FIELDS, IDENT_PREDICTED, MEASURED_FIELDS

__all__ = ['COLUMNS', 'TABLE', 'CSV', 'read_table', 'write_table', 'atomic_write', 'key_of',
           'normalize']

TABLE = 'fleet.parquet'
CSV = 'fleet.csv'

_STR, _INT, _FLOAT = 'string', 'int64', 'float64'
_MEASURED_TYPES = {'samples': _INT, 'rejected': _INT, 'restarts': _INT, 'level': _INT,
                   'batches': _INT, 'theory_source': _STR}
#: ``(name, type)`` of every column, in order.
COLUMNS = (
    [('input', _STR), ('ship', _STR), ('model', _STR), ('channel', _STR),
     ('t_start_ns', _INT), ('t_end_ns', _INT), ('span_s', _FLOAT), ('content_hash', _STR),
     ('version', _STR), ('params', _STR), ('params_key', _STR), ('replay_params', _STR),
     ('theory_origin', _STR), ('measured_source', _STR)]
    + [(k, _MEASURED_TYPES.get(k, _FLOAT)) for k in MEASURED_FIELDS]
    + [('measured_note', _STR)]
    + [(f'ident_{k}', _INT if k in ('K', 'n_used') else _FLOAT) for k in IDENT_FIELDS]
    + [(f'ident_predicted_{k}', _STR if k == 'reason' else _FLOAT) for k in IDENT_PREDICTED]
    + [('status', _STR), ('stage', _STR), ('error_kind', _STR), ('reason', _STR),
       ('report_page', _STR), ('worker_pid', _INT), ('task_s', _FLOAT)])
_NAMES = [c for c, _ in COLUMNS]


def normalize(row):
    """``row`` with every column of :data:`COLUMNS`, in order (None where it has none)."""
    return {name: row.get(name) for name in _NAMES}


def key_of(row):
    """``(content_hash, params_key)`` of a row: what a rerun compares."""
    return row['content_hash'], row['params_key']


def _schema():
    import pyarrow as pa  # loaded when the table is written

    types = {_STR: pa.string(), _INT: pa.int64(), _FLOAT: pa.float64()}
    return pa.schema([(name, types[t]) for name, t in COLUMNS])


def read_table(out_dir):
    """The rows of the table in ``out_dir`` (a list of dicts; empty if there is none)."""
    path = os.path.join(out_dir, TABLE)
    if not os.path.exists(path):
        return []
    import pyarrow.parquet as pq  # loaded when the table is read

    rows = pq.read_table(path).to_pylist()
    return [normalize(r) for r in rows]


def atomic_write(path, write, mode='wb'):
    """Write ``path`` through ``write(file)`` into a temporary file beside it, then rename."""
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix='.' + os.path.basename(path) + '.', dir=d)
    try:
        with os.fdopen(fd, mode, **({} if 'b' in mode else {'encoding': 'utf-8',
                                                             'newline': ''})) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)           # mkstemp's 0600 is for the temporary file only
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _csv_cell(v):
    if v is None:
        return ''
    if isinstance(v, float):
        return repr(v)      # the shortest text that reads back to the same double
    return str(v)


def write_table(out_dir, rows):
    """Write ``rows`` as ``fleet.parquet`` and ``fleet.csv`` in ``out_dir``, atomically."""
    import pyarrow as pa  # loaded when the table is written

    # pyarrow: loaded when the table is written
    import pyarrow.parquet as pq

    os.makedirs(out_dir, exist_ok=True)
    cols = {name: [r.get(name) for r in rows] for name in _NAMES}
    table = pa.table(cols, schema=_schema())
    atomic_write(os.path.join(out_dir, TABLE), lambda f: pq.write_table(table, f))

    def write_csv(f):
        w = csv.writer(f, lineterminator='\n')
        w.writerow(_NAMES)
        for r in rows:
            w.writerow([_csv_cell(r.get(name)) for name in _NAMES])

    atomic_write(os.path.join(out_dir, CSV), write_csv, mode='w')
