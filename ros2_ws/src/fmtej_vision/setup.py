from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'fmtej_vision'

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
    description='Marker detection, planar calibration and the vision node for fmtej.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'vision_node = fmtej_vision.vision_node:main',
            'fmtej-calibrate = fmtej_vision.calibrate:main',
            'camera_node = fmtej_vision.camera_node:main',
            'fmtej-grab-frame = fmtej_vision.grab_frame:main',
        ],
    },
)
