"""The fleet's page, ``index.html``: the table, and each ship's std over time per channel.

One figure a ship: one panel a channel (``<model>/<channel>``), on the time axis the
inputs' start times (UTC; a CSV record without absolute times by its order), the measured
std (recorded or replayed) with its 95% interval (a std without one, from a record too short
for the channel, drawn as a cross: not a number to compare), and the predicted std: the
identification's (``--identify``, with its interval) where there is one, else the replay's
theory. Then the error rows with their reasons, and the table of the ok rows. The figures
are drawn on matplotlib's Agg canvas as the report's are
(:func:`gyro_nodes.report.figures.png_bytes`) and embedded in the page; the page is written
atomically (:func:`gyro_nodes.fleet.table.atomic_write`).
"""

import base64
import html
import math
import os
import time

from .. import __version__
from ..core.simulate import SAMPLING_TOLERANCE
from ..report.figures import fmt, png_bytes
from .table import atomic_write

__all__ = ['write_index', 'ship_figure']

_CSS = ('body{font-family:sans-serif;margin:1.5em;max-width:1300px}'
        'table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;'
        'padding:2px 6px}td.num{text-align:right;font-family:monospace}'
        'img{max-width:100%}.err{color:#a00}')


def _predicted(r):
    """``(std, low, high)``: the identification's prediction, else the replay's theory."""
    if r.get('ident_predicted_std') is not None:
        return (r['ident_predicted_std'], r.get('ident_predicted_std_ci95_low'),
                r.get('ident_predicted_std_ci95_high'))
    p = r.get('predicted_std')
    if p is None:
        p = r.get('theory_std')
    return p, r.get('predicted_std_ci95_low'), r.get('predicted_std_ci95_high')


def _bars(y, lo, hi):
    """Error bars of matplotlib from intervals (0 where there is none)."""
    down = [0.0 if a is None or v is None else max(v - a, 0.0) for v, a in zip(y, lo)]
    up = [0.0 if b is None or v is None else max(b - v, 0.0) for v, b in zip(y, hi)]
    return [down, up]


def ship_figure(ship, rows):
    """The figure of one ship's ok rows: one panel per channel."""
    # matplotlib: loaded when the page is drawn
    from datetime import datetime, timezone

    # matplotlib: only when a figure is drawn
    from matplotlib.figure import Figure

    channels = sorted({(r['model'], r['channel']) for r in rows})
    ncols = min(3, len(channels))
    nrows = math.ceil(len(channels) / ncols)
    fig = Figure(figsize=(4.2 * ncols, 2.9 * nrows), dpi=100)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.12 / nrows + 0.05, top=0.93,
                        hspace=0.6, wspace=0.3)
    for ax in axes[len(channels):]:
        ax.set_axis_off()
    for ax, (model, channel) in zip(axes, channels):
        mine = [r for r in rows if (r['model'], r['channel']) == (model, channel)]
        mine.sort(key=lambda r: (r['t_start_ns'] is None, r['t_start_ns'] or 0, r['input']))
        if all(r['t_start_ns'] is not None for r in mine):
            x = [datetime.fromtimestamp(r['t_start_ns'] * 1e-9, timezone.utc) for r in mine]
        else:
            x = list(range(len(mine)))
        meas = [r['std'] for r in mine]
        lo = [None if r['ci95_variance_low'] is None else math.sqrt(r['ci95_variance_low'])
              for r in mine]
        hi = [None if r['ci95_variance_high'] is None else math.sqrt(r['ci95_variance_high'])
              for r in mine]
        pred = [_predicted(r) for r in mine]
        pts = [(a, v, b, c) for a, v, b, c in zip(x, meas, lo, hi)
               if v is not None and b is not None]
        if pts:
            xs, ys, ls, hs = zip(*pts)
            ax.errorbar(xs, ys, yerr=_bars(ys, ls, hs), fmt='o', ms=4, capsize=2,
                        color='C0', label='measured std')
        # a std without an interval (record too short for the channel): marked, not a point
        # to compare with the prediction (the table's measured_note says why)
        pts = [(a, v) for a, v, b in zip(x, meas, lo) if v is not None and b is None]
        if pts:
            xs, ys = zip(*pts)
            ax.plot(xs, ys, 'x', ms=5, color='C3', linestyle='none',
                    label='measured, no interval (too short)')
        # where the roll's sampling does not resolve the channel, the theory of the sampled
        # path is what the measured std estimates: drawn beside the prediction
        pts = [(a, r['sampled_theory_std']) for a, r in zip(x, mine)
               if r.get('sampled_theory_std') is not None and r.get('theory_std')
               and abs(r['sampled_theory_std'] / r['theory_std'] - 1.0) > SAMPLING_TOLERANCE]
        if pts:
            xs, ys = zip(*pts)
            ax.plot(xs, ys, 'D', ms=4, mfc='none', color='C2', linestyle='none',
                    label='theory of the sampled path')
        pts = [(a, p[0], p[1], p[2]) for a, p in zip(x, pred) if p[0] is not None]
        if pts:
            xs, ys, ls, hs = zip(*pts)
            ax.errorbar(xs, ys, yerr=_bars(ys, ls, hs), fmt='s', ms=4, capsize=2,
                        mfc='none', label='predicted std')
        ax.set_title(f'{model}/{channel}', fontsize=9)
        ax.tick_params(labelsize=7)
        for label in ax.get_xticklabels():
            label.set_rotation(20)
    # the legend once, and again on a panel with a mark the first panel does not have
    shown = set()
    for ax in axes[: len(channels)]:
        labels = set(ax.get_legend_handles_labels()[1])
        if labels - shown:
            ax.legend(fontsize=6)
            shown |= labels
    fig.suptitle(f'ship {ship}: std per input over time', fontsize=10)
    return fig


