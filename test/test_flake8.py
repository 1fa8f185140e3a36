"""Style: ament_flake8 (the ROS 2 flake8 configuration) over the package's Python files."""

import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
CHECKED = ['pneu_teleop', 'test', 'benchmark', 'setup.py']

# In a process of its own: flake8 forks a pool of workers, and forking this test process,
# which has run rclpy (middleware threads), once lost the pool's workers and hung the suite.
RUN_FLAKE8 = """
import sys
from ament_flake8.main import main_with_errors
rc, errors = main_with_errors(argv=sys.argv[1:])
print('\\n'.join(errors))
raise SystemExit(rc)
"""


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    done = subprocess.run([sys.executable, '-c', RUN_FLAKE8] +
                          [str(ROOT / path) for path in CHECKED],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, 'Found code style errors / warnings:\n' + done.stdout[-20000:]
