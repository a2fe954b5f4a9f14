"""Node parameters: declarations, parameter files, refusals at start-up and at run time."""

import math

import pytest

from gyro_nodes.core import MODELS
from ros_helpers import param

KINDS = (
    'roll_generator',
    'gyrotachometer',
    'gyrostabilizer',
    'gyropendulum',
    'gyrocompass',
    'error_estimator',
)


def _node(kind, context, params=None, cli_args=None, namespace=None):
    from gyro_nodes.nodes.suite import NodeSpec, make_node

    extra = {'autostart': False} if kind == 'roll_generator' else {}
    return make_node(
        NodeSpec(kind, namespace=namespace, params=params or {}), context, cli_args, **extra
    )


@pytest.mark.parametrize('kind', KINDS)
def test_every_parameter_has_a_description_and_a_range(ros_context, kind):
    node = _node(kind, ros_context)
    try:
        names = [n for n in node._parameters if n != 'use_sim_time']
        assert names
        for d in node.describe_parameters(names):
            assert d.description, d.name
            value = node._table.values[d.name] if d.name in node._table.values else None
            if (
                isinstance(value, float)
                and not math.isnan(value)
                and d.name not in ('phase', 'a', 'psi_deg')
                and not node._table.specs[d.name].group
            ):
                assert d.floating_point_range or 'range' in d.additional_constraints, d.name
        if kind in MODELS:
            assert set(MODELS[kind].PARAMS) <= set(names)
            assert node.get_parameter('model').value == kind
    finally:
        node.destroy_node()


def test_defaults_are_the_paper_examples(ros_context):
    node = _node('gyrocompass', ros_context)
    gen = _node('roll_generator', ros_context)
    try:
        assert node.instrument.params == MODELS['gyrocompass']().params
        assert gen.roll.form == 'angle' and gen.roll.variance == 0.03
        assert gen.roll.nu == pytest.approx(0.8) and gen.rate_hz == 100.0
    finally:
        node.destroy_node()
        gen.destroy_node()


def test_parameter_file_loads(ros_context, tmp_path):
    path = tmp_path / 'ship.yaml'
    path.write_text(
        '/**:\n'
        '  ros__parameters:\n'
        '    form: rate\n'
        '    variance: 0.002\n'
        '    lam: 0.7\n'  # makes the default nu not given
        '    max_gap_s: 0.25\n'
        'roll_generator:\n'
        '  ros__parameters:\n'
        '    rate_hz: 40.0\n'
        '    seed: 5\n'
        '/ship/gyrotachometer:\n'
        '  ros__parameters:\n'
        '    T: 0.01\n'  # the normalized parameters replace H, J0, c, b
        '    xi: 0.7\n'
        'gyrocompass:\n'
        '  ros__parameters:\n'
        '    n: 10.0\n'  # replaces the default Tn
        'error_estimator:\n'
        '  ros__parameters:\n'
        '    inputs: [a/output, b/output]\n'
        "    limits: ['a/*: error_std=0.5']\n"
    )
    args = ['--ros-args', '--params-file', str(path)]
    gen = _node('roll_generator', ros_context, cli_args=args)
    tach = _node('gyrotachometer', ros_context, cli_args=args, namespace='ship')
    comp = _node('gyrocompass', ros_context, cli_args=args)
    est = _node('error_estimator', ros_context, cli_args=args)
    try:
        assert gen.roll.form == 'rate' and gen.roll.variance == 0.002 and gen.roll.lam == 0.7
        assert math.isnan(gen.get_parameter('nu').value)
        assert gen.rate_hz == 40.0 and gen.seed == 5
        assert tach.instrument.params['T'] == 0.01 and tach.instrument.params['xi'] == 0.7
        assert math.isnan(tach.get_parameter('H').value)
        assert tach.get_parameter('max_gap_s').value == 0.25 and tach._pipe._max_gap_s == 0.25
        assert comp.instrument.params['n'] == 10.0
        assert math.isnan(comp.get_parameter('Tn').value)
        assert list(est.inputs) == ['a/output', 'b/output']
        assert est._limits == [('a/*', {'error_std': 0.5})]
    finally:
        for n in (gen, tach, comp, est):
            n.destroy_node()


