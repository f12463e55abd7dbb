"""
Echo node: the floor under the controller node's latency (issue #13, item 3).

No law, no supervisor: it answers each shoulder sample on ``joint_states`` (sensor-data QoS,
as the controller takes it) at once, in the sample's callback, with a zero torque on
``effort_controller/commands`` (std_msgs/Float64MultiArray, reliable depth 10, as the
controller sends it), and reports on ``/diagnostics`` (status ``fmtej_echo``, once a second)
the figures the controller reports under the same keys
(:class:`fmtej_controller.supervisor.TimingStats`): the answers' rate and the latency from the
sample's stamp to the answer's publication, with the sample's arrival (stamp to callback).
What it measures is what the transport, the executor and one publication cost before any
controller code runs: ``fmtej-bench-graph`` prints it as the ``echo`` row beside the laws.
Real time only (a wall-clock figure). It commands torque: run it against the simulated plant
only, never a drive.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray
from fmtej_controller.node_runner import diagnostics_message, run_node
from fmtej_controller.sampling import ns_to_time, stamp_to_ns
from fmtej_controller.supervisor import TimingStats
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

NOMINAL_RATE_HZ = 1000.0
"""The rate the echo is judged at (the plant node's 1 kHz samples); it has no timer."""


class EchoNode(Node):

    def __init__(self):
        super().__init__('fmtej_echo')
        if self.get_parameter('use_sim_time').value:
            raise ValueError('the echo measures wall-clock latency: use_sim_time must be false')
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._cmd_pub = self.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                              reliable)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', reliable)
        self.create_subscription(JointState, 'joint_states', self._on_sample,
                                 qos_profile_sensor_data)
        self._msg = Float64MultiArray(data=[0.0])
        self._timing = TimingStats()
        self._answers = 0
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_sample(self, msg):
        arrived = ns_to_time(time.time_ns())
        self._cmd_pub.publish(self._msg)
        sent = ns_to_time(time.time_ns())
        stamp = ns_to_time(stamp_to_ns(msg.header.stamp))
        self._timing.tick(arrived)
        self._timing.latency(sent - stamp, sent - stamp, arrived - stamp)
        self._answers += 1

    def _publish_diagnostics(self):
        self._diag_pub.publish(diagnostics_message(
            self, 'fmtej_echo', 'running',
            {'answers': self._answers, **self._timing.summary(NOMINAL_RATE_HZ)}))


def main(args=None):
    run_node(EchoNode, args)


if __name__ == '__main__':
    main()
