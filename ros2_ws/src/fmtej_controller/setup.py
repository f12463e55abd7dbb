from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'fmtej_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
        (os.path.join('share', package_name, 'urdf'), glob('urdf/*.urdf')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='fmtej maintainers',
    # A placeholder (RFC 2606 .invalid): the lab that runs the rig puts its contact here.
    maintainer_email='replace-with-your-lab@fmtej.invalid',
    description='Fuzzy MTEJ control of underactuated arms: ROS-free core and nodes.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'fmtej-bench-fuzzy = fmtej_controller.bench_fuzzy:main',
            'fmtej-derive-dynamics = fmtej_controller.derive_dynamics:main',
            'controller_node = fmtej_controller.controller_node:main',
            'drive_node = fmtej_controller.drive_node:main',
            'joint_state_merger = fmtej_controller.joint_state_merger:main',
        ],
    },
)
