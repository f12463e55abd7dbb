"""
Camera node: ``camera/image_raw`` and ``camera/camera_info`` from a V4L2 device or a video file.

OpenCV's VideoCapture reads the frames in a reader thread (a device blocks until its next
frame; the executor must not), which stamps each frame with the node clock when it arrives and
publishes it (bgr8) with the CameraInfo of ``camera_info_file`` (the camera-info YAML ROS
drivers use; fmtej_vision.camera_info), on sensor-data QoS unless ``reliable`` is set.
A video file plays at ``fps`` (its own rate when 0), looping when ``loop`` is true.
``usb_cam`` or ``v4l2_camera`` publish the same topics and can be used instead.

``camera/set_camera_info`` (sensor_msgs/SetCameraInfo, camera_info_manager's service, which
camera_calibration's Commit button calls) checks the calibration against the frames' size,
writes it to ``camera_info_file`` (atomically; with no file,
``$ROS_HOME/camera_info/<camera_name>.yaml`` as camera_info_manager does, ROS_HOME defaulting
to ~/.ros) and publishes it with every frame from then on.

Parameters: ``source`` (``/dev/video0``, a device index ``0``, or a video file), ``width``,
``height``, ``fps`` (asked of a device; 0 keeps its default), ``exposure`` (the device's
CAP_PROP_EXPOSURE value; -1 leaves auto exposure), ``camera_info_file``, ``frame_id``,
``loop``, ``reliable``, ``camera_name``. A source that does not open ends the node with its
reason.
"""

from pathlib import Path
import threading
import time

import cv2
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from fmtej_controller.node_runner import run_node
from fmtej_controller.parameters import ros_home
from fmtej_vision.camera_info import check_camera_info, dump_camera_info, load_camera_info
from fmtej_vision.errors import CalibrationError
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from sensor_msgs.srv import SetCameraInfo


class CameraSourceError(ValueError):
    """A camera source that cannot be opened or read; the message says which and why."""


def open_source(source, width=0, height=0, fps=0.0, exposure=-1.0):
    """Open a source: return a cv2.VideoCapture and whether it is a live device (not a file)."""
    live = source.isdigit() or source.startswith('/dev/')
    if not live and not Path(source).is_file():
        raise CameraSourceError(f'camera source {source!r} is neither a device nor a file')
    capture = (cv2.VideoCapture(int(source)) if source.isdigit()
               else cv2.VideoCapture(source, cv2.CAP_V4L2) if source.startswith('/dev/')
               else cv2.VideoCapture(source))
    if not capture.isOpened():
        raise CameraSourceError(f'cannot open camera source {source!r} (permissions? another '
                                'program using it? a codec OpenCV lacks?)')
    if live:
        for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, width),
                            (cv2.CAP_PROP_FRAME_HEIGHT, height), (cv2.CAP_PROP_FPS, fps)):
            if value:
                capture.set(prop, value)
        if exposure >= 0:
            capture.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)      # V4L2: manual
            capture.set(cv2.CAP_PROP_EXPOSURE, exposure)
    return capture, live


