"""Exceptions of the science core: every refusal names the parameter and says why."""

import math

__all__ = ['ParameterError', 'InfiniteVarianceError', 'UnstableInstrumentError',
           'finite_number']


class ParameterError(ValueError):
    """A parameter is unknown or has an impossible value.

    Attributes
    ----------
    name : str
        The parameter, by its MODELS.md section-4 name.
    value : object
        The value that was refused.
    reason : str
        Why it was refused.
    """

    def __init__(self, name, value, reason):
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f'{name} = {value!r}: {reason}')


class UnstableInstrumentError(ParameterError):
    """The instrument's homogeneous dynamics are not asymptotically stable."""


class InfiniteVarianceError(ValueError):
    """An output has no finite stationary variance (white noise reaches it)."""

    def __init__(self, channel, reason):
        self.channel = channel
        self.reason = reason
        super().__init__(f'{channel}: infinite variance: {reason}')


def finite_number(name, value):
    """``float(value)``, refused with a :class:`ParameterError` naming ``name`` unless it is a
    finite number (the first check of every parameter of the instruments and closed forms)."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, 'must be a number') from None
    if not math.isfinite(value):
        raise ParameterError(name, value, 'must be finite')
    return value
