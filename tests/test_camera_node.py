"""The camera node on a video file the test writes, and the camera-info YAML it reads."""

import time

import cv2
import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data, QoSProfile  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402

from fmtej_controller.arm import PlanarArm  # noqa: E402
from fmtej_sim.camera import Camera, camera_params  # noqa: E402
from fmtej_vision.camera_info import dump_camera_info, load_camera_info  # noqa: E402
from fmtej_vision.camera_node import CameraNode, CameraSourceError, open_source  # noqa: E402
from fmtej_vision.errors import CalibrationError  # noqa: E402
from fmtej_vision.image import image_to_array  # noqa: E402

W, H, FPS, FRAMES = 160, 120, 30.0, 30


def square_at(k):
    """Top-left corner (u, v) of the 24 px red square in frame k."""
    return 10 + 3 * k, 20 + 2 * k


def write_video(path):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*'MJPG'), FPS, (W, H))
    assert writer.isOpened(), 'OpenCV cannot write MJPG video here'
    for k in range(FRAMES):
        frame = np.full((H, W, 3), 60, np.uint8)
        u, v = square_at(k)
        frame[v:v + 24, u:u + 24] = (0, 0, 230)
        writer.write(frame)
    writer.release()
    return path


def red_centre(frame):
    mask = (frame[:, :, 2] > 150) & (frame[:, :, 0] < 100)
    vs, us = np.nonzero(mask)
    return us.mean(), vs.mean()


def _close(executor, node, probe, context):
    executor.shutdown()
    if node is not None:
        node.destroy_node()
    probe.destroy_node()
    rclpy.try_shutdown(context=context)


def test_camera_info_yaml_round_trip_and_refusals(tmp_path):
    arm = PlanarArm(lengths=(0.4, 0.4), com=(0.2, 0.2), masses=(0.25, 0.15),
                    inertias=(0.003, 0.002))
    fields = Camera(camera_params('rig_distorted'), arm).camera_info_fields()
    loaded = load_camera_info(dump_camera_info(fields, tmp_path / 'cam.yaml'))
    assert loaded.keys() == fields.keys()
    for key in ('k', 'r', 'p', 'd'):
        np.testing.assert_allclose(loaded[key], fields[key], rtol=0, atol=1e-12)
    assert (loaded['width'], loaded['height']) == (640, 480)
    text = (tmp_path / 'cam.yaml').read_text().replace('rows: 3', 'rows: 2', 1)
    (tmp_path / 'bad.yaml').write_text(text)
    with pytest.raises(CalibrationError, match='camera_matrix must be 3x3'):
        load_camera_info(tmp_path / 'bad.yaml')
    with pytest.raises(CalibrationError, match='cannot read'):
        load_camera_info(tmp_path / 'missing.yaml')


def test_a_source_that_does_not_exist_is_refused_with_its_name(tmp_path):
    with pytest.raises(CameraSourceError, match='nowhere.avi'):
        open_source(str(tmp_path / 'nowhere.avi'))


