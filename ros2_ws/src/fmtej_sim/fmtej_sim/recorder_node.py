"""
Recorder node: the fmtej topics into a rosbag2 bag, written with ``rosbags`` (issue #4).

There is no rosbag2_py wheel, so this node plays the part of ``ros2 bag record`` in the wheel
environment (on the rig ``ros2 bag record`` works as well, and :mod:`fmtej_sim.analyze` reads
both). Every topic is subscribed with ``raw=True`` and its CDR wire bytes are stored as they
arrived: ``rclpy.serialization.serialize_message`` pads the CDR, and rosbags rejects that.

The bag is rosbag2 metadata version 9 (Jazzy), MCAP storage by default (``sqlite3`` on
request). Each message is stamped with its receive time on the node's clock (system time, or
sim time with ``use_sim_time``), as ``ros2 bag record`` does. A topic's connection is added
when its first message arrives, with the QoS profiles its publishers offer (what
``ros2 bag record`` stores as ``offered_qos_profiles``); topics that stayed silent are added
at close, so the bag lists every requested topic.

On SIGINT or SIGTERM the node stops, takes the messages DDS already delivered to it (anything
its readers have acknowledged), then closes the bag and logs how many messages it wrote. Beside
metadata.yaml it writes ``fmtej_integrity.json`` (per topic the count and CRC-32 sum of the
messages, :mod:`fmtej_sim.bag_integrity`), with which ``fmtej-analyze`` refuses a damaged bag.

A full disk: the node checks the free space of the bag's file system every ``min_free_mb`` / 4
MB written (and at the start). Below ``min_free_mb`` it stops recording, closes the bag (there
is room left for the index and metadata.yaml, so the bag stays readable), says so and exits
with status 3. A write that fails all the same (another process filled the disk faster) stops
it too; if the close then fails, the error names ``fmtej-bag-recover``
(:mod:`fmtej_sim.bag_recover`), which reads what a killed recorder left.

Parameters: ``bag_path`` (output folder, must not exist; ``{time}`` in it is the start time,
``YYYY_MM_DD-HH_MM_SS``, so each run gets a new folder: :mod:`fmtej_sim.bag_paths`; default
``fmtej_bag_{time}`` in the working folder), ``topics`` (names from
:data:`TOPIC_TYPES`), ``storage`` (``mcap`` or ``sqlite3``), ``queue_depth`` (per-topic
subscription queue, messages), ``min_free_mb``.
"""

import functools
import os
import signal
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from fmtej_interfaces.msg import ControllerState
from fmtej_sim.bag_integrity import Digest, write_integrity
from fmtej_sim.bag_paths import DEFAULT_BAG_PATH, new_bag_path, TIME_FIELD
from fmtej_sim.bag_types import fmtej_typestore
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray
from tf2_msgs.msg import TFMessage

# The topics of the fmtej graph (docs: DESIGN topic table): name -> (message class, sensor).
# Sensor streams are published best effort, so the recorder asks for best effort there (a
# reliable request would not match them); everything else is recorded reliably.
TOPIC_TYPES = {
    'joint_states': (JointState, True),
    'vision/joint_states': (JointState, True),
    'camera/image_raw': (Image, True),
    'camera/camera_info': (CameraInfo, True),
    'sim/ground_truth': (JointState, False),
    'effort_controller/commands': (Float64MultiArray, False),
    'fmtej/state': (JointState, False),
    'fmtej/controller_state': (ControllerState, False),
    'fmtej/reference': (PointStamped, False),
    'fmtej/end_effector': (PointStamped, False),
    'fmtej/debug': (Float64MultiArray, False),
    '/clock': (Clock, True),
    '/diagnostics': (DiagnosticArray, False),
    'robot/joint_states': (JointState, False),
    '/tf': (TFMessage, False),
    '/tf_static': (TFMessage, False),
}
LATCHED = {'/tf_static'}    # transient local: the recorder gets what was published before it
VIEWER_TOPICS = ['robot/joint_states', '/tf', '/tf_static', 'fmtej/controller_state']
"""What RViz, Foxglove and PlotJuggler show (fmtej-graph --tf records them too)."""
DEFAULT_TOPICS = ['joint_states', 'vision/joint_states', 'sim/ground_truth',
                  'effort_controller/commands', 'fmtej/state', '/diagnostics']
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
BAG_VERSION = 9          # rosbag2 metadata version of Jazzy
STOP_POLL_S = 0.1        # longest wait before a stop request is noticed (s)
DRAIN_TIMEOUT_S = 1.0    # longest time spent taking delivered messages after a stop (s)
DISK_FULL_STATUS = 3     # exit status after stopping on a full disk


class RecorderConfigError(ValueError):
    """A recorder parameter that cannot be used; the message says what to change."""


def ros_type_name(msg_class):
    """
    Return the ROS 2 type name of a generated message class, e.g. ``'sensor_msgs/msg/JointState'``.

    :param msg_class: a message class such as :class:`sensor_msgs.msg.JointState`.
    """
    return f'{msg_class.__module__.split(".")[0]}/msg/{msg_class.__name__}'


