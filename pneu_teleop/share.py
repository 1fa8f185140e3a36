"""Locate the package's installed data (the ``config/`` folder of scenario files)."""

import os
import pathlib


def config_dir():
    """
    Return the folder that holds the shipped scenario files.

    Looks, in order, beside the source tree (``<repo>/config``), in the install prefix the
    module lives under (``<prefix>/share/pneu_teleop/config``, as colcon and pip install
    it), then through the ament index (``AMENT_PREFIX_PATH``).

    :returns: the folder
    :raises FileNotFoundError: when none of them exists
    """
    here = pathlib.Path(__file__).resolve().parent
    candidates = [here.parent / 'config']
    if len(here.parents) > 3:
        candidates.append(here.parents[3] / 'share' / 'pneu_teleop' / 'config')
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(pathlib.Path(prefix) / 'share' / 'pneu_teleop' / 'config')
    for candidate in candidates:
        if (candidate / 'paper').is_dir():
            return candidate
    raise FileNotFoundError('cannot find the pneu_teleop config folder; looked in '
                            + ', '.join(str(c) for c in candidates))
