"""
Launch file of fmtej_vision: the vision node with the package's parameter file.

On a ROS 2 Jazzy install (the rig, the Docker image):

    ros2 launch fmtej_vision fmtej_vision.launch.py [calibration:=/path/calibration.yaml]

``calibration`` is a file written by fmtej-calibrate; it is loaded after the package's
parameters, so its homography and camera model win.

The PyPI wheel environment of scripts/bootstrap.sh has no launch package, so the imports
below are guarded: the file still imports there (tests check it) and only
generate_launch_description() needs launch.
"""

try:
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.conditions import IfCondition, UnlessCondition
    from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
    from launch.substitutions import PythonExpression
    from launch_ros.actions import Node
    from launch_ros.substitutions import FindPackageShare
except ImportError:  # no launch / launch_ros wheels: require_launch() says so
    pass

from fmtej_controller.launching import require_launch

PACKAGE = 'fmtej_vision'


def generate_launch_description():
    """Return the launch description: the vision node, optionally with a calibration file."""
    require_launch()
    params = PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', 'fmtej_vision.yaml'])
    calibration = LaunchConfiguration('calibration')
    given = PythonExpression(["'", calibration, "' != ''"])
    return LaunchDescription([
        DeclareLaunchArgument('calibration', default_value='',
                              description='calibration YAML written by fmtej-calibrate'),
        Node(package='fmtej_vision', executable='vision_node', name='fmtej_vision',
             parameters=[params, calibration], condition=IfCondition(given)),
        Node(package='fmtej_vision', executable='vision_node', name='fmtej_vision',
             parameters=[params], condition=UnlessCondition(given)),
    ])