def lookup_topic(name):
    """
    (message class, sensor stream) of one of our topics, by its name as given.

    A leading slash is optional for the relative names of :data:`TOPIC_TYPES`.

    :raises RecorderConfigError: for a topic the fmtej graph does not have.
    """
    for key in (name, name.lstrip('/'), '/' + name.lstrip('/')):
        if key in TOPIC_TYPES:
            return TOPIC_TYPES[key]
    raise RecorderConfigError(
        f'topic {name!r} is not one of the fmtej topics, so its message type is unknown; '
        f'record some of: {", ".join(TOPIC_TYPES)}')


def _qos_time(duration):
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec=sec, nsec=nsec)


def _qos_enum(enum, policy):
    return enum.__members__.get(policy.name, enum.UNKNOWN)


def bag_qos(profile):
    """
    Return a :class:`rclpy.qos.QoSProfile` as the :class:`rosbags.interfaces.Qos` a bag stores.

    Durations become (sec, nsec); an infinite one (2^63 - 1 ns) stays as rosbag2 writes it,
    9223372036 s 854775807 ns.
    """
    return Qos(history=_qos_enum(QosHistory, profile.history), depth=int(profile.depth),
               reliability=_qos_enum(QosReliability, profile.reliability),
               durability=_qos_enum(QosDurability, profile.durability),
               deadline=_qos_time(profile.deadline), lifespan=_qos_time(profile.lifespan),
               liveliness=_qos_enum(QosLiveliness, profile.liveliness),
               liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


class RecorderNode(Node):
    """Records the selected fmtej topics into one rosbag2 bag."""

    def __init__(self, **kwargs):
        super().__init__('fmtej_recorder', **kwargs)
        ro = {'read_only': True}
        self.declare_parameter('bag_path', DEFAULT_BAG_PATH, ParameterDescriptor(
            description='output bag folder (must not exist yet); {time} in it is the start '
            'time (YYYY_MM_DD-HH_MM_SS), a new folder for each run', **ro))
        self.declare_parameter('topics', list(DEFAULT_TOPICS), ParameterDescriptor(
            description=f'topics to record, from: {", ".join(TOPIC_TYPES)}', **ro))
        self.declare_parameter('storage', 'mcap', ParameterDescriptor(
            description=f'storage plugin: {" or ".join(STORAGES)}', **ro))
        self.declare_parameter('queue_depth', 1000, ParameterDescriptor(
            description='subscription queue per topic (messages): what a burst may reach '
            'before the recorder takes it', **ro,
            integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)]))
        self.declare_parameter('min_free_mb', 200, ParameterDescriptor(
            description='stop recording (the bag closed and readable, exit status 3) when the '
            "bag's file system has less free space than this (MB)", **ro,
            integer_range=[IntegerRange(from_value=1, to_value=1000000, step=1)]))
        gp = self.get_parameter
        path = new_bag_path(gp('bag_path').value)
        if not path:
            raise RecorderConfigError('bag_path is empty: pass -p bag_path:=<new folder> (or '
                                      f'one with {TIME_FIELD} in it)')
        storage = gp('storage').value
        if storage not in STORAGES:
            raise RecorderConfigError(
                f'storage must be one of {tuple(STORAGES)}, got {storage!r}')
        topics = gp('topics').value
        if not topics:
            raise RecorderConfigError('topics is empty: name at least one topic to record')
        # Every name is checked before the bag exists; a name given twice is recorded once.
        kinds = {}
        for name in topics:
            kinds.setdefault(self.resolve_topic_name(name), lookup_topic(name))
        depth = int(gp('queue_depth').value)

        self._typestore = fmtej_typestore()
        try:
            self._writer = Writer(path, version=BAG_VERSION, storage_plugin=STORAGES[storage])
            self._writer.open()
        except WriterError as exc:
            raise RecorderConfigError(f'cannot create the bag: {exc} Choose a new bag_path '
                                      f'(or put {TIME_FIELD} in it).') from None
        except OSError as exc:          # an unwritable or missing parent folder
            raise RecorderConfigError(f'cannot create the bag at {path!r}: {exc.strerror} '
                                      '(check that its parent folder exists and is '
                                      'writable)') from None
        self._path = path
        self._min_free = int(gp('min_free_mb').value) * 1_000_000
        self._check_every = self._min_free // 4     # bytes written between two checks
        self._unchecked = 0
        self.failed = ''        # why recording stopped on its own (a full disk), '' while fine
        self._write_failed = False
        self._check_disk()
        self._connections = {}                           # topic -> rosbags Connection
        self._types = {topic: ros_type_name(msg_class) for topic, (msg_class, _) in kinds.items()}
        self._digests = {topic: Digest() for topic in self._types}   # count, CRC per topic
        self._written = 0
        for topic, (msg_class, sensor) in kinds.items():
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                             reliability=(ReliabilityPolicy.BEST_EFFORT if sensor
                                          else ReliabilityPolicy.RELIABLE),
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL
                                         if topic in LATCHED
                                         else DurabilityPolicy.VOLATILE))
            self.create_subscription(msg_class, topic, functools.partial(self._on_message, topic),
                                     qos, raw=True)
        self.get_logger().info(f'recording {len(kinds)} topics to {path} ({storage}): '
                               + ', '.join(kinds))

    @property
    def written(self):
        """Messages written to the bag so far."""
        return self._written

    def _offered_qos(self, topic):
        return [bag_qos(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]

    def _connection(self, topic):
        conn = self._connections.get(topic)
        if conn is None:
            # Added on the first message, when the publishers are known: their offered QoS is
            # what a player needs to republish the topic as it was.
            conn = self._writer.add_connection(topic, self._types[topic],
                                               typestore=self._typestore,
                                               offered_qos_profiles=self._offered_qos(topic))
            self._connections[topic] = conn
        return conn

    def _check_disk(self):
        """Stop recording when the bag's file system is below ``min_free_mb``."""
        self._unchecked = 0
        st = os.statvfs(self._path)
        free = st.f_bavail * st.f_frsize
        if free < self._min_free and not self.failed:
            self.failed = (f'the disk is almost full ({free / 1e6:.1f} MB free, min_free_mb '
                           f'{self._min_free // 1_000_000}): recording stopped')

    def _on_message(self, topic, data):
        if self.failed:
            return
        try:
            self._writer.write(self._connection(topic), self.get_clock().now().nanoseconds,
                               data)
        except OSError as exc:
            self.failed = f'writing the bag failed ({exc.strerror or exc}): recording stopped'
            self._write_failed = True
            return
        self._digests[topic].add(data)
        self._written += 1
        self._unchecked += len(data)
        if self._unchecked >= self._check_every:
            self._check_disk()

    def drain(self, executor, timeout_s=DRAIN_TIMEOUT_S):
        """
        Take the messages DDS has already delivered to this node, then return.

        Called after a stop request: what the readers have acknowledged sits in the
        executor's queue and would be lost if the bag were closed now. Stops at the first
        moment nothing is waiting, or after ``timeout_s`` (s) on a graph that outpaces it.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            before = self._written
            executor.spin_once(timeout_sec=0.0)
            if self._written == before:
                return

    def close(self):
        """Write the bag's index and metadata.yaml and log the counts; safe to call twice."""
        if self._writer is None:
            return
        for topic in self._types:
            if topic not in self._connections:
                try:
                    self._connection(topic)
                except (RuntimeError, WriterError) as exc:   # the graph may be gone by now
                    self.get_logger().warn(f'{topic}: not listed in the bag ({exc})')
        writer, self._writer = self._writer, None
        recover = (f'{self._path} has no metadata; free some space, then run '
                   f'`fmtej-bag-recover {self._path}` for the messages written before')
        if self._write_failed:
            # A write cut short left part of a chunk in the file: an index written after it
            # would point into it. Leave the file as it is, for fmtej-bag-recover.
            try:
                writer.abort()
            except OSError:
                pass
            raise RecorderConfigError(f'{self.failed}: {recover}')
        try:
            writer.close()
            # What the bag holds, so that fmtej-analyze can tell a damaged bag (bag_integrity).
            write_integrity(self._path, self._digests)
        except OSError as exc:
            self.failed = self.failed or 'closing the bag failed'
            raise RecorderConfigError(f'{self.failed}, and the close failed '
                                      f'({exc.strerror or exc}): {recover}') from None
        counts = {t: d.count for t, d in self._digests.items()}
        silent = [t for t, n in counts.items() if n == 0]
        self.get_logger().info(
            f'closed bag {self._path}: {self._written} messages written ('
            + ', '.join(f'{t} {n}' for t, n in counts.items()) + ')'
            + (f'; no message on {", ".join(silent)}' if silent else ''))


def main(args=None):
    # rclpy's own SIGINT/SIGTERM handlers shut the context down at once, before the recorder
    # could take what DDS already delivered; these only ask the spin loop below to stop.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    # The EventsExecutor takes a raw message in about 40 us here, the SingleThreadedExecutor
    # in about 250 us: only the former keeps up with the ~5000 messages/s of the sim graph.
    executor = EventsExecutor()
    node = None
    status = 0
    try:
        node = RecorderNode()
        executor.add_node(node)
        # spin_once with a timeout, not spin(): Python runs the signal handler only between
        # callbacks, and spin() would never return without a context shutdown.
        while not stop.is_set() and not node.failed:
            executor.spin_once(timeout_sec=STOP_POLL_S)
        if not node.failed:
            node.drain(executor)
    except RecorderConfigError as exc:
        print(f'recorder_node: {exc}', file=sys.stderr, flush=True)
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                node.close()
            except RecorderConfigError as exc:
                print(f'recorder_node: {exc}', file=sys.stderr, flush=True)
                status = DISK_FULL_STATUS
            if node.failed and status != DISK_FULL_STATUS:
                print(f'recorder_node: {node.failed}; {node.written} messages are in the '
                      f'closed bag {node._path}', file=sys.stderr, flush=True)
                status = DISK_FULL_STATUS
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    raise SystemExit(main())
