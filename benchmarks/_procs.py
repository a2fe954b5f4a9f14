"""What the benchmarks share about their child processes: the environment that runs this
checkout's code, and a process's CPU time from ``/proc``."""

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def child_env():
    """``os.environ`` with this checkout first on ``PYTHONPATH`` (a child runs its code)."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(REPO)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
    )
    return env


def cpu_s(pid):
    """utime + stime of a process, s."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
