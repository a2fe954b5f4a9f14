"""Argument handling shared by the ``gyro-errors`` subcommands (no rclpy, no science).

:mod:`gyro_nodes.cli` (the subcommand table) imports the subcommands' modules
(:mod:`gyro_nodes.replay`, :mod:`gyro_nodes.bag_cli`) when they run; those modules take
what they share with it from here, so that no module imports the one that imports it.
"""

import functools
import sys

from .core.errors import ParameterError

__all__ = ['key_values', 'exits_on_bag_errors']

PROG = 'gyro-errors'


def key_values(items, option, strings=()):
    """``['k=v', ...]`` -> dict; values are floats except the keys in ``strings``.

    Parameters
    ----------
    items : list of str
        The values of a repeated ``--option KEY=VALUE``.
    option : str
        The option's name, for the error message.
    strings : sequence of str
        Keys whose values stay strings.

    Returns
    -------
    dict

    Raises
    ------
    ParameterError
        An item without ``=`` or without a key, a key given twice, a value that is not a
        number.
    """
    out = {}
    for item in items:
        key, sep, value = item.partition('=')
        key, value = key.strip(), value.strip()
        if not sep or not key:
            raise ParameterError(option, item, 'expected KEY=VALUE')
        if key in out:
            raise ParameterError(key, value, f'given twice in {option}')
        if key in strings:
            out[key] = value
            continue
        try:
            out[key] = float(value)
        except ValueError:
            raise ParameterError(key, value, 'must be a number') from None
    return out


def exits_on_bag_errors(run):
    """Decorate a subcommand's ``run(args)`` that reads or writes bags.

    A damaged bag (:class:`msgs_util.BagCorruptError`) exits with 3, a path that is missing,
    not a directory, already there or not writable with 2, each with one line on stderr
    and no traceback.
    """

    @functools.wraps(run)
    def wrapper(args):
        from msgs_util import BagCorruptError

        try:
            return run(args)
        except BagCorruptError as exc:
            print(f'{PROG}: {exc}', file=sys.stderr)
            return 3
        except (FileNotFoundError, NotADirectoryError, FileExistsError, PermissionError) as exc:
            print(f'{PROG}: {exc}', file=sys.stderr)
            return 2

    return wrapper
