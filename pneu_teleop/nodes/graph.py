"""
The whole teleoperation graph composed in one process with one executor.

``python -m pneu_teleop.nodes.graph --ros-args --params-file FILE`` (or the ``graph``
executable) runs master_reference, plant_simulator, controller and force_reflector together:
one process, no inter-process copies, which is faster on a small machine. Each node reads its
own section of the file, exactly as under ``ros2 run``. The control topics go between the
nodes in-process (:mod:`pneu_teleop.nodes.intra_process`) unless ``intra_process`` is false.
"""

import functools

from pneu_teleop.nodes.controller import ControllerNode
from pneu_teleop.nodes.force_reflector import ForceReflectorNode
from pneu_teleop.nodes.intra_process import LocalBus
from pneu_teleop.nodes.lifecycle import run_nodes
from pneu_teleop.nodes.master_reference import MasterReferenceNode
from pneu_teleop.nodes.plant_simulator import PlantSimulatorNode

GRAPH = (PlantSimulatorNode, ControllerNode, MasterReferenceNode, ForceReflectorNode)


def main(args=None):
    """Run the four nodes in this process."""
    bus = LocalBus()
    return run_nodes([functools.partial(node, local_bus=bus) for node in GRAPH], args, bus)


if __name__ == '__main__':
    raise SystemExit(main())
