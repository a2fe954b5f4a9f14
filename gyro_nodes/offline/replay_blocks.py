"""The per-block loop of the offline replay (:func:`gyro_nodes.offline.replay.run_replay`).

:func:`flush_blocks` takes the roll of every ship read since the last publication through
its instruments (their recorded changes applied after their samples) and the estimator, and
queues the outputs for the bag; :func:`publish_statistics` writes the estimator's
``/diagnostics`` and ``/estimator/...`` messages of one publication. :func:`ship_label` and
:func:`axis_of` are the names and the axis check the plan shares with the loop. No rclpy
beyond serializing the diagnostics messages.
"""

import numpy as np

from ..core.errors import ParameterError
from ..pipeline import STAT_FIELDS
from .identified import refresh_predictions

__all__ = ['ship_label', 'axis_of', 'flush_blocks', 'publish_statistics']


def ship_label(ns, model):
    return f'{ns}/{model}'.lstrip('/')


def _joined(parts):
    """The payloads of the runs ``parts`` (``(n, L)`` uint8 rows, or lists of bytes) as one
    rows array when they have one length, else as a list of bytes."""
    if all(isinstance(p, np.ndarray) for p in parts) and len({p.shape[1] for p in parts}) == 1:
        return parts[0] if len(parts) == 1 else np.concatenate(parts)
    return [bytes(x) for p in parts for x in p]


def _rows(payloads):
    """Equal-length payloads as a (n, L) uint8 array (else the list)."""
    if isinstance(payloads, np.ndarray):
        return payloads
    if payloads and all(len(p) == len(payloads[0]) for p in payloads):
        return np.frombuffer(b''.join(payloads), dtype=np.uint8).reshape(len(payloads), -1)
    return [bytes(p) for p in payloads]


def _axis_number(axis):
    """0, 1, 2 of ``'x'``, ``'y'``, ``'z'`` (ValueError for another)."""
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util.convert import axis_index

    return axis_index(axis)


def axis_of(values):
    axis = str(values['axis'])
    try:
        _axis_number(axis)
    except ValueError:
        raise ParameterError('axis', axis, "must be 'x', 'y' or 'z'") from None
    return axis


def _instrument_block(ship, model, t, roll_of, rate_only, rate_unknown):
    """Run one instrument on a block of roll, its recorded changes applied after their
    samples (``after_ns``); returns ``(index, outputs)`` as ``process_block``."""
    pipe = ship.instruments[model]
    changes = ship.changes[model]
    parts, i, n = [], 0, t.size
    while True:
        k = n
        if changes:
            k = i + int(np.searchsorted(t[i:], changes[0][0], 'right'))
        if k > i:
            axis = ship.axes[model]
            angle, rate = roll_of(axis)
            idx, Y = pipe.process_block(t[i:k], rate[i:k], angle[i:k], rate_only[i:k],
                                        rate_unknown(axis)[i:k])
            parts.append((idx + i, Y))
        i = k
        if i >= n:
            break
        _, inst, values = changes.pop(0)     # a sample after the change: apply it first
        if inst is None:                     # a new roll stream (values: its RollInfo)
            pipe.set_roll(values.roll, values.dt_s)
            continue
        pipe.configure(inst, values['max_gap_s'])
        ship.axes[model] = axis_of(values)
    if len(parts) == 1:
        return parts[0]
    p = len(pipe.channels)
    return (np.concatenate([q[0] for q in parts]) if parts else np.zeros(0, dtype=np.int64),
            np.concatenate([q[1] for q in parts]).reshape(-1, p) if parts
            else np.zeros((0, p)))


def _feed(estimator, state, label, t, Y, lo, hi):
    """Take outputs ``lo:hi`` of input ``label`` into the estimator, applying its changes by
    the rule of :class:`gyro_nodes.pipeline.param_records.ChangeQueue`."""
    changes = state['changes'].get(label, [])
    taken = state['taken']
    while True:
        k = hi
        if changes:
            k = max(lo, min(hi, lo + int(np.searchsorted(t[lo:hi], changes[0][0], 'right'))))
        if k > lo:
            estimator.inputs[label].process_block(t[lo:k], Y[lo:k])
            taken[label] = int(t[k - 1])
            lo = k
        if not changes:
            return
        last = taken.get(label)
        if (last is not None and last >= changes[0][0]) or lo < hi:
            changes.pop(0)[1]()
            continue
        return


