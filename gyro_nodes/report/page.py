"""The report: figures and verdict of one input, written as one self-contained HTML page.

:func:`build_report` turns a :class:`~gyro_nodes.report.data.ReportData` into a
:class:`Report` (the verdict rows, the figures, the notes); :func:`write_report` writes
``DIR/index.html`` (every figure embedded as a base64 PNG ``data:`` URI, the style inline, no
script, nothing fetched: it opens from the file system) and each figure as ``DIR/<key>.png``
beside it; :func:`make_report` does both from a path.

The page is assembled with :mod:`html` escaping by hand rather than by a template engine:
it is one fixed layout of a few sections, and a dependency for it would buy nothing.
"""

import base64
import html
import json
import math
import os
import time
from dataclasses import dataclass, field

from . import figures as F
from . import model as M
from .data import load_input

__all__ = ['Report', 'VerdictRow', 'build_report', 'write_report', 'make_report', 'LEVELS']

LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


@dataclass
class VerdictRow:
    """One channel of the verdict table."""

    name: str
    samples: int
    std: float
    ci_low: float
    ci_high: float
    theory: float
    predicted: float
    ratio: float
    level: str
    verdict: str
    inside: object            # True, False or None (no interval or no theory)
    unit: str = ''
    predicted_low: float = math.nan
    predicted_high: float = math.nan

    def as_dict(self):
        d = dict(self.__dict__)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()}


@dataclass
class Report:
    """What :func:`build_report` computed."""

    source: str
    kind: str
    verdict: list = field(default_factory=list)
    figures: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    seconds: float = 0.0
    files: list = field(default_factory=list)
    sensors: dict = field(default_factory=dict)  # motion sensor node -> stamps, params

    def as_dict(self):
        return {'source': self.source, 'kind': self.kind,
                'verdict': [r.as_dict() for r in self.verdict],
                'figures': [{'key': f.key, 'title': f.title, 'file': f'{f.key}.png',
                             'numbers': dict(f.numbers), 'notes': f.notes}
                            for f in self.figures],
                'notes': self.notes, 'seconds': self.seconds, 'files': self.files,
                'sensors': self.sensors}