class CameraNode(Node):
    """Frames from OpenCV as sensor_msgs/Image, with their CameraInfo."""

    def __init__(self, **kwargs):
        super().__init__('fmtej_camera', **kwargs)
        ro = {'read_only': True}
        for name, default, text in (
                ('source', '/dev/video0', 'V4L2 device, device index or video file'),
                ('width', 640, 'frame width asked of a device (pixels; 0: its default)'),
                ('height', 480, 'frame height asked of a device (pixels; 0: its default)'),
                ('fps', 0.0, 'frame rate (Hz): asked of a device, played from a file; 0: '
                             "the source's own"),
                ('exposure', -1.0, 'CAP_PROP_EXPOSURE of a device; -1: auto exposure'),
                ('camera_info_file', '', 'camera-info YAML (ROS format); empty: none'),
                ('frame_id', 'camera', 'header.frame_id of the frames'),
                ('loop', True, 'play a video file again from the start at its end'),
                ('reliable', False, 'publish reliably (depth 2) instead of sensor-data QoS'),
                ('camera_name', 'fmtej_camera', "the camera-info file's camera_name")):
            self.declare_parameter(name, default, ParameterDescriptor(description=text, **ro))
        gp = self.get_parameter
        self._source = gp('source').value
        self._capture, self._live = open_source(
            self._source, gp('width').value, gp('height').value, gp('fps').value,
            gp('exposure').value)
        fps = gp('fps').value or self._capture.get(cv2.CAP_PROP_FPS) or 30.0
        self._period = 1.0 / fps
        self._info = None
        info_file = gp('camera_info_file').value
        if info_file and Path(info_file).exists():
            self._info = CameraInfo(**load_camera_info(info_file))
        elif info_file:
            self.get_logger().warn(f'no camera info in {info_file} yet: frames go out without '
                                   'one until camera/set_camera_info stores a calibration')
        self._frame_id = gp('frame_id').value
        self._loop = bool(gp('loop').value)
        qos = (QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
               if gp('reliable').value else qos_profile_sensor_data)
        self._image_pub = self.create_publisher(Image, 'camera/image_raw', qos)
        self._info_pub = self.create_publisher(CameraInfo, 'camera/camera_info', qos)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._frames = 0
        self._status = 'starting'
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_frames, daemon=True)
        self._reader.start()
        self._size = None                          # (width, height) of the frames, once seen
        self.create_service(SetCameraInfo, 'camera/set_camera_info', self._on_set_camera_info)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f'camera {self._source}: {fps:g} fps'
                               + ('' if self._info is None else ', with camera info'))

    def _read_frames(self):
        next_time = time.monotonic()
        while not self._stop.is_set():
            ok, frame = self._capture.read()
            if not ok:
                if not self._live and self._loop and self._frames:
                    self._capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    continue
                self._status = ('end of the video file' if not self._live
                                else f'no frame from {self._source}')
                self.get_logger().warn(self._status)
                if not self._live:
                    return
                time.sleep(0.1)
                continue
            if not self._live:                     # a file plays at its rate
                next_time += self._period
                time.sleep(max(0.0, next_time - time.monotonic()))
            self._publish(frame)

    def _publish(self, frame):
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        msg = Image(height=frame.shape[0], width=frame.shape[1], encoding='bgr8',
                    is_bigendian=0, step=frame.shape[1] * 3, data=frame.tobytes())
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self._frame_id
        self._size = (msg.width, msg.height)
        self._image_pub.publish(msg)
        info = self._info
        if info is not None:
            info.header = msg.header
            self._info_pub.publish(info)
        self._frames += 1
        self._status = 'streaming'

    def _info_path(self):
        path = self.get_parameter('camera_info_file').value
        if path:
            return Path(path)
        return ros_home() / 'camera_info' / f'{self.get_parameter("camera_name").value}.yaml'

    def _on_set_camera_info(self, request, response):
        """Store and use a calibration (camera_calibration's commit)."""
        info = request.camera_info
        size = self._size or (None, None)
        path = self._info_path()
        try:
            fields = check_camera_info(
                {'width': info.width, 'height': info.height,
                 'distortion_model': info.distortion_model, 'd': list(info.d),
                 'k': list(info.k), 'r': list(info.r), 'p': list(info.p)}, *size)
            path.parent.mkdir(parents=True, exist_ok=True)
            dump_camera_info(fields, path, self.get_parameter('camera_name').value)
        except (CalibrationError, OSError) as exc:
            response.success, response.status_message = False, f'not stored: {exc}'
            self.get_logger().error(f'set_camera_info refused: {exc}')
            return response
        self._info = CameraInfo(**fields)     # the reader thread publishes it from now on
        response.success = True
        response.status_message = f'stored in {path}'
        self.get_logger().info(f'camera calibration stored in {path}')
        return response

    def _publish_diagnostics(self):
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if self._status == 'streaming' else DiagnosticStatus.WARN,
            name='fmtej_camera', hardware_id=self._source, message=self._status,
            values=[KeyValue(key='frames', value=str(self._frames))])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)

    def destroy_node(self):
        self._stop.set()
        self._reader.join(timeout=1.0)
        self._capture.release()
        return super().destroy_node()


def main(args=None):
    run_node(CameraNode, args)


if __name__ == '__main__':
    main()
