"""msgs_util and its tests follow the house format (ruff: 99 columns, single quotes)."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _ruff(*args):
    files = [
        'msgs_util',
        *sorted(str(p.relative_to(REPO)) for p in (REPO / 'tests').glob('test_msgs_util_*.py')),
    ]
    command = [sys.executable, '-m', 'ruff', *args, *files]
    return command, subprocess.run(command, cwd=REPO, capture_output=True, text=True)


def test_ruff_check():
    command, result = _ruff('check')
    assert result.returncode == 0, f'{" ".join(command[2:])}:\n{result.stdout}{result.stderr}'


def test_ruff_format():
    command, result = _ruff('format', '--check', '--diff')
    assert result.returncode == 0, f'{" ".join(command[2:])}:\n{result.stdout}{result.stderr}'
