"""The nodes, their tests and their benchmark follow the house format (ruff: 99 columns,
single quotes), checked and formatted."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


#: The files of the node layer (gyro_nodes/nodes/bag_player.py and its tests have their own
#: owner and lint).
FILES = [
    'gyro_nodes/nodes/__init__.py',
    'gyro_nodes/nodes/_cdr.py',
    'gyro_nodes/nodes/_common.py',
    'gyro_nodes/nodes/_params.py',
    'gyro_nodes/nodes/demo.py',
    'gyro_nodes/nodes/error_estimator.py',
    'gyro_nodes/nodes/instrument.py',
    'gyro_nodes/nodes/roll_generator.py',
    'gyro_nodes/nodes/suite.py',
    'benchmarks/bench_nodes.py',
    'tests/test_nodes.py',
    'tests/test_nodes_lint.py',
    'tests/test_nodes_params.py',
    'tests/test_suite_inprocess.py',
    'tests/test_suite_processes.py',
]


def _files():
    return FILES


def _ruff(*args):
    command = [sys.executable, '-m', 'ruff', *args, *_files()]
    return command, subprocess.run(command, cwd=REPO, capture_output=True, text=True)


def test_ruff_check():
    command, result = _ruff('check')
    assert result.returncode == 0, f'{" ".join(command[2:])}:\n{result.stdout}{result.stderr}'


def test_ruff_format():
    command, result = _ruff('format', '--check', '--diff')
    assert result.returncode == 0, f'{" ".join(command[2:])}:\n{result.stdout}{result.stderr}'
