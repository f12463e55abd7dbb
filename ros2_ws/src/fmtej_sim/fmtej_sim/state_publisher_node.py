"""
State publisher node: the arm's TF where no robot_state_publisher exists.

No robot_state_publisher exists in the wheel environment.

What robot_state_publisher does for this arm, in Python (:mod:`fmtej_controller.urdf_tf`): the
URDF (``robot_description``, default the rig's installed URDF) gives the joints; the fixed ones
go out once on ``/tf_static`` (transient local, as tf2's static broadcaster), and each message
on ``joint_states`` (remap it to ``robot/joint_states``, the merger's, as the launch files do)
gives the moving joints' transforms on ``/tf``, stamped with the message's stamp. On a ROS
install use robot_state_publisher itself (the rig launch does).
"""

from fmtej_controller.node_runner import run_node
from fmtej_controller.rig import urdf_path
from fmtej_controller.urdf_tf import moving_transforms, static_transforms, urdf_joints
from geometry_msgs.msg import TransformStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

STATIC_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _message(transforms, stamp):
    out = TFMessage()
    for t in transforms:
        msg = TransformStamped()
        msg.header.stamp = stamp
        msg.header.frame_id, msg.child_frame_id = t.parent, t.child
        v, q = msg.transform.translation, msg.transform.rotation
        v.x, v.y, v.z = t.translation
        q.x, q.y, q.z, q.w = t.rotation
        out.transforms.append(msg)
    return out


class StatePublisher(Node):
    """The arm's /tf and /tf_static from its URDF and joint states."""

    def __init__(self, **kwargs):
        super().__init__('fmtej_state_publisher', **kwargs)
        self.declare_parameter('robot_description', '', ParameterDescriptor(
            description="the URDF text ('': the rig's installed fmtej_arm.urdf)",
            read_only=True))
        text = self.get_parameter('robot_description').value or urdf_path().read_text()
        self._joints = urdf_joints(text)
        self._tf = self.create_publisher(TFMessage, '/tf', TF_QOS)
        static = self.create_publisher(TFMessage, '/tf_static', STATIC_QOS)
        static.publish(_message(static_transforms(self._joints),
                                self.get_clock().now().to_msg()))
        self.create_subscription(JointState, 'joint_states', self._on_joints,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def _on_joints(self, msg):
        transforms = moving_transforms(self._joints, dict(zip(msg.name, msg.position)))
        if transforms:
            self._tf.publish(_message(transforms, msg.header.stamp))


def main(args=None):
    run_node(StatePublisher, args)


if __name__ == '__main__':
    main()
