"""The code follows the house format (ruff: ament conventions, 99 columns, single quotes).

``ruff check`` runs on the whole tree; ``ruff format --check`` on the layers written in
ruff's format from the start (the MCAP layer and the nodes, with their tests).
"""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

FORMATTED = [
    'msgs_util',
    'gyro_nodes/cli/demo.py',
    'gyro_nodes/nodes/_common.py',
    'gyro_nodes/nodes/_params.py',
    'gyro_nodes/nodes/demo.py',
    'gyro_nodes/nodes/error_estimator.py',
    'gyro_nodes/nodes/instrument.py',
    'gyro_nodes/nodes/roll_generator.py',
    'gyro_nodes/nodes/suite.py',
    'benchmarks/_procs.py',
    'benchmarks/bench_live.py',
    'benchmarks/bench_nodes.py',
    'tests/test_benchmarks.py',
    'tests/test_layers.py',
    'tests/test_lint.py',
    'tests/test_nodes.py',
    'tests/test_nodes_params.py',
    'tests/test_suite_inprocess.py',
    'tests/test_suite_processes.py',
    *sorted(str(p.relative_to(REPO)) for p in (REPO / 'tests').glob('test_msgs_util_*.py')),
]


def _ruff(*args):
    command = [sys.executable, '-m', 'ruff', *args]
    return command, subprocess.run(command, cwd=REPO, capture_output=True, text=True)


def test_ruff_check():
    command, result = _ruff('check', 'gyro_nodes', 'msgs_util', 'tests', 'benchmarks')
    assert result.returncode == 0, f'{" ".join(command[2:])}:\n{result.stdout}{result.stderr}'


def test_ruff_format():
    command, result = _ruff('format', '--check', '--diff', *FORMATTED)
    assert result.returncode == 0, f'{" ".join(command[2:])}:\n{result.stdout}{result.stderr}'