def flush_blocks(ships, estimator, output, state, period_ns, copy_input, decode, encode):
    """Simulate the pending roll of every ship, estimate, publish, queue the outputs."""
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util import imu_batch_to_roll

    t_end = None
    for ship in ships.values():
        if not ship.payloads:
            continue
        payloads, log_t = _joined(ship.payloads), np.concatenate(ship.log_t)
        ship.payloads, ship.log_t = [], []
        state['count'] += len(payloads)
        batch = decode(payloads, frame_ids=False)
        rolls = {}

        def roll_of(ax, batch=batch, rolls=rolls):
            if ax not in rolls:
                rolls[ax] = imu_batch_to_roll(batch, ax)
            return rolls[ax][1:]

        t = batch.stamp_ns
        angle, rate = roll_of(next(iter(ship.axes.values()), 'x'))
        rate_only = batch.orientation_covariance[:, 0] == -1.0
        unknown = {}

        def rate_unknown(ax, batch=batch, unknown=unknown):
            # REP-145: the rate not provided, or that axis's not measured (its variance
            # inf); with an angle, the instrument derives it (pipeline/instrument.py)
            if ax not in unknown:
                cov = batch.angular_velocity_covariance
                unknown[ax] = (cov[:, 0] == -1.0) | (cov[:, 4 * _axis_number(ax)] == np.inf)
            return unknown[ax]

        frames = _frames(payloads)
        if copy_input:
            output.add(ship.imu_topic, log_t, _rows(payloads))
        for model, pipe in ship.instruments.items():
            idx, Y = _instrument_block(ship, model, t, roll_of, rate_only, rate_unknown)
            if not idx.size:
                continue
            t_out = t[idx]
            ship.pending_out[model].append((t_out, Y))
            topic = f'{ship.ns}/{model}/output'
            for frame, sel in _frame_runs(frames, idx):
                output.add(topic, t_out[sel], encode(t_out[sel], pipe.channels, Y[sel], frame))
        # the roll's time: its samples with a rate, or an angle (whose rate is derived)
        ts = t[np.isfinite(rate) | np.isfinite(angle)] if t.size else t
        if ts.size:
            lo, hi = int(ts.min()), int(ts.max())
            state['first_t'] = lo if state['first_t'] is None else min(state['first_t'], lo)
            t_end = hi if t_end is None else max(t_end, hi)
    if t_end is None:
        output.flush()
        return
    state['last_t'] = t_end if state['last_t'] is None else max(state['last_t'], t_end)
    if state['next_pub'] is None:
        state['next_pub'] = state['first_t'] + period_ns
    # the estimator: its outputs up to each publish time, then the publication
    for ship in ships.values():
        for model, pipe in ship.instruments.items():
            inp = estimator.inputs.get(ship_label(ship.ns, model))
            if inp is not None and pipe.counts['rate_derived']:
                inp.set_rate_derived(True)     # the sampled path it is compared with
    outs = []
    for ship in ships.values():
        for model, parts in ship.pending_out.items():
            if parts:
                t_o = np.concatenate([p[0] for p in parts])
                Y_o = np.concatenate([p[1] for p in parts])
                outs.append([ship_label(ship.ns, model), t_o, Y_o, 0])
                parts.clear()
    while state['next_pub'] <= state['last_t']:
        p = state['next_pub']
        for o in outs:
            k = int(np.searchsorted(o[1], p, 'right'))
            if k > o[3]:
                _feed(estimator, state, o[0], o[1], o[2], o[3], k)
                o[3] = k
        if state.get('recorded'):
            refresh_predictions(ships.values(), state['recorded'], p, state['predictions'])
        publish_statistics(estimator, output, p)
        state['last_pub'] = p
        state['next_pub'] = p + period_ns
    for o in outs:
        if o[1].size > o[3]:
            _feed(estimator, state, o[0], o[1], o[2], o[3], o[1].size)
    output.flush()


def _frames(payloads):
    """The frame id of every payload as one bytes value when all agree, else a list."""
    first = bytes(payloads[0][:16])
    n = int.from_bytes(first[12:16], 'little')
    frame = bytes(payloads[0][16:16 + max(n - 1, 0)])
    key = bytes(payloads[0][12:16 + n])
    if isinstance(payloads, np.ndarray):     # rows: compared at once
        if 16 + n <= payloads.shape[1] and (
                payloads[:, 12:16 + n] == np.frombuffer(key, dtype=np.uint8)).all():
            return frame
    elif all(p[12:16 + n] == key for p in payloads):
        return frame
    out = []
    for p in payloads:
        p = bytes(p[:16]) + bytes(p[16:])
        k = int.from_bytes(p[12:16], 'little')
        out.append(p[16:16 + max(k - 1, 0)])
    return out


def _frame_runs(frames, idx):
    """``(frame_id str, selection)`` runs of the outputs ``idx``."""
    if isinstance(frames, bytes):
        return [(frames.decode('utf-8', 'replace'), slice(None))]
    sel = [frames[i] for i in idx.tolist()]
    runs, start = [], 0
    for k in range(1, len(sel) + 1):
        if k == len(sel) or sel[k] != sel[start]:
            runs.append((sel[start].decode('utf-8', 'replace'), slice(start, k)))
            start = k
    return runs


def publish_statistics(estimator, output, stamp_ns):
    """Queue ``/diagnostics`` and the statistics topics at ``stamp_ns``."""
    # msgs_util (0.4 s): loaded when a bag is read or written
    from msgs_util.diagnostics import (
        Status,
        serialize_diagnostic_array,
        serialize_float64_multi_array,
    )

    summaries = estimator.summaries(now_ns=stamp_ns)
    statuses = [Status(*s) for s in estimator.statuses(summaries)]
    output.add('/diagnostics', [stamp_ns], [serialize_diagnostic_array(stamp_ns, statuses)])
    for name, d in summaries.items():
        data = serialize_float64_multi_array([d[k] for k in STAT_FIELDS], STAT_FIELDS)
        output.add(f'/estimator/{name}', [stamp_ns], [data])

