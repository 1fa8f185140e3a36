"""
The package as colcon installs it.

The ament index and ``lib/pneu_teleop`` layout that ``ros2 run pneu_teleop <node>`` relies
on, tested without the ros2 command line.

``setup.py install --single-version-externally-managed`` is what colcon's ament_python build
runs; ``ros2 run`` finds the package prefix through the ament index (``AMENT_PREFIX_PATH``)
and executes ``<prefix>/lib/pneu_teleop/<executable>``.
"""

import os
import pathlib
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

from ament_index_python.packages import get_package_prefix, get_package_share_directory
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXECUTABLES = ('master_reference', 'plant_simulator', 'controller', 'force_reflector',
               'graph', 'recorder', 'replay', 'live_view', 'pneu-teleop')


@pytest.fixture(scope='module')
def prefix(tmp_path_factory):
    source = tmp_path_factory.mktemp('src') / 'pneu_teleop'
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', '*.egg-info', '__pycache__', 'demo_results'))
    install = tmp_path_factory.mktemp('install')
    subprocess.run([sys.executable, 'setup.py', '-q', 'install', '--prefix', str(install),
                    '--single-version-externally-managed', '--record', 'files.txt'],
                   cwd=source, check=True, capture_output=True, timeout=300)
    return install


def test_package_xml_is_format_3_with_exec_depends():
    root = ElementTree.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3' and root.findtext('name') == 'pneu_teleop'
    depends = {element.text for element in root.iter('exec_depend')}
    assert {'rclpy', 'sensor_msgs', 'geometry_msgs', 'trajectory_msgs', 'std_srvs',
            'diagnostic_msgs'} <= depends
    assert root.find('export').findtext('build_type') == 'ament_python'


def test_install_layout_for_ros2_run(prefix):
    for name in EXECUTABLES:
        executable = prefix / 'lib' / 'pneu_teleop' / name
        assert executable.is_file() and os.access(executable, os.X_OK), name
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'pneu_teleop').is_file()
    assert (prefix / 'share' / 'pneu_teleop' / 'package.xml').is_file()
    assert (prefix / 'share' / 'pneu_teleop' / 'config' / 'teleop.yaml').is_file()
    assert (prefix / 'share' / 'pneu_teleop' / 'foxglove_layout.json').is_file()
    assert (prefix / 'share' / 'pneu_teleop' / 'launch' / 'teleop.launch.yaml').is_file()
    assert len(list((prefix / 'share' / 'pneu_teleop' / 'config' / 'paper').glob('*.yaml'))) \
        == 9


def test_ament_index_finds_the_package(prefix, monkeypatch):
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    assert pathlib.Path(get_package_prefix('pneu_teleop')) == prefix
    share = pathlib.Path(get_package_share_directory('pneu_teleop'))
    assert (share / 'config' / 'paper' / 'robustness_ramp.yaml').is_file()


def test_installed_executable_runs_and_validates(prefix):
    site = next(prefix.glob('lib/python3*/site-packages'))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    result = subprocess.run(
        [str(prefix / 'lib' / 'pneu_teleop' / 'controller'), '--ros-args', '-p', 'c2:=2000.0'],
        env=env, capture_output=True, text=True, timeout=60, cwd=prefix)
    assert result.returncode == 1
    assert 'c2 T < 1' in result.stderr
    cli = subprocess.run([str(prefix / 'lib' / 'pneu_teleop' / 'pneu-teleop'), 'params'],
                         env=env, capture_output=True, text=True, timeout=60, cwd=prefix)
    assert cli.returncode == 0 and '`c1`' in cli.stdout
