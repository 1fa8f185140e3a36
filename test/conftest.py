"""Shared test set-up: import paths and DDS isolation for every test run."""

import os
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# One DDS domain per test run (derived from the process id), loopback only, so parallel or
# leftover processes never cross-talk. Child processes inherit these. Tests add up to 43 for
# domains of their own; Fast DDS ends the process (exit 1, no traceback) above 232, and above
# 101 its ports reach Linux's ephemeral range, so the base stays in 1..50.
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 50))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_PYTHON_CHECK_FIELDS', '1')

SHM = pathlib.Path('/dev/shm')


@pytest.fixture
def context():
    """Yield a private, initialised rclpy context; shut it down afterwards."""
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


_SHM_BEFORE = set()


def _shm_in_use():
    """Paths under /dev/shm that a live process maps or holds open."""
    used = set()
    for pid in os.listdir('/proc'):
        if not pid.isdigit():
            continue
        try:
            maps = pathlib.Path(f'/proc/{pid}/maps').read_text()
            used.update(line.split(None, 5)[-1] for line in maps.splitlines()
                        if '/dev/shm/' in line)
            fd_dir = pathlib.Path(f'/proc/{pid}/fd')
            used.update(os.readlink(fd) for fd in fd_dir.iterdir())
        except OSError:
            continue
    return used


def pytest_sessionstart(session):
    """Note what /dev/shm holds before the tests."""
    if SHM.is_dir():
        _SHM_BEFORE.update(p.name for p in SHM.iterdir())


def pytest_sessionfinish(session, exitstatus):
    """Remove the Fast DDS shared-memory files this test run created and nothing uses."""
    if not SHM.is_dir():
        return
    in_use = _shm_in_use()
    for path in SHM.iterdir():
        fast_dds = path.name.startswith(('fastrtps_', 'sem.fastrtps_', 'fast_datasharing'))
        if fast_dds and path.name not in _SHM_BEFORE and str(path) not in in_use:
            try:
                path.unlink()
            except OSError:
                pass  # already gone, or taken by a process that started meanwhile
