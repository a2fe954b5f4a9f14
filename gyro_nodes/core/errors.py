"""Exceptions of the science core: every refusal names the parameter and says why."""

__all__ = ['ParameterError', 'InfiniteVarianceError', 'UnstableInstrumentError']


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
