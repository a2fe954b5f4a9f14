"""Helpers of the node tests that need no fixture; importing this module imports no rclpy."""

import time

__all__ = ['spin_until']


def spin_until(executor, predicate, timeout_s, *, step_s=0.05):
    """Spin ``executor`` until ``predicate()`` is true or ``timeout_s`` has passed.

    The executor does the waiting: each ``spin_once`` returns as soon as there was work,
    or after at most ``step_s``, and the predicate is checked after each. There is no
    sleep, so a test takes as long as its messages take to arrive, and no longer.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        The executor that the nodes under test have been added to.
    predicate : callable
        Called with no argument; the spinning stops once it returns something true.
    timeout_s : float
        Wall-clock time to give up after, in seconds.
    step_s : float, optional
        Longest single wait, in seconds.

    Returns
    -------
    bool
        Whether the predicate held before the deadline: use as
        ``assert spin_until(executor, lambda: received, 5.0), 'no message'``.

    Raises
    ------
    ValueError
        If ``timeout_s`` is negative or ``step_s`` is not positive.
    """
    if timeout_s < 0:
        raise ValueError(f'timeout_s should be >= 0, got {timeout_s}')
    if step_s <= 0:
        raise ValueError(f'step_s should be > 0, got {step_s}')
    deadline = time.monotonic() + timeout_s
    while not predicate():
        remaining_s = deadline - time.monotonic()
        if remaining_s <= 0:
            return False
        executor.spin_once(timeout_sec=min(step_s, remaining_s))
    return True
