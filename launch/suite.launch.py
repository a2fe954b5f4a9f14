"""The gyro_nodes suite as separate processes: two ships, four instruments, the estimator.

    ros2 launch gyro_nodes suite.launch.py [namespace:=NS] [rate:=HZ] [bag_path:=DIR]
        [params_file:=FILE] [identify:=true] [live:=true] [live_port:=PORT]

The nodes are arranged as ``gyro-errors demo`` arranges them (gyro_nodes/nodes/demo.py):
a roll generator in ``rivkin/`` (Rivkin's rate-form roll) feeding the gyrotachometer, a
roll generator in ``roitenberg/`` (Roitenberg's angle-form roll) feeding the
gyrostabilizer, the gyro-pendulum and the gyrocompass, and the error estimator above
both, each node a process of its own, in real time. Every node reads the shipped
parameter file, ``share/gyro_nodes/config/demo.yaml`` (its sections are matched below any
namespace), and then the launch arguments:

``namespace``
    a namespace for the whole suite (default: none); the topics become
    ``/NS/rivkin/roll/imu``, ``/NS/estimator/...``.
``rate``
    the roll sample rate in Hz, of both roll generators (default 20.0, as demo.yaml).
``bag_path``
    a rosbag2 (MCAP) directory the estimator records into, with the two rolls (default:
    empty, no recording); it must not exist yet.
``params_file``
    another parameter file in place of demo.yaml.
``identify``
    ``true``: the onboard case too, as ``gyro-errors demo --identify``: a
    ``roll_identifier`` in ``roitenberg/`` (:data:`IDENTIFIER`) identifies that roll from its
    samples, and the estimator follows its ``roitenberg/roll/identified`` (the prediction
    beside the declared theory of the Roitenberg instruments; recorded into the bag).
    Default ``false``: no identifier, the estimator follows ``roll/identified``.
``live``
    ``true``: the suite in Foxglove too, as ``gyro-errors demo --live``: a ``live_view``
    (:data:`LIVE`, at the suite's namespace) serves every topic of the graph over the
    Foxglove WebSocket protocol on ``127.0.0.1`` (docs/live.md). Default ``false``.
``live_port``
    its TCP port (default 8765, the node's default).

The launch imports are inside :func:`generate_launch_description`, so that this file can
be read (its :data:`SUITE`) where launch_ros is not installed.
"""

import os

PACKAGE = 'gyro_nodes'
PARAMS_FILE = 'demo.yaml'

#: ``(executable, namespace below the suite's)`` in start order, as gyro-errors demo has them.
SUITE = (
    ('roll_generator', 'rivkin'),
    ('gyrotachometer', 'rivkin'),
    ('roll_generator', 'roitenberg'),
    ('gyrostabilizer', 'roitenberg'),
    ('gyropendulum', 'roitenberg'),
    ('gyrocompass', 'roitenberg'),
    ('error_estimator', ''),
)

#: ``(executable, namespace)`` of the roll identifier started by ``identify:=true`` (the
#: demo's ``--identify``), and the topic the estimator then follows.
IDENTIFIER = ('roll_identifier', 'roitenberg')
IDENTIFIED_TOPIC = 'roitenberg/roll/identified'

#: ``(executable, namespace below the suite's)`` of the live view started by ``live:=true``
#: (the demo's ``--live``), and its default port (``live_port``).
LIVE = ('live_view', '')
LIVE_PORT = 8765

#: Recorded with the estimator's own topics when ``bag_path`` is set (demo's RECORDED_ROLLS).
RECORDED_ROLLS = (
    'rivkin/roll/imu:sensor_msgs/msg/Imu',
    'roitenberg/roll/imu:sensor_msgs/msg/Imu',
)


def generate_launch_description():
    """The suite's :class:`launch.LaunchDescription`."""
    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, GroupAction
    from launch.conditions import IfCondition
    from launch.substitutions import LaunchConfiguration, PythonExpression
    from launch_ros.actions import Node, PushROSNamespace
    from launch_ros.parameter_descriptions import ParameterValue

    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config', PARAMS_FILE)
    args = [
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole suite (default: none)'),
        DeclareLaunchArgument('rate', default_value='20.0',
                              description='roll sample rate of both roll generators (Hz)'),
        DeclareLaunchArgument('bag_path', default_value='',
                              description='rosbag2 directory the estimator records into '
                              '(default: no recording)'),
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='the parameter file of every node'),
        DeclareLaunchArgument('identify', default_value='false',
                              description='also run the roll_identifier in roitenberg/ and '
                              'have the estimator follow its roll/identified'),
        DeclareLaunchArgument('live', default_value='false',
                              description='also run a live_view: the graph in Foxglove over '
                              'a WebSocket on 127.0.0.1'),
        DeclareLaunchArgument('live_port', default_value=str(LIVE_PORT),
                              description='TCP port of the live_view'),
    ]
    identify = LaunchConfiguration('identify')
    params_file = LaunchConfiguration('params_file')
    nodes = []
    for executable, namespace in SUITE:
        overrides = {}
        if executable == 'roll_generator':
            overrides['rate_hz'] = ParameterValue(LaunchConfiguration('rate'), value_type=float)
        if executable == 'error_estimator':
            overrides['bag_path'] = ParameterValue(LaunchConfiguration('bag_path'),
                                                   value_type=str)
            overrides['bag_extra_topics'] = list(RECORDED_ROLLS)
            overrides['identified_topic'] = PythonExpression(
                [f"'{IDENTIFIED_TOPIC}' if '", identify, "'.lower() == 'true' "
                 "else 'roll/identified'"])
        nodes.append(Node(package=PACKAGE, executable=executable, name=executable,
                          namespace=namespace, parameters=[params_file, overrides],
                          output='screen', emulate_tty=True))
    executable, namespace = IDENTIFIER
    nodes.append(Node(package=PACKAGE, executable=executable, name=executable,
                      namespace=namespace, parameters=[params_file],
                      output='screen', emulate_tty=True, condition=IfCondition(identify)))
    executable, namespace = LIVE
    port = ParameterValue(LaunchConfiguration('live_port'), value_type=int)
    nodes.append(Node(package=PACKAGE, executable=executable, name=executable,
                      namespace=namespace, parameters=[params_file, {'port': port}],
                      output='screen', emulate_tty=True,
                      condition=IfCondition(LaunchConfiguration('live'))))
    suite = GroupAction([PushROSNamespace(LaunchConfiguration('namespace')), *nodes])
    return LaunchDescription([*args, suite])
