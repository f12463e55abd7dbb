"""
The controller node alone, with the installed config/fmtej_controller.yaml.

On a ROS 2 Jazzy install (the rig, the Docker image)::

    ros2 launch fmtej_controller fmtej_controller.launch.py controller:=fmtej trajectory:=case2

Arguments: ``controller``, ``trajectory``, ``use_sim_time`` (true beside a sim-time plant) and
``params_file`` (a further YAML loaded after the package's, e.g. fmtej_sim's table5.yaml).
The node comes up enabled and commands zero torque until both joint measurements arrive.
The imports are guarded so that this file still imports in the wheel environment.
"""

try:
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
    from launch_ros.substitutions import FindPackageShare
except ImportError:  # no launch / launch_ros wheels: describe() says so
    pass

from fmtej_controller.launching import describe

ARGUMENTS = {'controller': 'fmtej_rig', 'trajectory': 'case2', 'use_sim_time': 'false',
             'params_file': ''}


def _nodes(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    files = [FindPackageShare('fmtej_controller').perform(context)
             + '/config/fmtej_controller.yaml']
    if arg['params_file']:
        files.append(arg['params_file'])
    return [Node(package='fmtej_controller', executable='controller_node', output='screen',
                 parameters=[*files, {'controller': arg['controller'],
                                      'trajectory': arg['trajectory'],
                                      'use_sim_time': arg['use_sim_time'] == 'true'}])]


def generate_launch_description():
    """Declare the arguments, then start the controller they describe."""
    return describe(ARGUMENTS, _nodes)
