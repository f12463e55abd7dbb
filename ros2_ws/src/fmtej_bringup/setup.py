from glob import glob
import os

from setuptools import setup

package_name = 'fmtej_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=[],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
        (os.path.join('share', package_name, 'rviz'), glob('rviz/*.rviz')),
        (os.path.join('share', package_name, 'foxglove'), glob('foxglove/*.json')),
        (os.path.join('share', package_name, 'plotjuggler'), glob('plotjuggler/*.xml')),
    ],
    install_requires=['setuptools'],
    tests_require=['pytest'],
    zip_safe=True,
    maintainer='fmtej maintainers',
    # A placeholder (RFC 2606 .invalid): the lab that runs the rig puts its contact here.
    maintainer_email='replace-with-your-lab@fmtej.invalid',
    description='Launch files that start the fmtej nodes of several packages (the rig).',
    license='Apache-2.0',
)
