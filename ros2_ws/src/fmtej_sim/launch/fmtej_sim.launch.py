r"""
The simulated closed loop: plant (sim time), controller and recorder.

On a ROS 2 Jazzy install (the rig's PC, the Docker image)::

    ros2 launch fmtej_sim fmtej_sim.launch.py preset:=table5 controller:=fmtej \
        trajectory:=case2 bag_path:=/tmp/case2_bag

Arguments: ``preset`` (rig or table5; table5 also loads config/table5.yaml, the controller's
model of that arm), ``controller``, ``trajectory``, ``control_rate_hz``, ``time_scale``,
``bag_path`` (empty: no recorder). Parameters come from the installed config/fmtej_sim.yaml
and fmtej_controller's config/fmtej_controller.yaml. The wheel environment has no launch
package; there ``fmtej-graph`` starts the same nodes with the same files. The imports are
guarded so that this file still imports there (tests parse and import it).
"""

try:
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
    from launch_ros.substitutions import FindPackageShare
except ImportError:  # no launch / launch_ros wheels: describe() says so
    pass

from fmtej_controller.launching import describe

ARGUMENTS = {'preset': 'rig', 'controller': 'fmtej_rig', 'trajectory': 'case2',
             'control_rate_hz': '500.0', 'time_scale': '1.0', 'bag_path': ''}


def _nodes(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    sim = FindPackageShare('fmtej_sim').perform(context) + '/config/'
    control = FindPackageShare('fmtej_controller').perform(context) + '/config/'
    files = [sim + 'fmtej_sim.yaml', control + 'fmtej_controller.yaml']
    if arg['preset'] == 'table5':
        files.append(sim + 'table5.yaml')
    nodes = [
        Node(package='fmtej_sim', executable='plant_node', output='screen',
             parameters=[*files, {'preset': arg['preset'], 'sim_time': True,
                                  'time_scale': float(arg['time_scale'])}]),
        Node(package='fmtej_controller', executable='controller_node', output='screen',
             parameters=[*files, {'use_sim_time': True, 'controller': arg['controller'],
                                  'trajectory': arg['trajectory'],
                                  'control_rate_hz': float(arg['control_rate_hz'])}]),
    ]
    if arg['bag_path']:
        nodes.append(Node(package='fmtej_sim', executable='recorder_node', output='screen',
                          parameters=[*files, {'use_sim_time': True,
                                               'bag_path': arg['bag_path']}]))
    return nodes


def generate_launch_description():
    """Declare the arguments, then start the nodes they choose."""
    return describe(ARGUMENTS, _nodes, ', or fmtej-graph in the wheel environment')
