"""ament_python set-up for the ukf_orientation ROS 2 package.

Standard ament_python layout (as in ros2/demos and ros2/examples): the
package marker and package.xml are installed into share/, and setup.cfg puts
the console scripts into lib/ukf_orientation/ so that ``ros2 run`` finds them
after ``colcon build``.

Version ranges here are deliberately loose; the exact, reproducible pins live
in requirements.txt.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = 'ukf_orientation'

# The ONE list of executables. test/test_colcon.py reads it with ast (without
# running setup()), so keep it a plain module-level list of string literals
# of the form 'name = module:function'.
CONSOLE_SCRIPTS = [
    'ukf-orientation = ukf_orientation.cli:main',
    'player = ukf_orientation.nodes.entry:player',
    'ukf = ukf_orientation.nodes.entry:ukf',
    'stitcher = ukf_orientation.nodes.entry:stitcher',
    'recorder = ukf_orientation.nodes.entry:recorder',
]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    python_requires='>=3.10',
    install_requires=[
        'setuptools',
        'numpy>=1.24',
        'scipy>=1.10',
        'pyyaml>=6.0',
        'opencv-python-headless>=4.8',
        'matplotlib>=3.7',
        'numba>=0.58',
        'rosbags>=0.9',
        'tqdm>=4.60',
    ],
    extras_require={
        'dev': [
            'pytest>=7',
            'hypothesis>=6',
            'ahrs>=0.3',
            'imufusion>=1.2',
            'vqf>=2.0',
            'colcon-common-extensions>=0.3',
            'mcap>=1.1',
            'mcap-ros2-support>=0.5',
        ],
    },
    zip_safe=True,
    maintainer='ukf_orientation maintainers',
    maintainer_email='ukf_orientation@example.com',
    description='Quaternion UKF orientation filter for IMU data, with ROS 2 nodes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': CONSOLE_SCRIPTS,
    },
)
