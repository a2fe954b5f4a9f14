"""The package's ROS 2 layout, as installed, and the lint of its sources.

The tests of the installed layout look at the environment running pytest: they need the
project installed into ``sys.prefix`` by a normal ``pip install .`` (as ``.ci/run`` does),
and fail with a message saying so otherwise.
"""

import importlib.metadata
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import gyro_nodes

REPO = Path(__file__).resolve().parents[1]
PACKAGE = 'gyro_nodes'

# executable in lib/gyro_nodes -> (module, function) that it runs
EXECUTABLES = {
    'roll_generator': ('gyro_nodes.nodes.roll_generator', 'main'),
    'gyrotachometer': ('gyro_nodes.nodes.instrument', 'main_gyrotachometer'),
    'gyrostabilizer': ('gyro_nodes.nodes.instrument', 'main_gyrostabilizer'),
    'gyropendulum': ('gyro_nodes.nodes.instrument', 'main_gyropendulum'),
    'gyrocompass': ('gyro_nodes.nodes.instrument', 'main_gyrocompass'),
    'error_estimator': ('gyro_nodes.nodes.error_estimator', 'main'),
    'bag_player': ('gyro_nodes.nodes.bag_player', 'main'),
    'roll_identifier': ('gyro_nodes.nodes.roll_identifier', 'main'),
    'motion_sensor': ('gyro_nodes.nodes.motion_sensor', 'main'),
    'live_view': ('gyro_nodes.nodes.live_view', 'main'),
}

EXEC_DEPENDS = {
    'rclpy',
    'sensor_msgs',
    'diagnostic_msgs',
    'rosgraph_msgs',
    'std_msgs',
    'builtin_interfaces',
    'rcl_interfaces',
    'python3-numpy',
    'python3-scipy',
}

_NOT_INSTALLED = (
    'these tests check the ament layout that a normal (non-editable) install of the '
    'project puts into sys.prefix ({prefix}), and {problem}; run `pip install .` (or '
    "`pip install '.[test]'`) with this environment's pip first, as .ci/run does"
)


@pytest.fixture(scope='module')
def installed_prefix():
    """Return ``sys.prefix`` after checking that the project is installed there, non-editable.

    The distribution is looked up in this environment's site-packages only: a build leaves
    ``gyro_nodes.egg-info`` in the checkout, which must not count as an install.
    """
    site_packages = sysconfig.get_path('purelib')
    dists = list(importlib.metadata.distributions(name=PACKAGE, path=[site_packages]))
    if not dists:
        problem = f'no {PACKAGE} distribution is installed in {site_packages}'
        pytest.fail(_NOT_INSTALLED.format(prefix=sys.prefix, problem=problem), pytrace=False)
    direct_url = json.loads(dists[0].read_text('direct_url.json') or '{}')
    if direct_url.get('dir_info', {}).get('editable', False):
        problem = (
            f'{PACKAGE} is installed there in editable mode (pip install -e), which '
            'installs none of the data files (ament marker, package.xml, config, launchers)'
        )
        pytest.fail(_NOT_INSTALLED.format(prefix=sys.prefix, problem=problem), pytrace=False)
    return Path(sys.prefix)


@pytest.fixture
def ament_env(monkeypatch, installed_prefix):
    """Point ament_index_python at the installed prefix alone."""
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(installed_prefix))
    return installed_prefix


def _ros2run_executable_path(package_name, executable_name):
    """Find an executable as ``ros2 run`` does (ros2run.api of ROS 2 Jazzy).

    ``ros2 run`` takes the package's prefix from the ament index, walks
    ``<prefix>/lib/<package>`` (skipping folders that start with a dot), keeps the files
    that the user may execute, and wants exactly one whose name is the executable's.
    """
    from ament_index_python.packages import get_package_prefix

    base_path = os.path.join(get_package_prefix(package_name), 'lib', package_name)
    matches = []
    for dirpath, dirnames, filenames in os.walk(base_path):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith('.'))
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK) and filename == executable_name:
                matches.append(path)
    assert len(matches) <= 1, f'several executables named {executable_name}: {matches}'
    return matches[0] if matches else None


