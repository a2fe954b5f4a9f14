"""The suite as separate processes on loopback, each executable run as ``python -m``.

Every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and this session's
``ROS_DOMAIN_ID`` (set by conftest), its own namespace under the test's unique prefix, and
is stopped with SIGINT, after which it must exit with 0.
"""

import math

import pytest

from ros_helpers import run_python, start_process, stop_processes

TIMEOUT = 60.0


@pytest.mark.slow
def test_suite_as_separate_processes(
    ros_context, ros_executor, spin_until, unique_topic, tmp_path
):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    ns = f'/{unique_topic}'
    ros = ['--ros-args', '-r', f'__ns:={ns}']
    procs = [
        start_process(
            tmp_path,
            'roll_generator',
            'gyro_nodes.nodes.roll_generator',
            *ros,
            '-p',
            'rate_hz:=50.0',
            '-p',
            'seed:=4',
        )
    ]
    for model in ('gyrotachometer', 'gyrostabilizer', 'gyropendulum', 'gyrocompass'):
        procs.append(start_process(tmp_path, model, 'gyro_nodes.nodes.instrument', model, *ros))
    procs.append(
        start_process(
            tmp_path,
            'error_estimator',
            'gyro_nodes.nodes.error_estimator',
            *ros,
            '-p',
            'publish_hz:=4.0',
        )
    )
    try:
        listener = Node('listener', context=ros_context)
        ros_executor.add_node(listener)
        latest = {}

        def on_diag(msg):
            for st in msg.status:  # the estimator's channel statuses (not the inputs')
                if st.hardware_id.startswith(ns + '/') and not st.name.endswith('/input'):
                    latest[st.name] = {kv.key: kv.value for kv in st.values}

        listener.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)

        def ready():
            if any(p.poll() is not None for p in procs):
                return True
            return len(latest) == 8 and all(
                int(d['samples']) >= 100 and not math.isnan(float(d['theory_std']))
                for d in latest.values()
            )

        ok = spin_until(ros_executor, ready, TIMEOUT)
        dead = [p.args[2:4] for p in procs if p.poll() is not None]
        assert not dead, f'exited early: {dead}'
        assert ok, f'diagnostics so far: {latest}'
        for name, d in latest.items():
            assert int(d['rejected']) == 0, name
            assert float(d['std']) > 0 and float(d['theory_std']) > 0, name
    finally:
        codes = stop_processes(procs)
    logs = {p.args[2]: p.log_path.read_text() for p in procs}
    assert all(c == 0 for c in codes.values()), f'exit codes {codes}; logs {logs}'


@pytest.mark.parametrize(
    'module,args,match',
    [
        (
            'gyro_nodes.nodes.instrument',
            ['gyrostabilizer', '--ros-args', '-p', 'A:=-1.0'],
            'Parameter A out of range',
        ),
        ('gyro_nodes.nodes.roll_generator', ['--ros-args', '-p', 'nu:=0.05'], 'nu = 0.05'),
        ('gyro_nodes.nodes.error_estimator', ['--ros-args', '-p', 'limits:=[oops]'], 'limits'),
    ],
)
def test_bad_parameter_stops_the_executable(module, args, match, unique_topic):
    result = run_python('-m', module, *args, '-r', f'__ns:=/{unique_topic}', timeout=TIMEOUT)
    assert result.returncode == 1, result.stderr
    assert match in result.stderr
    assert 'refused parameters' in result.stderr


def test_instrument_module_needs_a_model():
    result = run_python('-m', 'gyro_nodes.nodes.instrument', timeout=TIMEOUT)
    assert result.returncode == 2 and 'usage' in result.stderr


def test_executables_exit_cleanly_on_sigint(
    ros_context, ros_executor, spin_until, tmp_path, unique_topic
):
    from rclpy.node import Node
    from std_msgs.msg import String

    from gyro_nodes.nodes._common import QOS_LATCHED

    p = start_process(
        tmp_path,
        'gen',
        'gyro_nodes.nodes.roll_generator',
        '--ros-args',
        '-r',
        f'__ns:=/{unique_topic}',
    )
    try:
        listener = Node('listener', context=ros_context)
        ros_executor.add_node(listener)
        got = []
        listener.create_subscription(
            String, f'/{unique_topic}/roll/params', got.append, QOS_LATCHED
        )
        assert spin_until(ros_executor, lambda: got or p.poll() is not None, TIMEOUT)
        assert got, p.log_path.read_text()
    finally:
        codes = stop_processes([p])
    assert codes == {'gyro_nodes.nodes.roll_generator': 0}, p.log_path.read_text()