def test_video_file_frames_arrive_in_order_with_their_camera_info(tmp_path):
    video = write_video(tmp_path / 'arm.avi')
    info_file = tmp_path / 'cam.yaml'
    fields = {'width': W, 'height': H, 'distortion_model': 'plumb_bob', 'd': [0.1, 0, 0, 0, 0],
              'k': [200.0, 0, 80, 0, 200.0, 60, 0, 0, 1], 'r': [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
              'p': [200.0, 0, 80, 0, 0, 200.0, 60, 0, 0, 0, 1, 0]}
    dump_camera_info(fields, info_file)
    context = Context()
    rclpy.init(context=context)
    probe = rclpy.create_node('probe', context=context)
    images, infos = [], []
    qos = QoSProfile(depth=100, reliability=qos_profile_sensor_data.reliability)
    probe.create_subscription(Image, 'camera/image_raw', images.append, qos)
    probe.create_subscription(CameraInfo, 'camera/camera_info', infos.append, qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    node = None
    try:
        node = CameraNode(context=context, parameter_overrides=[
            Parameter('source', value=str(video)), Parameter('loop', value=False),
            Parameter('camera_info_file', value=str(info_file))])
        executor.add_node(node)
        deadline = time.monotonic() + 20.0
        while node._status != 'end of the video file' and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for _ in range(20):
            executor.spin_once(timeout_sec=0.05)
    finally:
        _close(executor, node, probe, context)
    # Discovery may take the first frames; the rest come, in order, where they were drawn.
    assert len(images) >= FRAMES // 2, len(images)
    centres = [red_centre(image_to_array(m.encoding, m.height, m.width, m.step, m.data))
               for m in images]
    expected = [(square_at(k)[0] + 11.5, square_at(k)[1] + 11.5) for k in range(FRAMES)]
    ks = []
    for u, v in centres:
        k = int(np.argmin([np.hypot(u - a, v - b) for a, b in expected]))
        assert np.hypot(u - expected[k][0], v - expected[k][1]) < 1.0, (u, v, expected[k])
        ks.append(k)
    assert ks == sorted(ks) and len(set(ks)) == len(ks) and ks[-1] == FRAMES - 1
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in images]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert infos and list(infos[-1].k) == fields['k'] and list(infos[-1].d) == fields['d']


def test_set_camera_info_stores_the_calibration_and_publishes_it(tmp_path):
    """camera_calibration's commit: the camera node's camera/set_camera_info checks the size
    against its frames, writes camera_info_file and publishes the new calibration."""
    from sensor_msgs.srv import SetCameraInfo
    video = write_video(tmp_path / 'arm.avi')
    info_file = tmp_path / 'cam.yaml'
    context = Context()
    rclpy.init(context=context)
    probe = rclpy.create_node('probe', context=context)
    infos = []
    qos = QoSProfile(depth=100, reliability=qos_profile_sensor_data.reliability)
    probe.create_subscription(CameraInfo, 'camera/camera_info', infos.append, qos)
    client = probe.create_client(SetCameraInfo, 'camera/set_camera_info')
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    node = None

    def call(info):
        future = client.call_async(SetCameraInfo.Request(camera_info=info))
        deadline = time.monotonic() + 10.0
        while not future.done():
            assert time.monotonic() < deadline, 'no answer from set_camera_info'
            executor.spin_once(timeout_sec=0.05)
        return future.result()

    try:
        node = CameraNode(context=context, parameter_overrides=[
            Parameter('source', value=str(video)), Parameter('loop', value=True),
            Parameter('camera_info_file', value=str(info_file))])
        executor.add_node(node)
        deadline = time.monotonic() + 10.0
        while (node._size is None or not client.service_is_ready()) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        good = CameraInfo(width=W, height=H, distortion_model='plumb_bob',
                          d=[0.05, 0.0, 0.0, 0.0, 0.0],
                          k=[150.0, 0, 80, 0, 151.0, 60, 0, 0, 1],
                          r=[1.0, 0, 0, 0, 1, 0, 0, 0, 1],
                          p=[150.0, 0, 80, 0, 0, 151.0, 60, 0, 0, 0, 1, 0])
        wrong = CameraInfo(width=640, height=480, distortion_model='plumb_bob', d=good.d,
                           k=good.k, r=good.r, p=good.p)
        refused = call(wrong)
        assert not refused.success and '640x480' in refused.status_message
        assert not info_file.exists()
        stored = call(good)
        assert stored.success and str(info_file) in stored.status_message
        assert load_camera_info(info_file)['k'] == list(good.k)
        infos.clear()
        deadline = time.monotonic() + 10.0
        while not infos and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        _close(executor, node, probe, context)
    assert infos and list(infos[-1].k) == list(good.k) and list(infos[-1].d) == list(good.d)


def test_a_frame_is_grabbed_for_the_calibration_while_the_camera_runs(tmp_path):
    """fmtej-grab-frame (the calibration's first step) takes a frame off camera/image_raw of
    a running camera node, as it was drawn."""
    import subprocess

    from fmtej_sim.graph import executable
    video = write_video(tmp_path / 'arm.avi')
    context = Context()
    rclpy.init(context=context)
    node = CameraNode(context=context, parameter_overrides=[
        Parameter('source', value=str(video)), Parameter('loop', value=True)])
    try:
        out = tmp_path / 'target.png'
        run = subprocess.run([executable('fmtej_vision', 'fmtej-grab-frame'), str(out),
                              '--timeout', '20'], capture_output=True, text=True, timeout=60)
        assert run.returncode == 0, run.stdout + run.stderr
        assert f'wrote {out}: {W}x{H} bgr8' in run.stdout
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    frame = cv2.imread(str(out))
    u, v = red_centre(frame)
    assert min(np.hypot(u - (square_at(k)[0] + 11.5), v - (square_at(k)[1] + 11.5))
               for k in range(FRAMES)) < 1.0
    missing = subprocess.run([executable('fmtej_vision', 'fmtej-grab-frame'),
                              str(tmp_path / 'x.png'), '--timeout', '0.5'],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 1 and 'is the camera running' in missing.stderr
