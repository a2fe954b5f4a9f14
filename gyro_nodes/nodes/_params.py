"""Parameter declarations of the nodes, built from the science core's declarations.

Every parameter is declared with its default, a :class:`ParameterDescriptor` with a
description and, where it has bounds, a ``FloatingPointRange`` or ``IntegerRange``. The
core's :class:`~gyro_nodes.core.instruments.Param` says whether a bound is open or closed;
a ROS range is always closed, so the exact range is also written into
``additional_constraints`` and enforced by building the core objects in the node's on-set
callback.

"Given or not": a parameter whose core default is ``None`` (``lam``/``nu`` of the roll, the
alternatives ``T, xi, k`` of the gyrotachometer, ``Tk``, ``n``, ``zeta`` of the compass,
``a_H`` of the pendulum) is declared with the default ``nan``, which means *not given*. A ROS
range would refuse ``nan``, so the members of a group of alternatives carry their range in
the description only. Within a group, the member given last wins: setting one at run time
sets the others to ``nan`` in the same atomic change (a pre-set callback), and at start-up a
member given in a parameter file makes the others that still hold their defaults ``nan``.
"""

import math
from dataclasses import dataclass, field

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.parameter import Parameter

__all__ = [
    'Spec',
    'ParameterTable',
    'ParameterCallbacks',
    'ParamsRecordPublisher',
    'float_spec',
    'float_array_spec',
    'core_spec',
]

_INF = float('inf')


@dataclass
class Spec:
    """One node parameter.

    Attributes
    ----------
    name : str
    default : object
        bool, int, float, str or list of str (the ROS type follows it); a list of floats
        with ``extra={'type': 'double_array'}`` (:func:`float_array_spec`).
    description : str
    low, high : float or None
        Bounds (None: unbounded).
    low_open, high_open : bool
        Whether the bound itself is excluded (ROS ranges are closed: see module notes).
    ranged : bool
        Whether to put a ROS range into the descriptor.
    group : str or None
        Name of the group of alternatives this parameter belongs to.
    read_only : bool
    """

    name: str
    default: object
    description: str
    low: float = None
    high: float = None
    low_open: bool = False
    high_open: bool = False
    ranged: bool = True
    group: str = None
    read_only: bool = False
    extra: dict = field(default_factory=dict)

    def range_text(self):
        if self.low is None and self.high is None:
            return ''
        lo = '(' if self.low_open or self.low is None else '['
        hi = ')' if self.high_open or self.high is None else ']'
        a = '-inf' if self.low is None else repr(self.low)
        b = 'inf' if self.high is None else repr(self.high)
        return f'{lo}{a}, {b}{hi}'

    def descriptor(self):
        text = self.range_text()
        constraints = f'range {text}' if text else ''
        if isinstance(self.default, float) and math.isnan(self.default):
            constraints = (constraints + '; ' if constraints else '') + 'nan: not given'
        d = ParameterDescriptor(
            description=self.description,
            additional_constraints=constraints,
            read_only=self.read_only,
        )
        if self.ranged and (self.low is not None or self.high is not None):
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [
                    IntegerRange(
                        from_value=int(self.low if self.low is not None else -(2**63)),
                        to_value=int(self.high if self.high is not None else 2**63 - 1),
                        step=1,
                    )
                ]
            elif isinstance(self.default, float):
                d.floating_point_range = [
                    FloatingPointRange(
                        from_value=float(self.low if self.low is not None else -_INF),
                        to_value=float(self.high if self.high is not None else _INF),
                        step=0.0,
                    )
                ]
        if self.is_double_array and not self.default:
            d.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        elif isinstance(self.default, list) and not self.default:
            d.type = ParameterType.PARAMETER_STRING_ARRAY
        return d

    @property
    def is_double_array(self):
        return self.extra.get('type') == 'double_array'

    def declared_default(self):
        """The value to declare (an empty list needs its type spelled out)."""
        if isinstance(self.default, list) and not self.default:
            return (
                Parameter.Type.DOUBLE_ARRAY
                if self.is_double_array
                else Parameter.Type.STRING_ARRAY
            )
        return self.default