def _expected_launcher_tail(module, function):
    return [f'from {module} import {function}', '', f'sys.exit({function}())']


# --- installed layout ------------------------------------------------------------------


def test_ament_index_finds_the_package(ament_env):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    assert Path(get_package_prefix(PACKAGE)) == ament_env
    share = Path(get_package_share_directory(PACKAGE))
    assert share == ament_env / 'share' / PACKAGE
    marker = ament_env / 'share/ament_index/resource_index/packages' / PACKAGE
    assert marker.is_file()


def test_installed_package_xml(ament_env):
    from ament_index_python.packages import get_package_share_directory

    path = Path(get_package_share_directory(PACKAGE)) / 'package.xml'
    assert path.read_bytes() == (REPO / 'package.xml').read_bytes(), (
        f'{path} differs from the checkout: reinstall the project'
    )
    root = ET.parse(path).getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    assert root.findtext('version') == gyro_nodes.__version__
    assert root.findtext('export/build_type') == 'ament_python'
    assert {e.text for e in root.iter('exec_depend')} >= EXEC_DEPENDS


def test_installed_config_directory(ament_env):
    from ament_index_python.packages import get_package_share_directory

    config = Path(get_package_share_directory(PACKAGE)) / 'config'
    assert config.is_dir()
    for source in sorted([*(REPO / 'config').glob('*.yaml'), *(REPO / 'config').glob('*.json')]):
        installed = config / source.name
        assert installed.is_file(), f'{source.name} is not installed in {config}'
        assert installed.read_bytes() == source.read_bytes(), f'{installed} is stale'


def test_installed_executables(ament_env):
    lib = ament_env / 'lib' / PACKAGE
    found = {p.name for p in lib.iterdir() if p.is_file() and os.access(p, os.X_OK)}
    assert found == set(EXECUTABLES)
    for name, (module, function) in EXECUTABLES.items():
        text = (lib / name).read_text()
        assert text == (REPO / 'launchers' / name).read_text(), f'{lib / name} is stale'
        lines = text.splitlines()
        assert lines[0] == '#!/bin/sh'
        assert lines[-3:] == _expected_launcher_tail(module, function)


@pytest.mark.parametrize('name', sorted(EXECUTABLES))
def test_ros2_run_finds_executable(ament_env, name):
    assert _ros2run_executable_path(PACKAGE, name) == str(ament_env / 'lib' / PACKAGE / name)


# --- the launch file ------------------------------------------------------------------

LAUNCH_FILE = 'suite.launch.py'
_NO_LAUNCH_ROS = (
    'launch_ros is not importable here: the ROS 2 launch packages (launch, launch_ros) are '
    'not on the package registries this project installs from, only in a ROS 2 '
    'installation; what can be checked without them is checked by the tests above'
)


def _load_launch_module(path):
    """The launch file as a module; its launch imports are inside the function."""
    spec = importlib.util.spec_from_file_location('suite_launch', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_installed_launch_file(ament_env):
    from ament_index_python.packages import get_package_share_directory

    path = Path(get_package_share_directory(PACKAGE)) / 'launch' / LAUNCH_FILE
    assert path.is_file(), f'{path} missing: reinstall the project'
    assert path.read_bytes() == (REPO / 'launch' / LAUNCH_FILE).read_bytes(), (
        f'{path} differs from the checkout: reinstall the project'
    )
    compile(path.read_text(), str(path), 'exec')


def test_what_the_launch_file_names_is_installed(ament_env):
    """Every executable it starts is where launch_ros looks (the ament index, then
    lib/<package>), and its parameter file is installed."""
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory(PACKAGE))
    module = _load_launch_module(share / 'launch' / LAUNCH_FILE)
    assert module.PACKAGE == PACKAGE
    for executable, _ in (*module.SUITE, module.IDENTIFIER, module.LIVE):
        assert executable in EXECUTABLES
        path = _ros2run_executable_path(PACKAGE, executable)
        assert path is not None and Path(path).parent == ament_env / 'lib' / PACKAGE
    assert (share / 'config' / module.PARAMS_FILE).is_file()


