"""The health of an instrument's input: its ``<instrument>/input`` status on ``/diagnostics``.

An instrument node counts what happens to the roll samples it receives
(:data:`~gyro_nodes.pipeline.instrument.INSTRUMENT_COUNTS`: ``received``, ``processed``,
the rejections of the core's :class:`~gyro_nodes.core.stats.SampleGate` ``nonfinite``,
``out_of_order``, ``duplicate``, ``gap``, and ``missed``, ``unsupported``, ``malformed``,
``restarts``). :class:`InputHealth` turns those counters into one ``DiagnosticStatus`` per
publication:

- STALE before the first sample, and when no sample came for ``stale_s`` (wall time);
- ERROR while samples the model cannot take (``unsupported``) are rising;
- WARN while rejections (``nonfinite``, ``out_of_order``, ``duplicate``, ``gap``,
  ``malformed``) or lost samples (``missed``) are rising: more than at the last
  publication;
- else OK.

The values are every counter, ``rejected`` (their sum), ``last_reason`` (the last rejection's
reason, ``''`` before any), ``last_reason_stamp_ns``, ``since_last_sample_s`` and the
instrument's ``dt_s`` and ``axis``. :func:`parse_health` reads such a status back (the error
estimator shows it in its summary table). This module imports no rclpy.
"""

import math

from .instrument import INSTRUMENT_COUNTS

__all__ = ['InputHealth', 'REJECTIONS', 'HEALTH_SUFFIX', 'parse_health']

#: Counters that are rejections (summed in ``rejected``).
REJECTIONS = ('nonfinite', 'out_of_order', 'duplicate', 'gap', 'malformed')
#: The status name is ``<instrument>`` (the node's name without the leading ``/``) + this.
HEALTH_SUFFIX = '/input'

_OK, _WARN, _ERROR, _STALE = 0, 1, 2, 3


class InputHealth:
    """Level and values of an instrument's input status, publication after publication.

    Parameters
    ----------
    name : str
        The status name, ``<instrument>/input``.
    hardware_id : str
        The instrument node's fully qualified name.
    stale_s : float
        No sample for this long (wall time): STALE.
    """

    def __init__(self, name, hardware_id, stale_s=5.0):
        stale_s = float(stale_s)
        if not (math.isfinite(stale_s) and stale_s > 0):
            raise ValueError(f'stale_s should be a finite number > 0, got {stale_s}')
        self.name = name
        self.hardware_id = hardware_id
        self.stale_s = stale_s
        self.last_reason = ''
        self.last_reason_stamp_ns = 0
        self._last_sample_s = None
        self._prev = None
        self._snap = None

    def sample(self, now_s):
        """A sample was received at wall time ``now_s``."""
        self._last_sample_s = now_s

    def rejected(self, reason, t_ns):
        """Note the reason of a rejection (the counters come with :meth:`status`)."""
        self.last_reason = reason
        self.last_reason_stamp_ns = int(t_ns) if t_ns is not None else 0

    def status(self, counts, now_s, extra=None):
        """``(name, level, message, hardware_id, values)``: a
        :class:`msgs_util.diagnostics.Status` of the counters ``counts`` now."""
        c = {k: int(counts.get(k, 0)) for k in INSTRUMENT_COUNTS}
        rejected = sum(c[k] for k in REJECTIONS)
        prev = self._prev or dict.fromkeys(INSTRUMENT_COUNTS, 0)
        self._prev = c
        since = math.nan if self._last_sample_s is None else now_s - self._last_sample_s
        values = dict(c)
        values.update({'rejected': rejected, 'last_reason': self.last_reason,
                       'last_reason_stamp_ns': self.last_reason_stamp_ns,
                       'since_last_sample_s': since, 'stale_s': self.stale_s})
        values.update(extra or {})
        if self._last_sample_s is None:
            level, text = _STALE, 'no sample yet'
        elif since > self.stale_s:
            level, text = _STALE, f'no sample for {since:.1f} s'
        else:
            level, text = _OK, f'{c["processed"]} of {c["received"]} samples processed'
            rising = {k: c[k] - prev[k] for k in REJECTIONS + ('missed',) if c[k] > prev[k]}
            if c['unsupported'] > prev['unsupported']:
                level = _ERROR
                text = f'{c["unsupported"] - prev["unsupported"]} samples the model cannot take'
            elif rising:
                level = _WARN
                text = 'rejections rising: ' + ', '.join(f'{k} +{n}' for k, n in rising.items())
        if level != _STALE and rejected:
            text += f'; {rejected} rejected so far (last: {self.last_reason})'
        if level != _STALE and c['rate_derived']:
            text += (f'; the rate of {c["rate_derived"]} derived from the angle (not in the '
                     'input)')
        return self.name, level, text, self.hardware_id, values


def parse_health(status):
    """``{key: value}`` of a received input status (a ``DiagnosticStatus``), with ``level``
    (int) and ``message``; counters as ints."""
    out = {'level': status.level[0] if isinstance(status.level, bytes) else int(status.level),
           'message': status.message, 'hardware_id': status.hardware_id}
    for kv in status.values:
        v = kv.value
        if kv.key in INSTRUMENT_COUNTS or kv.key == 'rejected':
            try:
                v = int(v)
            except ValueError:
                pass
        out[kv.key] = v
    return out
