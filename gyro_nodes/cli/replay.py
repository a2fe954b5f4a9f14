"""``gyro-errors replay BAG --out OUT_BAG`` and ``gyro-errors roll-bag OUT``: their arguments
and their printing.

The replay is :func:`gyro_nodes.offline.replay.replay_bag` (whose notes say what it reads and
writes), the roll bag :func:`gyro_nodes.offline.records.write_roll_bag`; ``roll-bag
--from-csv`` is :mod:`.identify`'s. The engine is imported when the command runs, so that
``gyro-errors --help`` does not load it.
"""

import json
import math
import sys

from ..core.errors import ParameterError
from ..core.instruments import MODELS
from ..core.roll import RollProcess
from ..offline.params import ROLL_PARAM_KEYS
from ..offline.records import DEFAULT_T0_NS, write_roll_bag
from .common import (
    add_roll_arguments,
    add_split_arguments,
    exits_on_bag_errors,
    roll_params,
    split_params,
)

__all__ = ['configure', 'run', 'configure_roll_bag', 'run_roll_bag', 'roll_key_values']


def roll_key_values(items, option, roll_file=None):
    """``--roll-file`` and ``--roll KEY=VALUE`` items: the command line's parser
    (:func:`.common.roll_params`), limited to roll keys."""
    out = roll_params(items, roll_file, option)
    for key, value in out.items():
        if key not in ROLL_PARAM_KEYS + ('rate_hz',):
            raise ParameterError(key, value, 'is not a roll parameter (form, variance, mu, '
                                 'lam, nu, amplitude, omega, phase, noise_variance, rate_hz)')
    return out


def configure(p):
    """Arguments of ``gyro-errors replay``."""
    p.add_argument('bag', metavar='BAG', help='input bag (directory or .mcap) with the roll')
    p.add_argument('--out', required=True, metavar='OUT_BAG', help='output bag directory')
    p.add_argument('--imu-topic', metavar='TOPIC', help='the Imu topic of the roll (default: '
                   'every roll/imu); any sensor_msgs/Imu, e.g. a real IMU')
    p.add_argument('--axis', choices=('x', 'y', 'z'),
                   help='body axis of the roll: Euler angle and angular velocity (default: '
                   "each instrument's recorded axis, else x)")
    p.add_argument('--models', nargs='+', metavar='MODEL', choices=list(MODELS),
                   help='instruments to run (default: those recorded in the bag, else all '
                   'four; the gyrotachometer alone under rate-only roll)')
    p.add_argument('--param-file', metavar='YAML', help='ROS 2 parameter file of the nodes '
                   '(instrument and estimator parameters; the roll when the bag has no '
                   'roll/params)')
    add_roll_arguments(p, 'roll parameter for a bag without roll/params: form, variance, mu, '
                       'lam or nu, amplitude, omega, phase, noise_variance (lists a,b,... for '
                       'spectrum), rate_hz')
    p.add_argument('--reidentify', action='store_true',
                   help="ignore the bag's roll/identified records (an onboard run's "
                   'identifications, used by default) and identify the roll from the samples '
                   'where the bag has no roll/params')
    p.add_argument('--publish-hz', type=float, metavar='HZ', help='rate of /diagnostics and '
                   "the statistics topics on the roll time (default: the estimator's, 1)")
    p.add_argument('--copy-input', action='store_true',
                   help='also copy the roll topics into OUT_BAG')
    p.add_argument('--chunk-s', type=float, default=1.0, metavar='SECONDS',
                   help='log time spanned by a chunk of OUT_BAG (default 1)')
    p.add_argument('--report', action='store_true', help='also write the report of '
                   'OUT_BAG into OUT_BAG_report (gyro-errors report)')
    add_split_arguments(p)
    p.add_argument('--json', action='store_true', help='one JSON object on stdout')


def _fmt(x, digits=4):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return '-'
    return f'{x:.{digits}g}'