def test_the_launch_file_arranges_the_nodes_as_the_demo():
    from gyro_nodes.nodes import demo

    module = _load_launch_module(REPO / 'launch' / LAUNCH_FILE)
    assert list(module.SUITE) == [(s.kind, s.namespace or '') for s in demo.demo_specs()]
    assert list(module.RECORDED_ROLLS) == list(demo.RECORDED_ROLLS)
    # identify:=true adds what demo --identify adds: the identifier, the topic followed
    onboard = demo.demo_specs(identify=True)
    assert [(s.kind, s.namespace or '') for s in onboard[: len(module.SUITE)]] == list(
        module.SUITE
    )
    (extra,) = onboard[len(module.SUITE) :]
    assert module.IDENTIFIER == (extra.kind, extra.namespace)
    est = next(s for s in onboard if s.kind == 'error_estimator')
    assert est.params['identified_topic'] == module.IDENTIFIED_TOPIC


def _launch_calls(name):
    """The calls of ``name`` in the launch file's source: ``(first argument, keywords)``,
    constants where the source has them (launch_ros cannot be imported here to build the
    description: :data:`_NO_LAUNCH_ROS`)."""
    import ast

    tree = ast.parse((REPO / 'launch' / LAUNCH_FILE).read_text())
    calls = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == name:
            first = node.args[0] if node.args else None
            calls.append(
                (
                    first.value if isinstance(first, ast.Constant) else first,
                    {k.arg: k.value for k in node.keywords},
                )
            )
    return calls


def test_the_launch_arguments_are_the_documented_ones():
    """Every argument the launch file declares is documented in its docstring, and the
    other way round."""
    import re

    module = _load_launch_module(REPO / 'launch' / LAUNCH_FILE)
    declared = {name for name, _ in _launch_calls('DeclareLaunchArgument')}
    documented = set(re.findall(r'^``(\w+)``$', module.__doc__, flags=re.M))
    assert declared == documented
    assert {'live', 'live_port'} <= declared


def test_live_true_adds_the_live_view_as_the_demo_does():
    """live:=true adds one node: the live_view executable, named live_view, at the suite's
    namespace (the demo's --live: a LiveViewNode of the default name and no namespace),
    on live_port (default: the node's default port), under the condition of ``live``."""
    import ast

    from gyro_nodes.nodes import live_view

    module = _load_launch_module(REPO / 'launch' / LAUNCH_FILE)
    assert module.LIVE == ('live_view', '')
    assert EXECUTABLES[module.LIVE[0]][0] == live_view.__name__
    assert module.LIVE_PORT == next(s.default for s in live_view.SPECS if s.name == 'port')
    defaults = {name: kw['default_value'] for name, kw in _launch_calls('DeclareLaunchArgument')}
    assert ast.literal_eval(defaults['live']) == 'false'
    assert ast.unparse(defaults['live_port']) == 'str(LIVE_PORT)'
    conditions = [
        ast.unparse(kw['condition']) for _, kw in _launch_calls('Node') if 'condition' in kw
    ]
    assert conditions == ['IfCondition(identify)', "IfCondition(LaunchConfiguration('live'))"]
    # the demo's live view: the node's own name, in no namespace
    import inspect

    from gyro_nodes.nodes import demo

    source = inspect.getsource(demo._add_live_view)
    assert 'LiveViewNode(\n        context=context,' in source and 'namespace' not in source


@pytest.mark.parametrize('namespace', ['', 'ship1', 'fleet/ship2'])
def test_the_parameter_file_reaches_every_node_under_a_namespace(namespace):
    """demo.yaml's sections match the launched nodes with and without a suite namespace
    (rcl's wildcard rules, as the replay's ParamFile applies them)."""
    from gyro_nodes.offline.params import ParamFile

    module = _load_launch_module(REPO / 'launch' / LAUNCH_FILE)
    params = ParamFile(str(REPO / 'config' / module.PARAMS_FILE))
    prefix = f'/{namespace}' if namespace else ''
    for executable, ns in module.SUITE:
        node = f'{prefix}/{ns}/{executable}' if ns else f'{prefix}/{executable}'
        got = params.params_for(node)
        if executable == 'roll_generator':
            assert got['form'] == {'rivkin': 'rate', 'roitenberg': 'angle'}[ns], node
            assert got['rate_hz'] == 20.0
        if executable == 'gyropendulum':
            assert got['a_H'] == 0.006, node
        if executable == 'error_estimator':
            assert len(got['inputs']) == 4, node


