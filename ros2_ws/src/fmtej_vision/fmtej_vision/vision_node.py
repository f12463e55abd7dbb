"""
Vision node: camera images -> the elbow angle (and a shoulder cross-check), issue #5.

Subscribes ``camera/image_raw`` (sensor_msgs/Image, bgr8 or rgb8; mono8 frames are refused
with a diagnostic: the markers are told apart by colour) and, with ``use_camera_info``,
``camera/camera_info`` (its K and D undistort the marker pixels). Per accepted frame it
publishes, stamped with the image's stamp:

- ``vision/joint_states`` (sensor_msgs/JointState): ``elbow`` (the passive joint the controller
  needs) and ``shoulder_vision``, the shoulder as the camera sees it. The encoder publishes
  ``shoulder`` on ``joint_states``; the camera's shoulder has its own name so that it never
  overwrites the encoder's in a consumer that merges joint states by name (the controller
  does). Positions wrapped to (-pi, pi] rad, velocities by a filtered derivative (rad/s);
- ``vision/link_poses`` (geometry_msgs/PoseArray, frame ``frame_id``): link 1 at the base and
  link 2 at the elbow, each turned by its absolute angle about z;
- ``vision/debug_image`` (sensor_msgs/Image bgr8) with the detections drawn, when
  ``publish_debug_image`` is true (also for frames refused for what they show, with the
  reason);
- ``/tf_static`` (transient local), once the calibration has a camera matrix (a parameter, or
  camera_info with ``use_camera_info``) and a frame has come: ``frame_id`` -> the images'
  frame (``camera``), the camera's pose from the homography
  (:func:`fmtej_vision.calibration.camera_pose`), again whenever the calibration changes.

A frame is judged by its stamp before anything else is done with it
(:func:`fmtej_controller.sampling.stamp_problem`, the controller's rule). One stamped 0 or
earlier (a camera that does not stamp its frames, or whose clock has not started; on a sim
clock 0 is its first instant and passes) and one whose stamp is
not newer than the newest accepted frame's (a repeat, or a clock that ran backwards) are refused
(reason ``stamp``) without being decoded or measured: neither reaches the velocity filters or
any output, and the next frame newer than the newest accepted one is measured as usual.
Refused frames (a stamp as above; bad encoding, size, step or data; a marker missing
or doubled; inconsistent geometry) publish nothing on ``vision/joint_states``; ``/diagnostics``
reports the frame counts, the detection rate, rejections by reason with the last message, and
the processing latency.
All the science is in :class:`fmtej_vision.pipeline.VisionPipeline`.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from fmtej_controller.node_runner import run_node
from fmtej_controller.sampling import ns_to_time, stamp_problem, stamp_to_ns
from fmtej_vision.angles import ArmGeometry, RateEstimator
from fmtej_vision.calibration import (calibration_from_parameters, camera_pose,
                                      quaternion_from_matrix)
from fmtej_vision.detection import DetectorConfig, MarkerSpec
from fmtej_vision.errors import FrameRejected, VisionError
from fmtej_vision.image import array_to_fields, image_to_array
from fmtej_vision.pipeline import annotate, VisionPipeline
from geometry_msgs.msg import Pose, PoseArray, TransformStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from sensor_msgs.msg import CameraInfo, Image, JointState
from tf2_msgs.msg import TFMessage

# The rig's simulated camera (fmtej_sim.camera preset 'rig'): 1.5 m over the base, fx = 430 px.
RIG_HOMOGRAPHY = [1.5 / 430.0, 0.0, -319.5 * 1.5 / 430.0,
                  0.0, -1.5 / 430.0, 239.5 * 1.5 / 430.0, 0.0, 0.0, 1.0]
RIG_CAMERA_MATRIX = [430.0, 0.0, 319.5, 0.0, 430.0, 239.5, 0.0, 0.0, 1.0]

# Live thresholds: (name, default, low, high, description).
DETECTOR = (
    ('hue_tolerance', 12.0, 1.0, 44.0, 'half-width of each marker hue window (0..179 scale)'),
    ('saturation_min', 90.0, 0.0, 255.0, 'minimum HSV saturation of a marker pixel'),
    ('value_min', 50.0, 0.0, 255.0, 'minimum HSV value of a marker pixel'),
    ('min_area_px', 12.0, 1.0, 1e5, 'smallest blob that counts as a marker (pixels)'),
    ('max_area_px', 800.0, 2.0, 1e6, 'largest blob that counts as a marker (pixels)'),
    ('chroma_floor', 12.0, 0.0, 127.0, 'chroma subtracted in the sub-pixel centroid'),
)
GEOMETRY = (
    ('length_tolerance_m', 0.01, 1e-4, 0.2, 'allowed link-length error of a frame (m)'),
    ('base_tolerance_m', 0.015, 1e-4, 0.5, 'allowed base-marker offset (m)'),
    ('min_separation_m', 0.05, 1e-4, 0.5, 'markers closer than this are refused (m)'),
)


def _range(low, high):
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


def _yaw_quaternion(pose, yaw):
    pose.orientation.z = math.sin(0.5 * yaw)
    pose.orientation.w = math.cos(0.5 * yaw)


class VisionNode(Node):
    """Marker images in, ``vision/joint_states`` out."""

    def __init__(self, **kwargs):
        super().__init__('fmtej_vision', **kwargs)
        ro = {'read_only': True}
        dp = self.declare_parameter
        dp('link_lengths_m', [0.4, 0.4], ParameterDescriptor(
            description='link lengths the markers must show (m)', **ro))
        dp('base_xy_m', [0.0, 0.0], ParameterDescriptor(
            description='base marker position in the work plane (m)', **ro))
        dp('homography', RIG_HOMOGRAPHY, ParameterDescriptor(
            description='undistorted pixel -> work plane (m), 3x3 row-major (fmtej-calibrate)',
            **ro))
        dp('camera_matrix', RIG_CAMERA_MATRIX, ParameterDescriptor(
            description='camera matrix K, 3x3 row-major (px), for undistortion', **ro))
        dp('distortion', [0.0] * 5, ParameterDescriptor(
            description='OpenCV distortion k1 k2 p1 p2 k3 (all 0: none)', **ro))
        dp('image_width', 640, ParameterDescriptor(
            description='image width the calibration is for (0: any)', **ro,
            integer_range=[IntegerRange(from_value=0, to_value=8192, step=1)]))
        dp('image_height', 480, ParameterDescriptor(
            description='image height the calibration is for (0: any)', **ro,
            integer_range=[IntegerRange(from_value=0, to_value=8192, step=1)]))
        dp('use_camera_info', False, ParameterDescriptor(
            description='take K and D from camera/camera_info instead of the parameters', **ro))
        dp('marker_hues', [120.0, 60.0, 0.0], ParameterDescriptor(
            description='hues (OpenCV 0..179) of the base, elbow and tip markers; live, with '
                        'the thresholds: tune them on vision/debug_image'))
        dp('coarse_step', 3, ParameterDescriptor(
            description='pixel stride of the coarse detection pass', **ro,
            integer_range=[IntegerRange(from_value=1, to_value=4, step=1)]))
        dp('marker_radius_m', 0.02, ParameterDescriptor(
            description='radius of the marker discs (m)', **ro,
            floating_point_range=_range(1e-3, 0.2)))
        dp('min_area_fraction', 0.8, ParameterDescriptor(
            description='a marker showing less of its disc is refused as partly hidden (0: off)',
            floating_point_range=_range(0.0, 0.99)))
        for name, default, low, high, text in DETECTOR + GEOMETRY:
            dp(name, default, ParameterDescriptor(description=text,
                                                  floating_point_range=_range(low, high)))
        dp('velocity_cutoff_hz', 20.0, ParameterDescriptor(
            description='low-pass cut-off of the angle derivative (Hz)', **ro,
            floating_point_range=_range(0.1, 1000.0)))
        dp('max_gap_s', 0.2, ParameterDescriptor(
            description='a longer gap between accepted frames restarts the rate (s)', **ro,
            floating_point_range=_range(1e-3, 10.0)))
        dp('elbow_joint_name', 'elbow', ParameterDescriptor(
            description='JointState name of the elbow', **ro))
        dp('shoulder_joint_name', 'shoulder_vision', ParameterDescriptor(
            description="JointState name of the camera-measured shoulder (not the encoder's "
                        '"shoulder")', **ro))
        dp('frame_id', 'fmtej_base', ParameterDescriptor(
            description='frame of vision/link_poses: the work plane, the arm base frame', **ro))
        dp('publish_debug_image', False, ParameterDescriptor(
            description='publish vision/debug_image with the detections drawn'))
        dp('reliable_images', False, ParameterDescriptor(
            description='subscribe camera/image_raw reliably (depth 2): only a reliable camera '
            'publisher matches then; the default best effort matches any camera driver', **ro))
        dp('diagnostics_period_s', 1.0, ParameterDescriptor(
            description='period of the /diagnostics status (s)', **ro,
            floating_point_range=_range(0.05, 60.0)))

        gp = self.get_parameter
        self._calib_params = {
            'homography': list(gp('homography').value),
            'camera_matrix': list(gp('camera_matrix').value),
            'distortion': list(gp('distortion').value),
            'image_width': gp('image_width').value, 'image_height': gp('image_height').value}
        self._pipeline = self._build_pipeline({})
        self._names = [gp('shoulder_joint_name').value, gp('elbow_joint_name').value]
        cutoff, gap = gp('velocity_cutoff_hz').value, gp('max_gap_s').value
        self._rates = [RateEstimator(cutoff, gap), RateEstimator(cutoff, gap)]
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)

        self._joint_pub = self.create_publisher(JointState, 'vision/joint_states',
                                                qos_profile_sensor_data)
        self._pose_pub = self.create_publisher(PoseArray, 'vision/link_poses',
                                               qos_profile_sensor_data)
        self._debug_pub = self.create_publisher(Image, 'vision/debug_image',
                                                qos_profile_sensor_data)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', reliable)
        self._tf_static = self.create_publisher(TFMessage, '/tf_static', QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._camera_tf = None          # (calibration, image frame) of the last one sent
        # Best effort matches every camera driver; but a best-effort 640x480 frame (900 kB)
        # is lost whenever one of its DDS fragments is (measured in the simulated graph: 82
        # of 360 frames arrived), so the graph, whose camera publishes reliably, asks for
        # reliable_images.
        self.create_subscription(
            Image, 'camera/image_raw', self._on_image,
            QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
            if gp('reliable_images').value else qos_profile_sensor_data)
        if gp('use_camera_info').value:
            self.create_subscription(CameraInfo, 'camera/camera_info', self._on_camera_info,
                                     qos_profile_sensor_data)
        self._camera_info_problem = ''
        self._newest_ns = None                  # stamp (ns) of the newest accepted frame
        self._sim_clock = bool(self.get_parameter('use_sim_time').value)
        self._frames = 0
        self._accepted = 0
        self._rejected = {}
        self._last_reason = ''
        self._window = [0, 0]                   # frames, accepted since the last diagnostics
        self._processing = []                   # seconds per frame since the last diagnostics
        self._age = []                          # image stamp -> processed (s), same window
        self.create_timer(gp('diagnostics_period_s').value, self._publish_diagnostics)
        self.get_logger().info('vision: waiting for camera/image_raw')

    # --- parameters ------------------------------------------------------------------------

    def _build_pipeline(self, changes):
        def value(name):
            return changes[name] if name in changes else self.get_parameter(name).value

        hues = list(value('marker_hues'))
        if len(hues) != 3:
            raise VisionError(f'marker_hues needs 3 hues (base, elbow, tip), got {len(hues)}')
        detector = DetectorConfig(
            markers=tuple(MarkerSpec(n, float(h))
                          for n, h in zip(('base', 'elbow', 'tip'), hues)),
            coarse_step=int(value('coarse_step')),
            **{name: float(value(name)) for name, *_ in DETECTOR})
        geometry = ArmGeometry(lengths=tuple(value('link_lengths_m')),
                               base_xy=tuple(value('base_xy_m')),
                               **{name: float(value(name)) for name, *_ in GEOMETRY})
        return VisionPipeline(calibration_from_parameters(self._calib_params), geometry,
                              detector, marker_radius_m=float(value('marker_radius_m')),
                              min_area_fraction=float(value('min_area_fraction')))

    def _validate(self, params):
        changes = {p.name: p.value for p in params}
        try:
            self._build_pipeline(changes)
        except VisionError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, params):
        names = ({name for name, *_ in DETECTOR + GEOMETRY}
                 | {'min_area_fraction', 'marker_hues'})
        if any(p.name in names for p in params):
            self._pipeline = self._build_pipeline({})

    def _on_camera_info(self, msg):
        if len(msg.k) != 9 or msg.k[0] <= 0:
            self._camera_info_problem = ('camera_info has no camera matrix K: calibrate the '
                                         'camera or set use_camera_info false')
            self.get_logger().warn(self._camera_info_problem, throttle_duration_sec=5.0)
            return
        params = dict(self._calib_params, camera_matrix=[float(v) for v in msg.k],
                      distortion=[float(v) for v in msg.d] if len(msg.d) else [0.0] * 5)
        if params != self._calib_params:
            try:
                calibration_from_parameters(params)
            except VisionError as exc:
                self._camera_info_problem = f'camera_info not usable: {exc}'
                self.get_logger().warn(self._camera_info_problem, throttle_duration_sec=5.0)
                return
            self._calib_params = params
            self._camera_info_problem = ''
            self._pipeline = self._build_pipeline({})

    # --- frames ----------------------------------------------------------------------------

    def _publish_camera_tf(self, image):
        """Send the camera's frame once per calibration (and image frame)."""
        calibration = self._pipeline.calibration
        # The calibration object itself, not its id(): a new one may reuse a freed one's id.
        sent = self._camera_tf
        if (sent is not None and sent[0] is calibration and sent[1] == image.header.frame_id) \
                or calibration.camera_matrix is None or not image.header.frame_id:
            return
        self._camera_tf = (calibration, image.header.frame_id)
        try:
            rotation, centre = camera_pose(calibration)
        except VisionError as exc:
            self.get_logger().warn(f'no camera frame on /tf_static: {exc}')
            return
        t = TransformStamped()
        t.header.stamp = image.header.stamp
        t.header.frame_id = self.get_parameter('frame_id').value
        t.child_frame_id = image.header.frame_id
        v, q = t.transform.translation, t.transform.rotation
        v.x, v.y, v.z = (float(c) for c in centre)
        q.x, q.y, q.z, q.w = quaternion_from_matrix(rotation)
        self._tf_static.publish(TFMessage(transforms=[t]))
        self.get_logger().info(f'camera frame {t.child_frame_id!r} at ({v.x:.3f}, {v.y:.3f}, '
                               f'{v.z:.3f}) m in {t.header.frame_id!r}')

    def _count_rejection(self, reason, message):
        self._rejected[reason] = self._rejected.get(reason, 0) + 1
        self._last_reason = message

    def _reject(self, reason, message):
        self._count_rejection(reason, message)
        self.get_logger().warn(f'frame refused: {message}', throttle_duration_sec=2.0)

    def _on_image(self, msg):
        start = time.perf_counter()
        self._frames += 1
        self._window[0] += 1
        # The stamp is judged first: a refused frame is neither decoded nor measured, so it
        # reaches neither the velocity filters nor any output.
        stamp_ns = stamp_to_ns(msg.header.stamp)
        problem = stamp_problem(stamp_ns, self._newest_ns, self._sim_clock)
        if problem:
            problem = f'frame {problem}: ' + (
                'the camera does not stamp its frames or its clock has not started '
                '(use_sim_time without /clock?)' if stamp_ns <= 0 else
                "a repeated frame or the camera's clock ran backwards")
            self._count_rejection('stamp', problem)
            self.get_logger().warn(f'frame refused: {problem}', throttle_duration_sec=1.0)
            return
        frame = None
        try:
            frame = image_to_array(msg.encoding, msg.height, msg.width, msg.step, msg.data)
            if frame.ndim == 2:
                raise FrameRejected('mono8 image: the markers are told apart by colour, '
                                    'publish bgr8 or rgb8', 'encoding')
            result = self._pipeline.measure(frame)
        except FrameRejected as exc:
            self._reject(exc.reason, str(exc))
            self._publish_debug(msg, frame, None, str(exc))
            return
        except VisionError as exc:              # the image fields themselves
            self._reject('format', str(exc))
            return
        self._publish_camera_tf(msg)
        self._newest_ns = stamp_ns
        now = ns_to_time(self.get_clock().now().nanoseconds)
        t = ns_to_time(stamp_ns)
        rates = [est.update(t, angle) for est, angle in zip(self._rates, result.q)]
        js = JointState(name=list(self._names), position=[float(v) for v in result.q],
                        velocity=[float(r) if r is not None else 0.0 for r in rates])
        js.header.stamp = msg.header.stamp
        js.header.frame_id = msg.header.frame_id
        self._joint_pub.publish(js)
        poses = PoseArray()
        poses.header.stamp = msg.header.stamp
        poses.header.frame_id = self.get_parameter('frame_id').value
        for origin, theta in ((result.points[0], result.theta[0]),
                              (result.points[1], result.theta[1])):
            pose = Pose()
            pose.position.x, pose.position.y = float(origin[0]), float(origin[1])
            _yaw_quaternion(pose, theta)
            poses.poses.append(pose)
        self._pose_pub.publish(poses)
        self._accepted += 1
        self._window[1] += 1
        self._publish_debug(msg, frame, result, '')
        self._processing.append(time.perf_counter() - start)
        self._age.append(now - t)

    def _publish_debug(self, msg, frame, result, message):
        if frame is None or not self.get_parameter('publish_debug_image').value:
            return
        out = Image(**array_to_fields(annotate(frame, result, message)))
        out.header = msg.header
        self._debug_pub.publish(out)

    def _publish_diagnostics(self):
        frames, accepted = self._window
        rate = accepted / frames if frames else 0.0
        if frames == 0:
            level, text = DiagnosticStatus.WARN, 'no camera images'
        elif accepted == 0:
            level, text = DiagnosticStatus.ERROR, f'every frame refused: {self._last_reason}'
        elif accepted < frames:
            level, text = DiagnosticStatus.WARN, (f'{frames - accepted} of {frames} frames '
                                                  f'refused; last: {self._last_reason}')
        else:
            level, text = DiagnosticStatus.OK, 'tracking'
        proc = self._processing
        values = [KeyValue(key='frames', value=str(self._frames)),
                  KeyValue(key='accepted', value=str(self._accepted)),
                  KeyValue(key='detection_rate', value=f'{rate:.3f}'),
                  KeyValue(key='rejected', value=str(sum(self._rejected.values()))),
                  KeyValue(key='last_rejection', value=self._last_reason),
                  KeyValue(key='processing_ms_mean',
                           value=f'{1e3 * sum(proc) / len(proc):.3f}' if proc else ''),
                  KeyValue(key='processing_ms_max',
                           value=f'{1e3 * max(proc):.3f}' if proc else ''),
                  KeyValue(key='latency_ms_mean',
                           value=f'{1e3 * sum(self._age) / len(self._age):.3f}'
                           if self._age else '')]
        values += [KeyValue(key=f'rejected_{k}', value=str(v))
                   for k, v in sorted(self._rejected.items())]
        if self._camera_info_problem:
            values.append(KeyValue(key='camera_info', value=self._camera_info_problem))
            level = max(level, DiagnosticStatus.WARN)
        status = DiagnosticStatus(level=level, name='fmtej_vision', hardware_id='fmtej_camera',
                                  message=text, values=values)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)
        self._window = [0, 0]
        self._processing = []
        self._age = []


def main(args=None):
    run_node(VisionNode, args)


if __name__ == '__main__':
    main()