def _table(result):
    head = ['channel', 'samples', 'rejected', 'std', 'std 95% CI', 'theory std', 'std/theory',
            'mean', 'theory mean', 'theory_source', 'predicted std 95% CI']
    rows = []
    marks = []
    for name, d in result.summaries.items():
        lo, hi = d['ci95_variance_low'], d['ci95_variance_high']
        ci = '-' if math.isnan(lo) else f'[{_fmt(math.sqrt(lo))}, {_fmt(math.sqrt(hi))}]'
        th = (result.theory or {}).get(name, {})
        pci = ('-' if th.get('predicted_std_ci95_low') is None else
               f'[{_fmt(th["predicted_std_ci95_low"])}, {_fmt(th["predicted_std_ci95_high"])}]')
        ratio = _fmt(d['std_ratio'], 3)
        if d.get('sampling_note'):
            marks.append(f'  {name}: {d["sampling_note"]}')
            ratio += ' *'
        rows.append([name, str(d['samples']), str(d['rejected']), _fmt(d['std']), ci,
                     _fmt(d['theory_std']), ratio, _fmt(d['mean']),
                     _fmt(d['theory_mean']), th.get('theory_source') or '-', pci])
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
    lines = ['  '.join(h.ljust(w) for h, w in zip(head, widths))]
    lines.append('-' * len(lines[0]))
    lines += ['  '.join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    if marks:
        lines += ['', '* not resolved by the sampling: the std estimates the sampled path, '
                  'not the theory'] + marks
    lines += ['', 'theory:'] + _origin_lines(result.theory_origin or {})
    lines += ['', 'parameters (start values; from the bag, the parameter file or the defaults):']
    lines += _params_lines(result.params)
    lines += _sensor_lines(result.sensors)
    speed = result.roll_s / result.seconds if result.seconds > 0 else math.inf
    lines += ['', f'{result.roll_messages} roll messages, {result.roll_s:.0f} s of roll in '
              f'{result.seconds:.2f} s ({speed:.0f} x real time); wrote '
              f'{sum(result.written.values())} messages to {result.out}']
    return '\n'.join(lines)


def _utc(t_ns):
    # loaded when the command runs, so that gyro-errors starts fast
    from datetime import datetime, timezone

    return datetime.fromtimestamp(t_ns * 1e-9, timezone.utc).isoformat(timespec='milliseconds')


def _origin_lines(origins):
    """One line per ship: where its theory came from."""
    lines = []
    for ns, o in origins.items():
        src = o['source']
        if src == 'recorded identification':
            t = o.get('fit_stamp_ns')
            when = '-' if t is None else f'{_utc(t)} ({t * 1e-9:.3f} s)'
            text = (f'recorded identification ({o["topic"]}, {o["records"]} record(s), in force '
                    f'at the end: fit {o["seq"]}, K = {o["K"]}, fitted at {when}, window '
                    f'to {o["window_t_end_ns"] * 1e-9:.3f} s)')
            if o['rejected']:
                text += f'; {o["rejected"]} record(s) refused'
            if o['declared']:
                text += '; the roll is declared: the prediction is shown beside its theory'
        elif src == "replay's identification":
            text = (f"replay's own identification of the recorded samples (K = {o['K']}, "
                    f'{o["samples"]} samples over {o["span_s"]:.0f} s)')
        elif src == 'declared':
            text = 'declared roll (roll/params or --roll)'
        else:
            text = 'none (no roll/params, no roll/identified, not identified)'
        if o.get('refused_records'):
            text += (f'; the {o["refused_records"]} recorded identification(s) on '
                     f'{o["refused_topic"]} were all refused ({o["refused_reason"]})')
        lines.append(f'  {ns}  {text}')
    return lines


def _params_lines(params):
    """One line per node and source: ``node  bag: a=1, b=2``."""
    lines = []
    for node, d in params.items():
        by = {}
        for k, v in d['values'].items():
            by.setdefault(d['sources'].get(k, 'default'), []).append(f'{k}={_fmt_value(v)}')
        for source in ('bag', 'file', 'command line', 'default'):
            if source in by:
                lines.append(f'  {node}  {source}: {", ".join(by[source])}')
        if d['changes']:
            lines.append(f'  {node}  {d["changes"]} change(s) during the run, from the bag')
    return lines


def _sensor_lines(sensors):
    """The motion sensors' records: how the roll's stamps were made."""
    lines = ['', 'motion sensor (recorded in the bag):'] if sensors else []
    for node, d in sensors.items():
        p = d['params']
        lines.append(f'  {node}  stamps: {d["stamps"]}; source {", ".join(d["sources"])}; '
                     f'gyrocompass talkers {",".join(p.get("gyrocompass_talkers") or [])}; '
                     f'checksum {"optional" if p.get("allow_missing_checksum") else "required"}')
    return lines


def _fmt_value(v):
    if isinstance(v, float):
        return 'nan' if math.isnan(v) else f'{v:.6g}'
    return str(v)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    return x


@exits_on_bag_errors
def run(args):
    """``gyro-errors replay``; returns the exit code (3 for a damaged bag)."""
    from ..nodes._bag_params import writer_options  # the engine: only when a command runs

    # the engine: only when a command runs
    from ..nodes.stop import StopSignals
    from ..offline.replay import BadRecordError, replay_bag

    split = writer_options(*split_params(args).values())
    try:
        with StopSignals() as stop:
            result = replay_bag(args.bag, args.out, imu_topic=args.imu_topic, axis=args.axis,
                                models=args.models, param_file=args.param_file,
                                roll=roll_key_values(args.roll, '--roll', args.roll_file),
                                publish_hz=args.publish_hz, copy_input=args.copy_input,
                                chunk_s=args.chunk_s, split=split, stop=stop,
                                reidentify=args.reidentify)
    except BadRecordError as exc:
        print(f'gyro-errors: {args.bag}: {exc}; replay stopped (what was written to '
              f'{args.out} before it is a complete bag)', file=sys.stderr)
        return 2
    if args.json:
        summaries = {k: {**v, **(result.theory or {}).get(k, {})}
                     for k, v in result.summaries.items()}
        doc = {'summaries': summaries, 'instruments': result.instruments,
               'roll_messages': result.roll_messages, 'written': result.written,
               'seconds': result.seconds, 'roll_s': result.roll_s, 'out': result.out,
               'theory_origin': result.theory_origin,
               'params': {node: {'values': {k: _jsonable(v) for k, v in d['values'].items()},
                                 'sources': d['sources'], 'changes': d['changes']}
                          for node, d in result.params.items()},
               'sensors': result.sensors}
        print(json.dumps(_jsonable(doc), allow_nan=False))
    else:
        print(_table(result))
    if result.stopped:
        print(f'gyro-errors: stopped by {result.stopped}: {result.out} holds the replay of '
              f'the first {result.roll_s:.0f} s of roll', file=sys.stderr)
        return stop.exit_code
    if getattr(args, 'report', False):
        from ..report import report_after_run  # matplotlib: only for --report

        report_after_run(args.out, None, sys.stderr if args.json else sys.stdout,
                         args.param_file, None if args.copy_input else args.bag)
    return 0


def configure_roll_bag(p):
    """Arguments of ``gyro-errors roll-bag``."""
    p.add_argument('out', metavar='OUT_BAG', help='output bag directory')
    add_roll_arguments(p, 'roll parameter: form=angle|rate|harmonic|spectrum, variance, mu, '
                       'lam or nu, amplitude, omega, phase, noise_variance (lists a,b,... for '
                       'spectrum; default: the angle form of MODELS.md 1.1)')
    p.add_argument('--rate', type=float, default=20.0, metavar='HZ',
                   help='sample rate, Hz (default 20)')
    p.add_argument('--duration', type=float, default=600.0, metavar='SECONDS',
                   help='roll time, s (default 600)')
    p.add_argument('--seed', type=int, default=1, help='seed of the generator (default 1)')
    p.add_argument('--t0-ns', type=int, default=DEFAULT_T0_NS, metavar='NS',
                   help=f'stamp of the first sample (default {DEFAULT_T0_NS})')
    p.add_argument('--frame-id', default='base_link', help='header.frame_id')
    p.add_argument('--namespace', default='', metavar='NS',
                   help='namespace of the topics (<NS>/roll/imu)')
    p.add_argument('--chunk-s', type=float, default=1.0, metavar='SECONDS',
                   help='log time spanned by a chunk (default 1)')


@exits_on_bag_errors
def run_roll_bag(args):
    """``gyro-errors roll-bag``; returns the exit code."""
    given = roll_key_values(args.roll, '--roll', args.roll_file)
    given.pop('rate_hz', None)
    roll = RollProcess.from_params(given)
    from ..nodes.stop import StopSignals  # the engine: only when a command runs

    with StopSignals() as stop:
        n = write_roll_bag(args.out, roll, args.rate, args.duration, args.seed,
                           t0_ns=args.t0_ns, frame_id=args.frame_id, namespace=args.namespace,
                           chunk_s=args.chunk_s, stop=stop)
    print(f'{args.out}: {n} roll samples ({roll.form} form, {args.rate:g} Hz, seed '
          f'{args.seed})')
    if stop.requested:
        print(f'gyro-errors: stopped by {stop.name}: the bag is finished, shorter',
              file=sys.stderr)
        return stop.exit_code
    return 0
