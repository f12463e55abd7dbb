"""
``sim/ground_truth``: a simulated arm's true state, each step while somebody reads it.

One publisher for the plant node and the rig emulator: the joints' true angles and rates
(sensor_msgs/JointState, ``JOINT_NAMES``) and, as effort, the shoulder torque applied over the
step. Serialising 1 000 messages a second that no one subscribes to cost the rig emulator a
fifth of a core (issue #24), so a step publishes only while the topic has a reader; readers are
counted every :data:`CHECK_EVERY_STEPS` steps (a count costs more than a step), so a recorder
that joins misses fewer than that many steps. A run that must hold every step (a recording the
plant waits for) publishes always.
"""

from fmtej_controller.controller_settings import JOINT_NAMES
from sensor_msgs.msg import JointState

TOPIC = 'sim/ground_truth'
CHECK_EVERY_STEPS = 100


class GroundTruth:
    """The ``sim/ground_truth`` publisher of a node that steps a simulated arm."""

    def __init__(self, node, qos, always: bool = False):
        """Create the publisher on ``node``; ``always``: publish every step, read or not."""
        self.publisher = node.create_publisher(JointState, TOPIC, qos)
        self._always = always
        self._countdown = 0             # steps until the readers are counted again
        self._read = always

    def step(self, plant, torque: float, stamp) -> None:
        """Publish this step's true state (``plant.q``, ``plant.qd``) if somebody reads it."""
        self._countdown -= 1
        if self._countdown <= 0:
            self._countdown = CHECK_EVERY_STEPS
            self._read = self._always or self.publisher.get_subscription_count() > 0
        if self._read:
            self.publish(plant, torque, stamp)

    def publish(self, plant, torque: float, stamp) -> None:
        """Publish the true state now, read or not (a run's final state)."""
        msg = JointState(name=list(JOINT_NAMES), position=list(plant.q),
                         velocity=list(plant.qd), effort=[torque, 0.0])
        msg.header.stamp = stamp
        self.publisher.publish(msg)