def _launch_driver(argv, arguments, period_s):
    """A Python script that runs the launch file ``sys.argv[1]`` with the launch arguments
    ``{arguments}`` (a dict body over the names ``argv`` read from ``sys.argv[1:]``) and shuts
    it down after ``period_s``: what ``ros2 launch`` would do, with launch alone."""
    return (
        'import sys\n'
        'from launch import LaunchDescription, LaunchService\n'
        'from launch.actions import IncludeLaunchDescription, Shutdown, TimerAction\n'
        'from launch.launch_description_sources import PythonLaunchDescriptionSource\n'
        f'{argv} = sys.argv[1:]\n'
        f'args = {{{arguments}}}.items()\n'
        'ld = LaunchDescription([\n'
        '    IncludeLaunchDescription(PythonLaunchDescriptionSource(path),\n'
        '                             launch_arguments=args),\n'
        f'    TimerAction(period={period_s!r}, actions=[Shutdown(reason="test done")])])\n'
        'service = LaunchService()\n'
        'service.include_launch_description(ld)\n'
        'sys.exit(service.run())\n'
    )


@pytest.mark.slow
def test_ros2_launch_runs_the_suite(ament_env, tmp_path):
    """Where launch_ros is importable: the suite runs under a namespace, at the given rate,
    and records into the given bag."""
    try:
        import launch  # noqa: F401
        import launch_ros  # noqa: F401
    except ImportError:
        pytest.skip(_NO_LAUNCH_ROS)
    from ament_index_python.packages import get_package_share_directory
    from rclpy.serialization import deserialize_message

    from msgs_util import BagReader, message_class

    path = Path(get_package_share_directory(PACKAGE)) / 'launch' / LAUNCH_FILE
    namespace = f'launch_test_{os.getpid()}'
    bag = tmp_path / 'bag'
    driver = _launch_driver(
        'path, ns, bag', '"namespace": ns, "rate": "25.0", "bag_path": bag', 25.0
    )
    env = dict(os.environ, AMENT_PREFIX_PATH=str(ament_env))
    result = subprocess.run(
        [sys.executable, '-c', driver, str(path), namespace, str(bag)],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    with BagReader(bag) as reader:
        types = {t.name: t.type for t in reader.topics()}
        assert {f'/{namespace}/rivkin/roll/imu', f'/{namespace}/roitenberg/roll/imu',
                f'/{namespace}/roitenberg/roll/params'} <= set(types)
        params = [m.data for m in reader.read_raw([f'/{namespace}/roitenberg/roll/params'])]
        last = {}
        for m in reader.read_raw(['/diagnostics']):
            last = m.data
    roll = json.loads(deserialize_message(params[-1], message_class(types[
        f'/{namespace}/roitenberg/roll/params'])).data)
    assert roll['rate_hz'] == 25.0 and roll['form'] == 'angle'
    diag = deserialize_message(last, message_class(types['/diagnostics']))
    status = {s.name: {kv.key: kv.value for kv in s.values} for s in diag.status}
    # a_H = 0.006 came from demo.yaml under the namespace: the paper's theory std
    assert float(status['roitenberg/gyropendulum/alpha']['theory_std']) == pytest.approx(
        2.0892e-5, rel=1e-4)


@pytest.mark.slow
def test_ros2_launch_live_serves_the_suite(ament_env):
    """Where launch_ros is importable: live:=true live_port:=P starts a live_view that
    Foxglove's client reaches on 127.0.0.1:P and that advertises the suite's topics."""
    try:
        import launch  # noqa: F401
        import launch_ros  # noqa: F401
    except ImportError:
        pytest.skip(_NO_LAUNCH_ROS)
    import socket
    import time

    from ament_index_python.packages import get_package_share_directory

    from test_live_view import Client

    path = Path(get_package_share_directory(PACKAGE)) / 'launch' / LAUNCH_FILE
    namespace = f'launch_live_{os.getpid()}'
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    driver = _launch_driver(
        'path, ns, port', '"namespace": ns, "live": "true", "live_port": port', 30.0
    )
    env = dict(os.environ, AMENT_PREFIX_PATH=str(ament_env))
    proc = subprocess.Popen(
        [sys.executable, '-c', driver, str(path), namespace, str(port)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    client = None
    try:
        end = time.monotonic() + 25.0
        while True:  # the server is up once the node has started
            client = Client(port)
            if client.wait(lambda e: e['ev'] in ('open', 'close', 'eof'))['ev'] == 'open':
                break
            client.close()
            assert time.monotonic() < end and proc.poll() is None, 'no live_view on the port'
            time.sleep(0.5)
        stats = f'/{namespace}/estimator/rivkin/gyrotachometer/error'
        while stats not in client.advertised():
            client.wait(lambda e: e['ev'] == 'advertise', end - time.monotonic())
        assert f'/{namespace}/rivkin/roll/imu' in client.advertised()
    finally:
        if client is not None:
            client.close()
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out[-3000:]


# --- launchers in the checkout ---------------------------------------------------------


def test_launchers_in_checkout():
    launchers = REPO / 'launchers'
    assert {p.name for p in launchers.iterdir()} == set(EXECUTABLES)
    for name, (module, function) in EXECUTABLES.items():
        path = launchers / name
        assert os.access(path, os.X_OK), f'{path} is not executable'
        text = path.read_text()
        compile(text, str(path), 'exec')
        assert text.splitlines()[-3:] == _expected_launcher_tail(module, function)


def _write_fake_python(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('#!/bin/sh\necho "$0" "$@"\n')
    path.chmod(0o755)


def _run_launcher(launcher, env_path):
    env = dict(os.environ, PATH=env_path)
    result = subprocess.run(
        [str(launcher), '--ros-args', '-p', 'x:=1'], env=env, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


def test_launcher_runs_the_python_of_its_prefix(tmp_path):
    """A launcher in <prefix>/lib/gyro_nodes runs <prefix>/bin/python3, whatever PATH says."""
    prefix = tmp_path / 'prefix'
    launcher = prefix / 'lib' / PACKAGE / 'roll_generator'
    launcher.parent.mkdir(parents=True)
    shutil.copy2(REPO / 'launchers' / 'roll_generator', launcher)
    _write_fake_python(prefix / 'bin' / 'python3')
    _write_fake_python(tmp_path / 'elsewhere' / 'python3')

    path = f'{tmp_path / "elsewhere"}{os.pathsep}{os.environ.get("PATH", "")}'
    expected = f'{prefix / "bin" / "python3"} {launcher} --ros-args -p x:=1'
    assert _run_launcher(launcher, path) == expected


def test_launcher_falls_back_on_python3_from_path(tmp_path):
    """With no interpreter in its prefix, a launcher runs python3 from PATH."""
    launcher = tmp_path / 'prefix' / 'lib' / PACKAGE / 'roll_generator'
    launcher.parent.mkdir(parents=True)
    shutil.copy2(REPO / 'launchers' / 'roll_generator', launcher)
    _write_fake_python(tmp_path / 'elsewhere' / 'python3')

    path = f'{tmp_path / "elsewhere"}{os.pathsep}{os.environ.get("PATH", "")}'
    expected = f'{tmp_path / "elsewhere" / "python3"} {launcher} --ros-args -p x:=1'
    assert _run_launcher(launcher, path) == expected


# --- sources ---------------------------------------------------------------------------


def test_importing_the_package_does_not_import_rclpy():
    code = 'import sys, gyro_nodes; print(sorted(m for m in sys.modules if "rclpy" in m))'
    result = subprocess.run(
        [sys.executable, '-c', code], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == '[]'
