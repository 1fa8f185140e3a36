"""Style: ament_pep257 (docstring conventions) over the package's Python files."""

import pathlib

from ament_pep257.main import main
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
CHECKED = ['pneu_teleop', 'test', 'benchmark', 'setup.py']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=[str(ROOT / path) for path in CHECKED])
    assert rc == 0, 'Found code style errors / warnings'
