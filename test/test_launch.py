"""
``launch/teleop.launch.yaml``: its structure everywhere, and a real ``ros2 launch`` where it can.

In CI (no ``launch`` / ``launch_ros`` wheels exist): every ``exec`` is an installed executable
of the package, every default file exists in the install, every argument is used and every
``$(var ...)`` is defined. Where the public ``ros2/launch``, ``ros2/launch_ros`` and
``ros2/ros2cli`` sources (branch jazzy) are installed in ``.launch_deps`` (README: "Starting
it with ros2 launch"), or a system ROS install provides ``ros2 launch``, the file is run for
real and the nodes must come up with the parameters of the file given.
"""

import ast
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys

import pytest
import yaml

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _waiting import wait_until  # noqa: E402, I100

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'launch' / 'teleop.launch.yaml'
DEPS = pathlib.Path(os.environ.get('PNEU_TELEOP_LAUNCH_DEPS', ROOT / '.launch_deps'))
NODES = ('master_reference', 'plant_simulator', 'controller', 'force_reflector')
# launch_ros imports composition_interfaces (a rosidl package: no wheel exists) for its
# composable-node actions, which this file does not use. Only in this test's environment,
# and only where the real package is missing, a module that refuses every use stands in.
COMPOSITION_STANDIN = """
class _Unavailable:
    def __init__(self, *args, **kwargs):
        raise RuntimeError('composition_interfaces is not installed: no composable nodes')


class LoadNode:
    Request = _Unavailable
    Response = _Unavailable


UnloadNode = ListNodes = LoadNode
"""


def _actions():
    return yaml.safe_load(LAUNCH_FILE.read_text())['launch']


def _executables():
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'EXECUTABLES':
            return set(ast.literal_eval(node.value))
    raise AssertionError('setup.py has no EXECUTABLES')


@pytest.fixture(scope='module')
def prefix(tmp_path_factory):
    source = tmp_path_factory.mktemp('src') / 'pneu_teleop'
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', '*.egg-info', '__pycache__', 'demo_results',
        '.launch_deps'))
    install = tmp_path_factory.mktemp('install')
    subprocess.run([sys.executable, 'setup.py', '-q', 'install', '--prefix', str(install),
                    '--single-version-externally-managed', '--record', 'files.txt'],
                   cwd=source, check=True, capture_output=True, timeout=300)
    return install


def test_every_exec_is_an_installed_executable(prefix):
    execs = [a['node']['exec'] for a in _actions() if 'node' in a]
    assert set(execs) == set(NODES) | {'graph', 'recorder', 'live_view'}
    assert set(execs) <= _executables()
    for name in execs:
        path = prefix / 'lib' / 'pneu_teleop' / name
        assert path.is_file() and os.access(path, os.X_OK), name
    assert all(a['node']['pkg'] == 'pneu_teleop' for a in _actions() if 'node' in a)


def test_the_file_and_its_defaults_are_installed(prefix):
    share = prefix / 'share' / 'pneu_teleop'
    assert (share / 'launch' / 'teleop.launch.yaml').read_text() == LAUNCH_FILE.read_text()
    defaults = [a['arg']['default'] for a in _actions() if 'arg' in a]
    files = [d for d in defaults if 'find-pkg-share' in d]
    assert files, 'params_file defaults to an installed file'
    for default in files:
        path = default.replace('$(find-pkg-share pneu_teleop)', str(share))
        assert pathlib.Path(path).is_file(), default


def test_every_argument_is_used_and_every_variable_defined():
    actions = _actions()
    args = {a['arg']['name'] for a in actions if 'arg' in a}
    lets = {a['let']['name'] for a in actions if 'let' in a}
    assert {'params_file', 'composed', 'record', 'view'} <= args
    body = yaml.safe_dump([a for a in actions if 'arg' not in a])
    used = set(re.findall(r'\$\(var (\w+)\)', body))
    assert args | lets == used, f'unused: {(args | lets) - used}, undefined: {used - args - lets}'
    for action in actions:
        if 'node' in action:
            assert {'from': '$(var params_file)'} in action['node']['param'], action