def test_parameter_overrides_load(ros_context):
    node = _node('gyrostabilizer', ros_context, {'A': 60.0, 'tau1': 0.01})
    try:
        assert node.instrument.params['A'] == 60.0 and node.instrument.params['tau1'] == 0.01
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    'kind,params,match',
    [
        ('roll_generator', {'mu': -1.0}, 'mu'),  # ROS range
        ('roll_generator', {'nu': 0.05}, 'nu = 0.05: must exceed mu'),  # the core
        ('roll_generator', {'form': 'choppy'}, 'form'),
        ('roll_generator', {'rate_hz': 0.0}, 'rate_hz'),
        ('gyrostabilizer', {'A': -50.0}, 'A'),
        ('gyrostabilizer', {'zeta_f': 300.0}, 'zeta_f = 300.0: must not exceed n'),
        ('gyropendulum', {'A_H': 0.1}, 'A_H = 0.1: give A_H and B_H both'),
        ('gyrocompass', {'rho': 1.5}, 'rho'),
        ('gyrocompass', {'zeta_n': 0.0}, 'zeta'),  # undamped: no stationary state
        ('gyrotachometer', {'T': 0.01, 'H': 11.0}, 'give either H, J0, c, b or T, xi, k'),
        ('gyrotachometer', {'b': 5}, 'b'),  # an integer for a double
        ('error_estimator', {'limits': ['alpha warn_std=1']}, 'limits'),
        ('error_estimator', {'inputs': ['bad topic']}, 'inputs'),
        ('error_estimator', {'window_s': -1.0}, 'window_s'),
    ],
)
def test_bad_parameter_refused_at_startup(ros_context, kind, params, match):
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
    )

    from gyro_nodes.core.errors import ParameterError

    with pytest.raises(
        (ParameterError, InvalidParameterValueException, InvalidParameterTypeException),
        match=match,
    ):
        _node(kind, ros_context, params)


@pytest.mark.parametrize(
    'kind,name,bad,match,good',
    [
        ('roll_generator', 'nu', 0.05, 'must exceed mu', 0.9),
        ('roll_generator', 'mu', -0.1, 'out of range', 0.2),
        ('roll_generator', 'form', 'choppy', "must be 'angle'", 'rate'),
        ('gyrostabilizer', 'm', -1.0, 'out of range', 120.0),
        ('gyrostabilizer', 'zeta_f', 300.0, 'must not exceed n', 10.0),
        ('gyrocompass', 'zeta_n', 0.0, 'undamped', 0.3),
        ('gyrocompass', 'rho', 1.0, 'rho = 1.0: must be < 1', 0.2),
        ('gyrotachometer', 'c', 0.0, 'c = 0.0: must be > 0', 500.0),
        ('error_estimator', 'limits', ['x: bogus=1'], 'expected warn_std', ['x: warn_std=1.0']),
        ('error_estimator', 'publish_hz', 0.0, 'publish_hz', 5.0),
    ],
)
def test_bad_parameter_refused_at_run_time(ros_context, kind, name, bad, match, good):
    node = _node(kind, ros_context)
    try:
        before = node._table.values[name]  # (limits is declared without a value)
        snapshot = dict(node._table.values)
        res = node.set_parameters([param(name, bad)])[0]
        assert not res.successful
        assert match in res.reason
        assert node._table.values[name] == before
        if before != []:
            assert node.get_parameter(name).value == before
        assert node._table.values == snapshot or all(
            (a == b) or (isinstance(a, float) and math.isnan(a) and math.isnan(b))
            for a, b in zip(node._table.values.values(), snapshot.values())
        )
        res = node.set_parameters([param(name, good)])[0]
        assert res.successful, res.reason
        assert node.get_parameter(name).value == good
    finally:
        node.destroy_node()


def test_run_time_change_rebuilds_the_instrument(ros_context):
    node = _node('gyrocompass', ros_context)
    try:
        old = node.instrument
        res = node.set_parameters([param('Tk', 3600.0)])[0]
        assert res.successful, res.reason
        assert node.instrument is not old
        assert node.instrument.params['k'] == pytest.approx(2 * math.pi / 3600.0)
        assert math.isnan(node.get_parameter('k').value)  # the alternative is not given now
        res = node.set_parameters([param('k', 1e-3)])[0]  # and back
        assert res.successful and math.isnan(node.get_parameter('Tk').value)
        assert node.instrument.params['Tk'] == pytest.approx(2 * math.pi / 1e-3)
    finally:
        node.destroy_node()


def test_model_is_read_only(ros_context):
    node = _node('gyropendulum', ros_context)
    try:
        res = node.set_parameters([param('model', 'gyrocompass')])[0]
        assert not res.successful and 'read-only' in res.reason
    finally:
        node.destroy_node()
