"""
Joint state merger node: the whole arm's ``robot/joint_states`` for robot_state_publisher.

Subscribes ``joint_states`` (the drive's shoulder, or the plant's) and ``vision/joint_states``
(the camera's elbow, or the plant's), both best effort as they are published, and publishes at
``rate_hz`` (50 Hz: RViz's rate, not the control loop's) the newest sample of every joint of
``joint_names`` in one sensor_msgs/JointState on ``robot/joint_states``, reliable (what
robot_state_publisher and joint_state_publisher subscribe), stamped with the newest sample's
stamp. Nothing while a joint has no sample younger than ``max_age_s``
(:class:`fmtej_controller.joint_merge.JointMerge`). The rig launch remaps robot_state_publisher's
``joint_states`` to it; the controller keeps reading the sources themselves.
"""

import time

from fmtej_controller.controller_settings import JOINT_NAMES
from fmtej_controller.joint_merge import JointMerge
from fmtej_controller.node_runner import run_node
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState


class JointStateMerger(Node):
    """Both joints of the arm in one message."""

    def __init__(self, **kwargs):
        super().__init__('fmtej_joint_state_merger', **kwargs)
        ro = {'read_only': True}
        self.declare_parameter('joint_names', list(JOINT_NAMES), ParameterDescriptor(
            description="the arm's joints, in the URDF's names", **ro))
        self.declare_parameter('rate_hz', 50.0, ParameterDescriptor(
            description='publication rate (Hz)', **ro, floating_point_range=[
                FloatingPointRange(from_value=1.0, to_value=1000.0, step=0.0)]))
        self.declare_parameter('max_age_s', 0.5, ParameterDescriptor(
            description='a joint whose newest sample is older stops the publication (s)', **ro))
        gp = self.get_parameter
        self._merge = JointMerge(list(gp('joint_names').value), gp('max_age_s').value)
        self._pub = self.create_publisher(JointState, 'robot/joint_states', QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        for topic in ('joint_states', 'vision/joint_states'):
            self.create_subscription(JointState, topic, self._on_joints,
                                     qos_profile_sensor_data)
        self._why = ''
        self.create_timer(1.0 / gp('rate_hz').value, self._publish)

    def _on_joints(self, msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self._merge.store(msg.name, msg.position, msg.velocity, msg.effort, stamp,
                          time.monotonic())

    def _publish(self):
        samples, why = self._merge.merged(time.monotonic())
        if why:
            if why != self._why:
                self.get_logger().warn(f'robot/joint_states paused: {why}',
                                       throttle_duration_sec=5.0)
            self._why = why
            return
        self._why = ''
        msg = JointState(name=list(self._merge.names),
                         position=[s.position for s in samples],
                         velocity=[s.velocity for s in samples],
                         effort=[s.effort for s in samples])
        newest = max(s.stamp_ns for s in samples)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(newest, 1_000_000_000)
        self._pub.publish(msg)


def main(args=None):
    run_node(JointStateMerger, args)


if __name__ == '__main__':
    main()