def _launch_environment(prefix, tmp_path):
    """Return (command, env) for ``ros2 launch``, or skip with the reason."""
    env = dict(os.environ)
    site = next(prefix.glob('lib/python3*/site-packages'))
    paths = [str(site)]
    ros2 = DEPS / 'bin' / 'ros2'
    if ros2.is_file():
        paths.append(str(DEPS))
        ament = [str(prefix), str(DEPS)]
    elif shutil.which('ros2'):
        ros2 = pathlib.Path(shutil.which('ros2'))
        ament = [str(prefix)]
    else:
        pytest.skip(f'ros2 launch is not available: neither {DEPS}/bin/ros2 (the jazzy sources '
                    f'of ros2/launch, ros2/launch_ros, ros2/ros2cli installed there, README) '
                    f'nor a system ros2')
    probe = subprocess.run([sys.executable, '-c', 'import composition_interfaces.srv'],
                           env=dict(env, PYTHONPATH=os.pathsep.join(paths)),
                           capture_output=True)
    if probe.returncode:
        standin = tmp_path / 'standin' / 'composition_interfaces'
        standin.mkdir(parents=True)
        (standin / '__init__.py').write_text('')
        (standin / 'srv.py').write_text(COMPOSITION_STANDIN)
        paths.append(str(standin.parent))
    env['PYTHONPATH'] = os.pathsep.join(paths + [env.get('PYTHONPATH', '')])
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(ament + [env.get('AMENT_PREFIX_PATH', '')])
    return [str(ros2), 'launch', 'pneu_teleop', 'teleop.launch.yaml'], env


def _parameters(context, node_name, names):
    """Get parameters of a running node through its parameter service."""
    import rclpy
    from rcl_interfaces.srv import GetParameters
    node = rclpy.create_node('launch_test_probe', context=context)
    try:
        client = node.create_client(GetParameters, f'/{node_name}/get_parameters')
        assert client.wait_for_service(timeout_sec=30), node_name
        future = client.call_async(GetParameters.Request(names=list(names)))
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.spin_until_future_complete(future, timeout_sec=30)
        values = future.result().values
        return {name: rclpy.parameter.parameter_value_to_python(v)
                for name, v in zip(names, values)}
    finally:
        node.destroy_node()


def _node_names(node):
    return {name for name, _ in node.get_node_names_and_namespaces()}


def _stop(process):
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)


@pytest.mark.slow
@pytest.mark.graph
@pytest.mark.ros
@pytest.mark.parametrize('composed', [False, True])
def test_ros2_launch_starts_the_graph_with_its_parameters(prefix, tmp_path, context, composed):
    command, env = _launch_environment(prefix, tmp_path)
    scenario = prefix / 'share' / 'pneu_teleop' / 'config' / 'paper' / 'adaptive_step.yaml'
    bag = tmp_path / 'bag'
    port = 20000 + os.getpid() % 20000
    command += [f'params_file:={scenario}', f'record:={bag}', 'view:=true',
                f'view_port:={port}', f'composed:={str(composed).lower()}']
    log = tmp_path / 'launch.log'
    with open(log, 'w') as stream:
        process = subprocess.Popen(command, env=env, stdout=stream, stderr=subprocess.STDOUT,
                                   start_new_session=True, cwd=tmp_path)
    import rclpy
    lister = rclpy.create_node('launch_test_lister', context=context)
    try:
        expected = set(NODES) | {'recorder', 'live_view'}
        wait_until(lambda: expected <= _node_names(lister) or process.poll() is not None,
                   60, 'the launched nodes')
        assert process.poll() is None, log.read_text()
        controller = _parameters(context, 'controller', ['mode', 'c1'])
        assert controller == {'mode': 'adaptive', 'c1': 25.0}
        assert _parameters(context, 'master_reference', ['trajectory'])['trajectory'] == 'step'
        # the plant waits for the controller, the master, the recorder and live_view
        assert _parameters(context, 'plant_simulator', ['wait_for_subscribers']) == {
            'wait_for_subscribers': 4}
        assert _parameters(context, 'recorder', ['output'])['output'] == str(bag)
        assert _parameters(context, 'live_view', ['port'])['port'] == port
        wait_until(lambda: 'first message after' in log.read_text(), 60,
                   "the recorder's first message")
    finally:
        _stop(process)
        lister.destroy_node()
    text = log.read_text()
    assert (bag / 'metadata.yaml').is_file(), text
    assert ('graph-1' in text) == composed
