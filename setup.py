"""Build the pneu_teleop ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'pneu_teleop'

# One console script per executable; `ros2 run pneu_teleop <name>` finds them in
# lib/pneu_teleop (setup.cfg).
EXECUTABLES = {
    'pneu-teleop': 'pneu_teleop.cli:main',
    'master_reference': 'pneu_teleop.nodes.master_reference:main',
    'plant_simulator': 'pneu_teleop.nodes.plant_simulator:main',
    'controller': 'pneu_teleop.nodes.controller:main',
    'force_reflector': 'pneu_teleop.nodes.force_reflector:main',
    'graph': 'pneu_teleop.nodes.graph:main',
    'recorder': 'pneu_teleop.nodes.recorder:main',
    'replay': 'pneu_teleop.nodes.replay:main',
    'live_view': 'pneu_teleop.nodes.live_view:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/config/paper', glob('config/paper/*.yaml')),
        ('share/' + PACKAGE, ['config/foxglove_layout.json']),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pneu_teleop maintainers',
    maintainer_email='pneu-teleop@example.com',
    description='Adaptive-predictive teleoperation of a pneumatic needle-insertion stage',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
