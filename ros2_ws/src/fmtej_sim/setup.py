from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'fmtej_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='fmtej maintainers',
    # A placeholder (RFC 2606 .invalid): the lab that runs the rig puts its contact here.
    maintainer_email='replace-with-your-lab@fmtej.invalid',
    description='Simulated underactuated arm, experiment runner and plant node for fmtej.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'fmtej-experiment = fmtej_sim.experiment:main',
            'fmtej-bench-sim = fmtej_sim.bench_sim:main',
            'fmtej-reproduce = fmtej_sim.reproduce:main',
            'plant_node = fmtej_sim.plant_node:main',
            'echo_node = fmtej_sim.echo_node:main',
            'rig_emulator_node = fmtej_sim.rig_emulator_node:main',
            'fmtej-graph = fmtej_sim.graph:main',
            'recorder_node = fmtej_sim.recorder_node:main',
            'state_publisher_node = fmtej_sim.state_publisher_node:main',
            'fmtej-analyze = fmtej_sim.analyze:main',
            'fmtej-sweep = fmtej_sim.sweep:main',
            'fmtej-tune = fmtej_sim.tune:main',
            'fmtej-bag-recover = fmtej_sim.bag_recover:main',
            'fmtej-bench-graph = fmtej_sim.bench_graph:main',
            'fmtej-bench-drive = fmtej_sim.bench_drive:main',
            'fmtej-bench-cpu = fmtej_sim.bench_cpu:main',
            'fmtej-study-drive = fmtej_sim.drive_study:main',
            'fmtej-study-loop = fmtej_sim.loop_study:main',
            'fmtej-bench-vision = fmtej_sim.bench_vision:main',
            'fmtej-calibrate-sim = fmtej_sim.calibrate_sim:main',
        ],
    },
)