def _num(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _verdict(ch, status, predicted):
    unit = M.channel_unit(ch.model, ch.channel)
    n = ch.last('samples')
    std, th = ch.last('std'), ch.last('theory_std')
    lo, hi = ch.last('ci95_variance_low'), ch.last('ci95_variance_high')
    lo_s = math.sqrt(max(lo, 0.0)) if math.isfinite(lo) else math.nan
    hi_s = math.sqrt(hi) if math.isfinite(hi) else math.nan
    level = ch.last('level')
    level = LEVELS.get(int(level), '?') if math.isfinite(level) else 'STALE'
    inside = None
    if not math.isfinite(n) or n == 0:
        text = 'no accepted sample: nothing to judge'
        rej = ch.last('rejected')
        if math.isfinite(rej) and rej > 0:
            text = f'no accepted sample ({int(rej)} rejected): nothing to judge'
    elif not math.isfinite(th):
        why = status.get('message', '') if status else ''
        text = 'no theory for this channel' + (f' ({why})' if why else '')
    elif not math.isfinite(lo_s):
        b_s, b = _num(status.get('batch_s')), _num(status.get('batches'))
        text = 'no 95% interval yet'
        if math.isfinite(b_s):
            text += f' (needs 10 batches of {b_s:.0f} s, has {int(b) if math.isfinite(b) else 0})'
    else:
        inside = bool(lo_s <= th <= hi_s)
        text = (f'theory {th:.4g} {unit} is {"inside" if inside else "OUTSIDE"} the 95% '
                f'interval [{lo_s:.4g}, {hi_s:.4g}] {unit}')
        s_th = _num((status or {}).get('sampled_theory_std'))
        note = (status or {}).get('sampling_note')
        if note and math.isfinite(s_th):
            # the statistics estimate the sampled path: judged against its theory
            inside = bool(lo_s <= s_th <= hi_s)
            text = (f"{note}; the sampled path's theory {s_th:.4g} {unit} is "
                    f'{"inside" if inside else "OUTSIDE"} the 95% interval [{lo_s:.4g}, '
                    f'{hi_s:.4g}] {unit} (the theory {th:.4g} {unit} is not a number to '
                    'compare here)')
    tm = ch.last('theory_mean')
    if math.isfinite(tm) and tm != 0.0 and math.isfinite(n) and n > 0:
        m = ch.last('mean')
        mlo, mhi = _num(status.get('ci95_mean_low')), _num(status.get('ci95_mean_high'))
        text += f'; mean {m:.4g} {unit} against the theory mean {tm:.4g} {unit}'
        if math.isfinite(mlo) and math.isfinite(mhi):
            text += (f' ({"inside" if mlo <= tm <= mhi else "OUTSIDE"} its interval '
                     f'[{mlo:.4g}, {mhi:.4g}])')
    pred, p_lo, p_hi = math.nan, math.nan, math.nan
    if predicted is not None and predicted.get('std') is not None:
        pred = float(predicted['std'])
        p_lo = _num(predicted.get('std_ci95_low'))
        p_hi = _num(predicted.get('std_ci95_high'))
        if math.isfinite(lo_s):
            overlap = p_lo <= hi_s and lo_s <= p_hi if math.isfinite(p_lo) else \
                lo_s <= pred <= hi_s
            text += (f'; predicted (identified roll) {pred:.4g} {unit}'
                     + (f' [{p_lo:.4g}, {p_hi:.4g}]' if math.isfinite(p_lo) else '')
                     + (', consistent with the interval' if overlap else
                        ', NOT consistent with the interval'))
    return VerdictRow(ch.name, int(n) if math.isfinite(n) else 0, std, lo_s, hi_s, th, pred,
                      ch.last('std_ratio'), level, text, inside, unit, p_lo, p_hi)


def _record_rows(ns, doc):
    """Verdict rows of a record's cross-check: the replay's empirical std and its interval
    beside the std predicted under the identified roll and its interval."""
    rows = []
    if doc is None:
        return rows
    for name, ch in doc['channels'].items():
        model, channel = name.split('/', 1)
        unit = M.channel_unit(model, channel)
        e, p = ch.get('empirical') or {}, ch.get('predicted') or {}
        std, lo, hi = _num(e.get('std')), _num(e.get('std_ci95_low')), _num(e.get('std_ci95_high'))
        pred, plo, phi = (_num(p.get('std')), _num(p.get('std_ci95_low')),
                          _num(p.get('std_ci95_high')))
        inside = None
        if math.isfinite(pred) and math.isfinite(std):
            text = f'predicted (identified roll) {pred:.4g} {unit}'
            if math.isfinite(plo):
                text += f' [{plo:.4g}, {phi:.4g}]'
            text += f"; the replay's empirical std {std:.4g} {unit}"
            if math.isfinite(lo):
                text += f' [{lo:.4g}, {hi:.4g}]'
            if ch.get('resolved') is False:
                why = '; '.join(str(w) for w in ch.get('unresolved_reasons') or ())
                text += (": not resolved by the record's sampling, no verdict"
                         + (f' ({why})' if why else ''))
            elif math.isfinite(lo):
                inside = bool(plo <= hi and lo <= phi) if math.isfinite(plo) else \
                    bool(lo <= pred <= hi)
                text += ': ' + ('consistent' if inside else 'NOT consistent')
            else:
                text += ' (no 95% interval: too few batches)'
        elif math.isfinite(pred):
            text = f'predicted (identified roll) {pred:.4g} {unit}; no replay sample'
        else:
            text = 'no prediction: ' + str(p.get('reason') or 'the identification refused')
        rows.append(VerdictRow(f'{ns}/{name}'.strip('/'), int(_num(e.get('samples')) or 0)
                               if math.isfinite(_num(e.get('samples'))) else 0, std, lo, hi,
                               math.nan, pred, std / pred if pred else math.nan, 'replay',
                               text, inside, unit, plo, phi))
    return rows


def _record_note(doc):
    ident = doc.get('identification') or {}
    params = doc.get('parameters') or {}
    given = [m for m, v in params.items() if v]
    return ('the verdict of a record: each channel predicted under the roll identified '
            f"from it (K = {ident.get('K')}), beside the replay of the record through the "
            f"instruments ({doc.get('replay_rate')} as the rate); instrument parameters: "
            + (f"the parameter file for {', '.join(given)}, " if given else '')
            + ("the paper's defaults" + (' for the others' if given else '')
               if len(given) < len(params) else ''))


def _deg(x):
    return math.degrees(x) if x is not None else math.nan


def _gyrocompass_row(ns, gc):
    raw, cor, pred = gc['raw'], gc['latency_corrected'], gc.get('predicted') or {}
    std, lo, hi = raw['std'], _num(raw['std_ci95_low']), _num(raw['std_ci95_high'])
    text = (f"measured against {gc['reference']} over {gc['overlap_s']:.0f} s: std "
            f"{_deg(std):.3g} deg")
    if math.isfinite(lo):
        text += f' [{_deg(lo):.3g}, {_deg(hi):.3g}]'
    text += f", mean {_deg(raw['mean']):.3g} deg; relative latency {gc['latency_s']:.3g} s"
    if gc.get('latency_ci95_low') is not None:
        text += f" [{gc['latency_ci95_low']:.3g}, {gc['latency_ci95_high']:.3g}]"
    text += (' (the gyrocompass late)' if gc['latency_s'] > 0 else ' (the gyrocompass early)')
    text += f"; corrected for it, std {_deg(cor['std']):.3g} deg"
    if cor.get('std_ci95_low') is not None:
        text += f" [{_deg(cor['std_ci95_low']):.3g}, {_deg(cor['std_ci95_high']):.3g}]"
    pstd = _num(pred.get('std'))
    plo, phi = _num(pred.get('std_ci95_low')), _num(pred.get('std_ci95_high'))
    if math.isfinite(pstd):
        text += (f'; predicted rolling deviation (identified roll) std {_deg(pstd):.3g} deg'
                 + (f' [{_deg(plo):.3g}, {_deg(phi):.3g}]' if math.isfinite(plo) else '')
                 + f", mean {_deg(_num(pred.get('mean'))):.3g} deg")
    else:
        text += '; no predicted rolling deviation (the roll is not identified)'
    name = f"{ns}/{gc['channel']}".strip('/')
    return VerdictRow(name, int(raw['samples']), std, lo, hi, math.nan, pstd,
                      std / pstd if math.isfinite(pstd) and pstd else math.nan, 'measured',
                      text, None, 'rad', plo, phi)


def _gyrocompass_note(gc):
    corr = gc.get('corr_roll')
    return (f"gyrocompass: the heading difference's spectral peak at "
            f"{gc['peak_period_s']:.3g} s, correlation {gc['corr_rate']:.2f} with the heading "
            'rate' + (f' and {corr:.2f} with the roll' if corr is not None else '')
            + f"; the log's mean heading {gc['mean_heading_deg']:.1f} deg; the compass model's "
            f"parameters: {gc['parameters_source']}")


def _sensor(rec):
    """A motion sensor's record for the report: its settings and its stamps in words."""
    from ..pipeline.param_records import describe_stamps  # the records: only when present

    params = dict(rec.get('params') or {})
    return {'stamps': describe_stamps(params), 'params': params,
            'sources': list(rec.get('sources') or [])}


def _sensor_note(node, d):
    p = d['params']
    return (f"motion sensor {node}: stamps {d['stamps']}; source {', '.join(d['sources'])}; "
            f"gyrocompass talkers {','.join(p.get('gyrocompass_talkers') or [])}")


def build_report(data, param_file=None, overrides=None, design_limit=None, identify=None):
    """The verdict and the figures of ``data``.

    Parameters
    ----------
    data : ReportData
    param_file : str or ParamFile, optional
        Instrument parameters (a ROS 2 parameter file, as ``replay --param-file``).
    overrides : dict, optional
        ``{'<ns>/<model>': {name: value}}``: the parameters of the run (the demo's).
    design_limit : float, optional
        Limit on the gyrotachometer error std for the design figure (rad/s); default the
        estimator's ``error_std`` for that channel, else :data:`model.DESIGN_LIMIT_DEFAULT`.
    identify : bool, optional
        Identify each ship's roll (:mod:`gyro_nodes.core.identify`): its spectrum with a
        95% band on the roll figure, and the predicted std of every channel. Default: for a
        roll record (nothing else to show), not for a bag of the suite, whose roll law is
        declared and where the identification (about 10 s of a core for an hour of roll)
        would take most of the report's time.
    """
    t0 = time.perf_counter()
    rep = Report(data.source, data.kind, notes=list(data.notes))
    for node, rec in data.sensors.items():
        rep.sensors[node] = _sensor(rec)
        rep.notes.append(_sensor_note(node, rep.sensors[node]))
    if identify is None:
        identify = data.kind == 'roll'
    idents = {}
    for ns, ship in data.ships.items():
        ident, note = M.identify_ship(ship) if identify else (None, '')
        idents[ns] = ident
        rep.figures.append(F.roll_figure(ship, ident, note))
        if not data.channels:       # a record: the identified roll's predictions, replayed
            doc, why = M.record_cross_check(ship, ident, param_file)
            rep.verdict += _record_rows(ns, doc)
            rep.notes += [why] if why else []
            if doc is not None:
                rep.notes.append(_record_note(doc))
        gc, why = M.gyrocompass_measured(ship, ident, param_file)
        rep.notes += [why] if why else []
        if gc is not None:
            rep.verdict.append(_gyrocompass_row(ns, gc))
            rep.notes.append(_gyrocompass_note(gc))
    if not identify and data.kind == 'suite' and data.ships:
        rep.notes.append('the roll is not identified (the declared law is drawn): '
                         'gyro-errors report --identify draws the identified one and the '
                         'predicted stds')
    instruments = M.build_instruments(data, param_file, overrides)
    for ins in instruments.values():
        rep.notes += ins.notes
    predictions = {}
    for name, ch in data.channels.items():
        key = f'{ch.ns}/{ch.model}'.strip('/')
        ins = instruments.get(key)
        preds = predictions.get(key)
        if preds is None and key not in predictions:
            preds = predictions[key] = M.identified_predictions(idents.get(ch.ns), ins)
        pred = (preds or {}).get(ch.channel)
        rep.verdict.append(_verdict(ch, data.status.get(name, {}), pred))
        rep.figures.append(F.channel_figure(ch, ins, pred, data.status.get(name)))
    for ins in instruments.values():
        rep.figures.append(F.response_figure(ins))
    for ins in instruments.values():
        if ins.model == 'gyrocompass':
            rep.figures.append(F.compass_figure(ins))
    for ins in instruments.values():
        if ins.model == 'gyrotachometer' and ins.inst is not None:
            limit = design_limit
            if limit is None:
                limit = _num(data.status.get(f'{ins.label}/error', {}).get('error_std'))
                limit = limit if math.isfinite(limit) and limit > 0 else M.DESIGN_LIMIT_DEFAULT
            rep.figures.append(F.design_figure(ins, limit))
    if data.kind == 'suite':
        rep.figures.append(F.health_figure(data.health))
    if data.kind == 'empty':
        rep.notes.append('nothing to draw: the input has no roll samples and no estimator '
                         'statistics')
    for f in rep.figures:
        rep.notes += [n for n in f.notes if n not in rep.notes]
    rep.seconds = time.perf_counter() - t0
    return rep


_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:1.5em;color:#222;
max-width:1500px}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.2em;margin-top:1.6em;
border-bottom:1px solid #ccc}
table{border-collapse:collapse;font-size:.9em}td,th{border:1px solid #ccc;padding:.2em .5em;
text-align:left;vertical-align:top}th{background:#f2f2f2}
td.num{text-align:right;font-variant-numeric:tabular-nums}
.fig{display:grid;grid-template-columns:minmax(0,1fr) minmax(260px,360px);gap:1em;
align-items:start;margin:.8em 0}
.fig img{width:100%;height:auto;border:1px solid #ddd}
.ok{color:#1a7f37}.bad{color:#b42318;font-weight:bold}.none{color:#666}
.notes li{margin:.2em 0}.meta{color:#555;font-size:.9em}
"""


def _cell(x, unit=''):
    return html.escape(F.fmt(x, 4, unit))


def _pred(r):
    text = F.fmt(r.predicted, 4, r.unit)
    if math.isfinite(r.predicted_low):
        text += f' [{r.predicted_low:.4g}, {r.predicted_high:.4g}]'
    return text


def _verdict_html(rows):
    if not rows:
        return ('<p>No estimator statistics in this input and no roll identified: no '
                'verdict.</p>')
    head = ('channel', 'samples', 'std', 'std 95% interval', 'theory std', 'predicted std',
            'std / theory', 'level')
    out = ['<table id="verdict"><tr>' + ''.join(f'<th>{h}</th>' for h in head) + '</tr>']
    for r in rows:
        ci = '-' if not math.isfinite(r.ci_low) else \
            f'[{r.ci_low:.4g}, {r.ci_high:.4g}] {r.unit}'
        out.append(
            f'<tr><td>{html.escape(r.name)}</td><td class="num">{r.samples}</td>'
            f'<td class="num">{_cell(r.std, r.unit)}</td><td class="num">{html.escape(ci)}</td>'
            f'<td class="num">{_cell(r.theory, r.unit)}</td>'
            f'<td class="num">{html.escape(_pred(r))}</td>'
            f'<td class="num">{_cell(r.ratio)}</td><td>{html.escape(r.level)}</td></tr>')
    out.append('</table><ul id="verdict-lines">')
    for r in rows:
        cls = 'none' if r.inside is None else ('ok' if r.inside else 'bad')
        out.append(f'<li class="{cls}"><b>{html.escape(r.name)}</b>: '
                   f'{html.escape(r.verdict)}</li>')
    out.append('</ul>')
    return '\n'.join(out)


def _section(kind):
    return {'roll': 'Roll', 'channel': 'Error channels', 'response': 'Frequency responses',
            'compass': 'Gyrocompass', 'design': 'Gyrotachometer design',
            'health': 'Health'}.get(kind, kind)


def _page(rep, pngs):
    parts = ['<!DOCTYPE html>', '<html lang="en"><head><meta charset="utf-8">',
             f'<title>gyro_nodes report: {html.escape(os.path.basename(rep.source))}</title>',
             f'<style>{_CSS}</style></head><body>',
             f'<h1>Dynamic errors: report of {html.escape(rep.source)}</h1>',
             f'<p class="meta">input: {html.escape(rep.kind)}; made by gyro-errors report on '
             f'{time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}; '
             f'{len(rep.figures)} figures</p>',
             '<h2>Verdict</h2>', _verdict_html(rep.verdict)]
    if rep.notes:
        parts.append('<h2>Notes</h2><ul class="notes">')
        parts += [f'<li>{html.escape(n)}</li>' for n in rep.notes]
        parts.append('</ul>')
    current = None
    for f in rep.figures:
        kind = f.key.split('_', 1)[0]
        if kind != current:
            parts.append(f'<h2>{_section(kind)}</h2>')
            current = kind
        b64 = base64.b64encode(pngs[f.key]).decode('ascii')
        rows = ''.join(f'<tr><td>{html.escape(k)}</td><td class="num">{html.escape(v)}</td>'
                       f'</tr>' for k, v in f.numbers)
        rows += ''.join(f'<tr><td>note</td><td>{html.escape(n)}</td></tr>' for n in f.notes)
        parts.append(f'<div class="fig" id="{html.escape(f.key)}">'
                     f'<img src="data:image/png;base64,{b64}" alt="{html.escape(f.title)}">'
                     f'<table><tr><th colspan="2">{html.escape(f.title)}</th></tr>{rows}'
                     '</table></div>')
    parts.append('</body></html>')
    return '\n'.join(parts)


def write_report(rep, out_dir):
    """Write ``out_dir/index.html`` and every figure's PNG; returns the page's path."""
    os.makedirs(out_dir, exist_ok=True)
    pngs = {}
    for f in rep.figures:
        pngs[f.key] = F.png_bytes(f.fig)
        path = os.path.join(out_dir, f'{f.key}.png')
        with open(path, 'wb') as fh:
            fh.write(pngs[f.key])
        rep.files.append(path)
    page = os.path.join(out_dir, 'index.html')
    with open(page, 'w', encoding='utf-8') as fh:
        fh.write(_page(rep, pngs))
    rep.files.insert(0, page)
    return page


def make_report(source, out_dir, param_file=None, overrides=None, design_limit=None,
                roll_from=None, identify=None):
    """Read ``source``, build its report and write it into ``out_dir``; returns the Report.

    ``roll_from``: another input (the bag a replay read) whose rolls stand in for those
    missing from ``source`` (a replay's output holds no roll unless ``--copy-input``).
    """
    t0 = time.perf_counter()
    data = load_input(source)
    if roll_from is not None:
        extra = load_input(roll_from)
        for ns, ship in extra.ships.items():
            if ns not in data.ships:
                ship.notes.append(f'roll read from {roll_from}')
                data.ships[ns] = ship
        data.notes = [n for n in data.notes if not n.startswith('the bag has no roll')]
    rep = build_report(data, param_file, overrides, design_limit, identify)
    write_report(rep, out_dir)
    rep.seconds = time.perf_counter() - t0
    return rep


def report_json(rep):
    """The report as one JSON text (no nan)."""
    return json.dumps(rep.as_dict(), allow_nan=False)
