"""The Foxglove layout of the suite (``config/foxglove_layout.json``), made by :func:`layout`.

One tab per instrument of the demo, each with a Plot panel per channel of
``/estimator/<ns>/<model>/<channel>`` (``std_msgs/Float64MultiArray``, fields
:data:`gyro_nodes.pipeline.STAT_FIELDS`): the running std, the bounds of its 95% interval
(square roots of ``ci95_variance_low/high`` by Foxglove's ``.@sqrt``) and the theory std;
and a tab of the roll of each ship: the angle (``orientation.@rpy.roll``) and the rate
(``angular_velocity.x``) of ``/<ns>/roll/imu``. Opened on a bag of the demo or on a live
suite, it shows what the report's channel figures show, as the data arrive.

``python -m gyro_nodes.report.foxglove`` writes the file; a test checks that the committed
file is what this module writes and that every path names a topic and field of a demo bag.
"""

import json
import sys

from ..pipeline import STAT_FIELDS
from .model import channel_unit

__all__ = ['DEMO_CHANNELS', 'DEMO_ROLLS', 'layout', 'plot_paths']

#: The demo's channels (``gyro_nodes.nodes.demo``): ``(ns, model, [channels])``.
DEMO_CHANNELS = (
    ('rivkin', 'gyrotachometer', ('error', 'reading')),
    ('roitenberg', 'gyrostabilizer', ('alpha', 'beta')),
    ('roitenberg', 'gyropendulum', ('alpha', 'beta')),
    ('roitenberg', 'gyrocompass', ('deviation', 'gamma')),
)
#: The demo's rolls: ``(ns, has an angle)`` (Rivkin's rate form has none).
DEMO_ROLLS = (('rivkin', False), ('roitenberg', True))


def _field(name):
    return STAT_FIELDS.index(name)


def plot_paths(ns, model, channel):
    """The series of one channel's plot: ``[(message path, label)]``."""
    topic = f'/estimator/{ns}/{model}/{channel}'
    return [
        (f'{topic}.data[{_field("std")}]', 'std (run)'),
        (f'{topic}.data[{_field("window_std")}]', 'std (window)'),
        (f'{topic}.data[{_field("ci95_variance_low")}].@sqrt', '95% interval, low'),
        (f'{topic}.data[{_field("ci95_variance_high")}].@sqrt', '95% interval, high'),
        (f'{topic}.data[{_field("theory_std")}]', 'theory std'),
    ]


def _plot(title, series):
    return {
        'foxglovePanelTitle': title,
        'paths': [{'value': v, 'enabled': True, 'timestampMethod': 'receiveTime',
                   'label': label} for v, label in series],
        'showXAxisLabels': True,
        'showYAxisLabels': True,
        'showLegend': True,
        'legendDisplay': 'floating',
        'showPlotValuesInLegend': True,
        'isSynced': True,
        'xAxisVal': 'timestamp',
        'sidebarDimension': 240,
    }


def _stack(ids):
    """A Foxglove mosaic splitting ``ids`` evenly in a column."""
    if len(ids) == 1:
        return ids[0]
    return {'direction': 'column', 'first': ids[0], 'second': _stack(ids[1:]),
            'splitPercentage': 100.0 / len(ids)}


def layout(channels=DEMO_CHANNELS, rolls=DEMO_ROLLS):
    """The layout as a dict (Foxglove's layout JSON)."""
    config, tabs = {}, []
    roll_ids = []
    for ns, has_angle in rolls:
        series = [(f'/{ns}/roll/imu.angular_velocity.x', "rate u = theta' (rad/s)")]
        if has_angle:
            series.insert(0, (f'/{ns}/roll/imu.orientation.@rpy.roll', 'angle theta (rad)'))
        pid = f'Plot!roll_{ns}'
        config[pid] = _plot(f'{ns}: roll', series)
        roll_ids.append(pid)
    tabs.append({'title': 'roll', 'layout': _stack(roll_ids)})
    for ns, model, chans in channels:
        ids = []
        for ch in chans:
            pid = f'Plot!{ns}_{model}_{ch}'
            unit = channel_unit(model, ch)
            config[pid] = _plot(f'{ns}/{model}/{ch}: std, 95% interval, theory ({unit})',
                                plot_paths(ns, model, ch))
            ids.append(pid)
        tabs.append({'title': f'{ns}/{model}', 'layout': _stack(ids)})
    config['Tab!gyro_nodes'] = {'activeTabIdx': 1, 'tabs': tabs}
    return {'configById': config, 'globalVariables': {}, 'userNodes': {},
            'playbackConfig': {'speed': 1.0}, 'layout': 'Tab!gyro_nodes'}


def text():
    """The file's text."""
    return json.dumps(layout(), indent=2, sort_keys=True) + '\n'


def main(argv=None):
    """Write the layout to the path given (default ``config/foxglove_layout.json``)."""
    argv = sys.argv[1:] if argv is None else argv
    path = argv[0] if argv else 'config/foxglove_layout.json'
    with open(path, 'w', encoding='utf-8') as f:
        f.write(text())
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