def float_spec(
    name, default, description, low=None, high=None, low_open=False, high_open=False, **kw
):
    """A double parameter (``default`` made a float)."""
    return Spec(name, float(default), description, low, high, low_open, high_open, **kw)


def float_array_spec(name, description, **kw):
    """A double-array parameter, empty (not given) by default."""
    return Spec(name, [], description, extra={'type': 'double_array'}, **kw)


def _as_value(spec, value):
    """A parameter value as the table keeps it: a double given as an integer is a float,
    an array is a list (rclpy gives ``array.array``), an unset array is empty."""
    if isinstance(spec.default, list):
        return [] if value is None else list(value)
    if isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def core_spec(name, param, group=None):
    """The spec of a core :class:`~gyro_nodes.core.instruments.Param` (nan: not given)."""
    default = math.nan if param.default is None else float(param.default)
    ranged = group is None and param.default is not None
    return Spec(
        name,
        default,
        param.description,
        param.low,
        param.high,
        param.low_open,
        param.high_open,
        ranged=ranged,
        group=group,
    )


def is_given(value):
    """A double parameter is given unless it is nan, an array unless it is empty."""
    if isinstance(value, (list, tuple)):
        return len(value) > 0
    return not (isinstance(value, float) and math.isnan(value))


class ParameterTable:
    """Declares the specs on a node, keeps the values, resolves groups of alternatives.

    Parameters
    ----------
    node : rclpy.node.Node
    specs : sequence of Spec
    groups : dict
        group name -> list of member lists; a member list is a set of parameters given
        together (the gyrotachometer's ``[H, J0, c, b]`` against ``[T, xi, k]``). Giving any
        parameter of one list makes the parameters of the other lists not given.
    """

    def __init__(self, node, specs, groups=None):
        self.node = node
        self.specs = {s.name: s for s in specs}
        self.groups = dict(groups or {})
        self.values = {}
        for s in specs:
            p = node.declare_parameter(s.name, s.declared_default(), s.descriptor())
            self.values[s.name] = _as_value(s, p.value)
        self._startup_groups()

    # -- groups ------------------------------------------------------------------
    def _others(self, name):
        """Parameters of the other member lists of ``name``'s group."""
        s = self.specs.get(name)
        if s is None or s.group is None:
            return []
        out = []
        for members in self.groups[s.group]:
            if name not in members:
                out.extend(members)
        return out

    def _startup_groups(self):
        """A member given in a parameter file wins over the defaults of the others."""
        changes = {}
        for group, lists in self.groups.items():
            overridden = [n for members in lists for n in members if self._differs_from_default(n)]
            if not overridden:
                continue
            for n in self._others(overridden[0]):
                if n not in overridden and is_given(self.values[n]):
                    changes[n] = self._not_given(n)
        if changes:
            self.node.set_parameters([self._parameter(n, v) for n, v in changes.items()])
            self.values.update(changes)

    def _not_given(self, name):
        """The value that means *not given*: nan for a double, empty for an array."""
        return [] if self.specs[name].is_double_array else math.nan

    def _parameter(self, name, value):
        if self.specs[name].is_double_array:
            return Parameter(name, Parameter.Type.DOUBLE_ARRAY, list(value))
        return Parameter(name, value=value)

    def _differs_from_default(self, name):
        d, v = self.specs[name].default, self.values[name]
        if isinstance(d, float) and math.isnan(d):
            return is_given(v)
        return v != d

    def pre_set(self, params):
        """Pre-set callback: a member of a group given now makes the other lists nan."""
        names = {p.name for p in params}
        extra = []
        for p in params:
            if (
                p.name in self.specs
                and p.type_ in (Parameter.Type.DOUBLE, Parameter.Type.DOUBLE_ARRAY)
                and is_given(_as_value(self.specs[p.name], p.value))
            ):
                for other in self._others(p.name):
                    if other not in names and is_given(self.values.get(other)):
                        extra.append(self._parameter(other, self._not_given(other)))
                        names.add(other)
        return list(params) + extra

    # -- values ------------------------------------------------------------------
    def prospective(self, params):
        """The values after applying ``params`` (Parameter list) to the current ones."""
        v = dict(self.values)
        for p in params:
            if p.name in self.specs:
                v[p.name] = _as_value(self.specs[p.name], p.value)
        return v

    def check(self, values):
        """Enforce every spec's exact range (open or closed) on ``values``.

        Raises
        ------
        ParameterError
            Naming the first parameter out of its range (nan, not given, passes).
        """
        # the science core: only when a value is checked
        from gyro_nodes.core.errors import ParameterError

        for name, s in self.specs.items():
            v = values.get(name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not is_given(v):
                continue
            if isinstance(v, float) and not math.isfinite(v):
                raise ParameterError(name, v, 'must be finite')
            if s.low is not None and (v <= s.low if s.low_open else v < s.low):
                raise ParameterError(name, v, f'must be {">" if s.low_open else ">="} {s.low}')
            if s.high is not None and (v >= s.high if s.high_open else v > s.high):
                raise ParameterError(name, v, f'must be {"<" if s.high_open else "<="} {s.high}')
        return values

    def commit(self, params):
        self.values = self.prospective(params)

    @staticmethod
    def given(values, names):
        """``{name: value}`` of the given (not nan) parameters among ``names``."""
        return {n: values[n] for n in names if is_given(values[n])}


class ParameterCallbacks:
    """The parameter callbacks of every node: groups, validation by building, then applying.

    Installs the table's pre-set callback (groups of alternatives), an on-set callback that
    builds the core objects from the prospective values (``build(values)``, whose exception
    of one of ``refusals`` refuses the change with its message as the reason, the old values
    kept), and a post-set callback that commits the values and calls
    ``apply(built, params)`` once the change is accepted. Changes that touch none of the
    table's parameters (``use_sim_time``...) are left alone.

    Parameters
    ----------
    node : rclpy.node.Node
    table : ParameterTable
    build : callable
        ``build(values) -> built``; raises to refuse.
    apply : callable
        ``apply(built, params)`` with the accepted :class:`Parameter` list.
    refusals : tuple of exception types
    """

    def __init__(self, node, table, build, apply, refusals=(ValueError,)):
        # the science core: only when a table is made
        from gyro_nodes.core.errors import ParameterError

        self.table = table
        self._build = build
        self._apply = apply
        self._refusals = (ParameterError, *refusals)
        self._pending = None
        node.add_pre_set_parameters_callback(table.pre_set)
        node.add_on_set_parameters_callback(self.on_set)
        node.add_post_set_parameters_callback(self.post_set)

    def _ours(self, params):
        return any(p.name in self.table.specs for p in params)

    def on_set(self, params):
        self._pending = None
        if not self._ours(params):
            return SetParametersResult(successful=True)
        try:
            self._pending = self._build(self.table.prospective(params))
        except self._refusals as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def post_set(self, params):
        if self._pending is None:
            return
        built, self._pending = self._pending, None
        self.table.commit(params)
        self._apply(built, params)


class ParamsRecordPublisher:
    """``<node>/params``: the node's parameters as a latched JSON record, on every change.

    See :mod:`gyro_nodes.pipeline.param_records` for the record. ``extra()`` gives the record's
    top-level keys beyond the parameters, ``after()`` its ``after_ns``, ``params()`` its
    parameters (default: every value of ``table``).
    """

    def __init__(self, node, kind, table, extra=None, after=None, params=None):
        # ROS messages: only when a record publisher is made
        from std_msgs.msg import String

        # _common: only when a record publisher is made
        from ._common import QOS_LATCHED

        self.node = node
        self.kind = kind
        self.table = table
        self._extra = extra or dict
        self._after = after or (lambda: None)
        self._params = params or (lambda: self.table.values)
        self._string = String
        self.seq = 0
        self.pub = node.create_publisher(String, f'{node.get_name()}/params', QOS_LATCHED)
        self.last = None

    def publish(self, changed=()):
        """Publish the current values; returns the JSON text."""
        # the record's format: only when a record is published
        from gyro_nodes.pipeline.param_records import params_record_json

        text = params_record_json(
            self.node.get_fully_qualified_name(),
            self.kind,
            self._params(),
            seq=self.seq,
            after_ns=self._after(),
            changed=changed,
            **self._extra(),
        )
        self.seq += 1
        self.last = text
        self.pub.publish(self._string(data=text))
        return text