def _table_html(rows, cols):
    head = ''.join(f'<th>{html.escape(c)}</th>' for c in cols)
    body = []
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c)
            if isinstance(v, float):
                cells.append(f'<td class="num">{html.escape(fmt(v))}</td>')
            else:
                cells.append(f'<td>{html.escape("-" if v is None else str(v))}</td>')
        body.append('<tr>' + ''.join(cells) + '</tr>')
    return f'<table><tr>{head}</tr>{"".join(body)}</table>'


def write_index(out_dir, rows):
    """Write ``out_dir/index.html`` for the table's ``rows``; returns its path."""
    ok = [r for r in rows if r['status'] == 'ok']
    errors = [r for r in rows if r['status'] != 'ok']
    ships = sorted({r['ship'] for r in ok})
    inputs = len({r['input'] for r in rows})
    parts = ['<!DOCTYPE html>', '<html lang="en"><head><meta charset="utf-8">',
             '<title>gyro_nodes fleet</title>', f'<style>{_CSS}</style></head><body>',
             '<h1>Dynamic errors of a fleet</h1>',
             f'<p>{inputs} input(s), {len(ships)} ship(s), {len(ok)} row(s), {len(errors)} '
             f'error row(s); gyro_nodes {html.escape(__version__)}; written '
             f'{time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}. The table: '
             '<a href="fleet.parquet">fleet.parquet</a>, <a href="fleet.csv">fleet.csv</a>.'
             '</p>']
    for ship in ships:
        png = png_bytes(ship_figure(ship, [r for r in ok if r['ship'] == ship]))
        b64 = base64.b64encode(png).decode('ascii')
        parts.append(f'<h2>Ship {html.escape(ship)}</h2><img src="data:image/png;base64,{b64}" '
                     f'alt="ship {html.escape(ship)}: measured and predicted std over time">')
    pages = sorted({(r['input'], r['report_page']) for r in ok if r.get('report_page')})
    if pages:
        parts.append('<h2>Pages of the inputs</h2><ul>')
        for source, page in pages:
            if page.startswith('failed: '):
                parts.append(f'<li>{html.escape(source)}: report {html.escape(page)}</li>')
                continue
            rel = os.path.relpath(page, os.path.abspath(out_dir))
            parts.append(f'<li><a href="{html.escape(rel)}">{html.escape(source)}</a></li>')
        parts.append('</ul>')
    if errors:
        parts.append('<h2 class="err">Inputs without rows</h2>')
        parts.append(_table_html(errors, ['input', 'stage', 'error_kind', 'reason']))
    parts.append('<h2>Rows</h2>')
    parts.append(_table_html(ok, ['input', 'ship', 'model', 'channel', 'span_s', 'samples',
                                  'std', 'theory_std', 'predicted_std', 'ident_K',
                                  'ident_predicted_std', 'theory_source',
                                  'measured_note']))
    parts.append('</body></html>')
    path = os.path.join(out_dir, 'index.html')
    atomic_write(path, lambda f: f.write('\n'.join(parts)), mode='w')
    return path
