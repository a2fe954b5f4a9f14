"""Exceptions of the bag layer."""

__all__ = ['BagCorruptError', 'recover_command']


def recover_command(path):
    """Return the command line that recovers a broken bag (``gyro-errors bag recover``)."""
    return f'gyro-errors bag recover {path} --out {str(path).rstrip("/")}_recovered'


class BagCorruptError(Exception):
    """A bag file is truncated or corrupted.

    The message says what is wrong, where, and how much :func:`msgs_util.recover_bag` (the
    ``gyro-errors bag recover BROKEN --out FIXED`` command) can get back.

    Parameters
    ----------
    message : str
        The full explanation.
    path : str, optional
        The broken file or bag directory.
    intact_chunks : int, optional
        Chunks whose records are whole and whose CRC holds.
    intact_messages : int, optional
        Messages in those chunks (and outside chunks).
    problems : sequence of str, optional
        One line per problem found.
    """

    def __init__(
        self, message, *, path=None, intact_chunks=None, intact_messages=None, problems=()
    ):
        super().__init__(message)
        self.path = path
        self.intact_chunks = intact_chunks
        self.intact_messages = intact_messages
        self.problems = tuple(problems)
