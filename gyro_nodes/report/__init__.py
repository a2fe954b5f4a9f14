"""Pictures of a run: ``gyro-errors report INPUT --out DIR`` (issue 10).

A report of a bag written by the suite (the demo, the estimator's logging, an offline
replay) or of a roll record (a bag with an Imu roll topic, or a CSV
``t_s,roll_rad[,roll_rate_rad_s]``): ``DIR/index.html``, one self-contained page that opens
with the verdict table, then the figures (roll; each error channel; each instrument's
frequency response; the gyrocompass's ``I4``; the gyrotachometer's design; health), each
also written as ``DIR/<figure>.png``.

Layers: :mod:`.data` reads the input into arrays (msgs_util; rclpy only to deserialize a
few messages), :mod:`.model` computes the estimates and the models (the science core),
:mod:`.figures` draws them with matplotlib on the Agg canvas, :mod:`.page` writes the page.
Nothing here runs in a node's callback; ``gyro_nodes.core`` does not import this package.
"""

import argparse
import math
import os
import sys

from .data import ReportData, load_input
from .page import Report, build_report, make_report, report_json, write_report

__all__ = ['ReportData', 'Report', 'load_input', 'build_report', 'write_report',
           'make_report', 'report_json', 'configure', 'run', 'report_dir_for',
           'report_after_run']


def configure(p):
    """Arguments of ``gyro-errors report``."""
    p.add_argument('input', metavar='INPUT', help='a bag written by the suite (demo, '
                   'estimator logging, replay), a bag of roll, or a CSV roll record '
                   't_s,roll_rad[,roll_rate_rad_s]')
    p.add_argument('--out', required=True, metavar='DIR',
                   help='directory for index.html and the figures (created if missing)')
    p.add_argument('--param-file', metavar='YAML', help='ROS 2 parameter file of the '
                   'instruments (the bag does not record their parameters; default: the '
                   'paper defaults), e.g. config/demo.yaml for a demo bag')
    p.add_argument('--design-limit', type=float, metavar='STD', help='limit on the '
                   "gyrotachometer error's std for the design figure, rad/s (default: the "
                   "estimator's error_std for it, else 4e-4)")
    p.add_argument('--identify', action=argparse.BooleanOptionalAction, default=None,
                   help='identify the roll (gyro_nodes.core.identify): its spectrum with a '
                   '95%% band, and the predicted std of every channel (default: for a roll '
                   'record, not for a bag of the suite, where it costs about 10 s a ship)')
    p.add_argument('--json', action='store_true',
                   help='one JSON object on stdout (verdict, figures, notes, files)')


def _summary(rep):
    lines = [f'report of {rep.source} ({rep.kind}): {len(rep.figures)} figures in '
             f'{rep.seconds:.1f} s']
    for r in rep.verdict:
        lines.append(f'  {r.name}: {r.verdict}')
    for n in rep.notes:
        lines.append(f'  note: {n}')
    lines.append(f'page: {rep.files[0]}' if rep.files else 'no page written')
    return '\n'.join(lines)


def run(args):
    """``gyro-errors report``; returns the exit code (2 for an input it cannot read, 3 for
    a damaged bag)."""
    from msgs_util import BagCorruptError

    limit = args.design_limit
    if limit is not None and not (math.isfinite(limit) and limit > 0):
        from ..core.errors import ParameterError

        raise ParameterError('design-limit', limit, 'must be a finite number > 0 (rad/s)')
    try:
        rep = make_report(args.input, args.out, args.param_file, None, limit,
                          identify=args.identify)
    except BagCorruptError as exc:
        print(f'gyro-errors: {exc}', file=sys.stderr)
        return 3
    except (OSError, ValueError) as exc:
        print(f'gyro-errors: {" ".join(str(exc).split())}', file=sys.stderr)
        return 2
    print(report_json(rep) if args.json else _summary(rep))
    return 0


def report_dir_for(bag):
    """Where ``--report`` writes the report of a bag: ``<bag>_report`` beside it."""
    return os.fspath(bag).rstrip('/\\') + '_report'


def report_after_run(bag, overrides=None, stream=None, param_file=None, roll_from=None):
    """The report of a bag just written (``demo --report``, ``replay --report``).

    Returns the page's path, or None (a failure is printed, the run's result stands).
    """
    stream = sys.stderr if stream is None else stream
    out = report_dir_for(bag)
    try:
        rep = make_report(bag, out, param_file, overrides, roll_from=roll_from)
    except Exception as exc:  # noqa: BLE001 - the run's bag stands whatever the report does
        print(f'gyro-errors: report of {bag} failed: {type(exc).__name__}: {exc}', file=stream)
        return None
    print(f'report: {rep.files[0]} ({len(rep.figures)} figures, {rep.seconds:.1f} s)',
          file=stream)
    return rep.files[0]
