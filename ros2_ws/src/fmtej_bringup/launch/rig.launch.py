r"""
The rig: camera, Faulhaber drive, vision, controller and (optionally) the recorder.

On the rig's ROS 2 Jazzy install (or docker/compose.rig.yaml)::

    ros2 launch fmtej_bringup rig.launch.py serial_port:=/dev/ttyUSB0 \
        calibration:=/path/calibration.yaml bag_path:=/data/run1

The camera is fmtej_vision's ``camera_node`` on ``camera_source`` (a V4L2 device or a video
file) with ``camera_info`` (a camera-info YAML); with ``camera_source:=''`` none is started
and another driver (``usb_cam``, ``v4l2_camera``) publishes ``camera/image_raw``. The drive
node is a lifecycle node and comes up *unconfigured, motor disabled*: nothing moves until you
configure and activate it by hand (``ros2 lifecycle set /fmtej_drive configure``, then
``activate``); the controller commands
zero torque until both joints are measured. Parameters: the installed
config/fmtej_controller.yaml (controller and drive sections: the rig's numbers) and
fmtej_vision's config/fmtej_vision.yaml, then ``calibration`` (written by fmtej-calibrate).
The arm in RViz: fmtej_controller's ``joint_state_merger`` puts the drive's shoulder and the
vision's elbow into ``robot/joint_states``, from which ``robot_state_publisher`` (the arm's
URDF as ``robot_description``) publishes ``/tf`` and ``/tf_static`` (the vision's frame
``fmtej_base`` included). RViz is not started here (it is no dependency of the rig's image):
``rviz2 -d $(ros2 pkg prefix fmtej_bringup)/share/fmtej_bringup/rviz/fmtej.rviz`` shows the
arm, its TF and the vision's frame.
Arguments: ``serial_port``, ``baud``, ``camera_source``, ``camera_info``, ``controller``,
``trajectory``, ``calibration``, ``bag_path`` (empty: no recorder). The imports are guarded
so that this file still imports in the wheel environment, where launch does not exist.
"""

try:
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import LifecycleNode, Node
    from launch_ros.substitutions import FindPackageShare
except ImportError:  # no launch / launch_ros wheels: describe() says so
    pass

from fmtej_controller.launching import describe

ARGUMENTS = {'serial_port': '/dev/ttyUSB0', 'baud': '115200', 'camera_source': '/dev/video0',
             'camera_info': '', 'controller': 'fmtej_rig',
             'trajectory': 'case2', 'calibration': '', 'bag_path': ''}
RECORDED = ['joint_states', 'vision/joint_states', 'effort_controller/commands',
            'fmtej/state', 'fmtej/controller_state', '/diagnostics', 'robot/joint_states',
            '/tf', '/tf_static']


def _nodes(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    control = FindPackageShare('fmtej_controller').perform(context) + '/config/'
    vision = FindPackageShare('fmtej_vision').perform(context) + '/config/'
    files = [control + 'fmtej_controller.yaml', vision + 'fmtej_vision.yaml']
    with open(control + '../urdf/fmtej_arm.urdf') as urdf:
        description = urdf.read()
    if arg['calibration']:
        files.append(arg['calibration'])
    nodes = [
        LifecycleNode(package='fmtej_controller', executable='drive_node', name='fmtej_drive',
                      namespace='', output='screen',
                      parameters=[*files, {'port': arg['serial_port'],
                                           'baud': int(arg['baud'])}]),
        Node(package='fmtej_vision', executable='vision_node', output='screen',
             parameters=files),
        Node(package='fmtej_controller', executable='controller_node', output='screen',
             parameters=[*files, {'controller': arg['controller'],
                                  'trajectory': arg['trajectory'],
                                  # the drive's cycle (100 Hz) and the camera's frames:
                                  # a missed frame is not yet a lost sensor
                                  'stale_timeout_s': 0.1}]),
        Node(package='fmtej_controller', executable='joint_state_merger', output='screen'),
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             output='screen', parameters=[{'robot_description': description}],
             remappings=[('joint_states', 'robot/joint_states')]),
    ]
    if arg['camera_source']:
        nodes.append(Node(package='fmtej_vision', executable='camera_node', output='screen',
                          parameters=[{'source': arg['camera_source'],
                                       'camera_info_file': arg['camera_info']}]))
    if arg['bag_path']:
        nodes.append(Node(package='fmtej_sim', executable='recorder_node', output='screen',
                          parameters=[{'bag_path': arg['bag_path'], 'topics': RECORDED}]))
    return nodes


def generate_launch_description():
    """Declare the arguments, then start the rig's nodes (the drive left unconfigured)."""
    return describe(ARGUMENTS, _nodes)
