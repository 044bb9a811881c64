from glob import glob
import os

from setuptools import find_packages
from setuptools import setup

package_name = 'rmlgs_ros'

# The one list of executables: name -> 'module:function'.
# colcon installs each one as lib/rmlgs_ros/<name> (see setup.cfg), so
# `ros2 run rmlgs_ros <name>` finds it; `pip install -e .` puts it in bin/.
CONSOLE_SCRIPTS = {
    'world': 'rmlgs_ros.nodes.world_node:main',
    'lcs_c': 'rmlgs_ros.nodes.router_node:main',
    'lcs_1': 'rmlgs_ros.nodes.mover_node:main_lcs_1',
    'lcs_2': 'rmlgs_ros.nodes.mover_node:main_lcs_2',
    'flat': 'rmlgs_ros.nodes.flat_node:main',
    'trainer': 'rmlgs_ros.nodes.trainer_node:main',
    'supervisor': 'rmlgs_ros.supervisor.cli:main',
    'watch': 'rmlgs_ros.supervisor.watch:main',
    'demo': 'rmlgs_ros.demo:main',
    'figures': 'rmlgs_ros.report.figures:main',
    'sweep': 'rmlgs_ros.sweep:main',
}

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'),
            sorted(glob('config/*.yaml') + glob('config/*.xml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='RMLGS maintainers',
    maintainer_email='rmlgs@example.com',
    description='RMLGS on ROS 2: world, LCS and trainer nodes, supervisor, '
                'demo and report figures.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            '%s = %s' % item for item in CONSOLE_SCRIPTS.items()
        ],
    },
)
