"""The vision node in one process (tier 2): rendered frames in over DDS, angles out.

A peer node publishes frames of the simulated rig camera (fmtej_sim.camera) on
``camera/image_raw`` and checks what the node publishes against the angles it rendered; bad
frames must give a diagnostic and no crash, and a frame stamped 0 or not newer than the newest
accepted one is refused before it is measured. Private rclpy Context, loopback only
(scripts/test.sh runs in a private network namespace).
"""

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time as TimeMsg  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Image, JointState  # noqa: E402

from fmtej_sim.camera import Camera, camera_params, image_fields  # noqa: E402
from fmtej_sim.presets import build_plant, preset_dict  # noqa: E402
from fmtej_vision.vision_node import VisionNode  # noqa: E402

ARM = build_plant(preset_dict('rig')).arm


@pytest.fixture
def graph():
    context = Context()
    rclpy.init(context=context)
    node = VisionNode(context=context, parameter_overrides=[
        Parameter('publish_debug_image', value=True),
        Parameter('diagnostics_period_s', value=0.1)])
    peer = rclpy.create_node('fmtej_test_camera', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(peer)
    got = dict(joints=[], poses=[], debug=[], diagnostics=[])
    peer.create_subscription(JointState, 'vision/joint_states', got['joints'].append,
                             qos_profile_sensor_data)
    peer.create_subscription(PoseArray, 'vision/link_poses', got['poses'].append,
                             qos_profile_sensor_data)
    peer.create_subscription(Image, 'vision/debug_image', got['debug'].append,
                             qos_profile_sensor_data)
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    peer.create_subscription(DiagnosticArray, '/diagnostics', got['diagnostics'].append,
                             reliable)
    images = peer.create_publisher(Image, 'camera/image_raw', qos_profile_sensor_data)
    deadline = time.monotonic() + 10.0
    while (node.count_publishers('camera/image_raw') < 1 or
           peer.count_publishers('vision/joint_states') < 1 or
           node.count_subscribers('vision/joint_states') < 1 or
           node.count_subscribers('vision/link_poses') < 1 or
           node.count_subscribers('vision/debug_image') < 1 or
           node.count_subscribers('/diagnostics') < 1) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    camera = Camera(camera_params('rig', gain_jitter=0.05), ARM)
    yield dict(node=node, peer=peer, executor=executor, images=images, camera=camera, **got)
    executor.shutdown()
    node.destroy_node()
    peer.destroy_node()
    rclpy.try_shutdown(context=context)


def stamp_of(seconds):
    return TimeMsg(sec=int(seconds), nanosec=int(round((seconds % 1.0) * 1e9)))


def send(g, fields, t):
    msg = Image(**fields)
    msg.header.stamp = stamp_of(t)
    msg.header.frame_id = 'camera'
    g['images'].publish(msg)


def spin_until(g, predicate, timeout=3.0):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        g['executor'].spin_once(timeout_sec=0.01)
    return predicate()


def test_rendered_frames_give_the_rendered_angles_and_rate(graph):
    # The elbow swings at 2 rad/s, the shoulder at -1 rad/s; 60 frames/s.
    q0, qd = np.array([0.4, -1.0]), np.array([-1.0, 2.0])
    for k in range(30):
        t = 100.0 + k / 60.0
        q = q0 + qd * (k / 60.0)
        count = len(graph['joints'])
        send(graph, image_fields(graph['camera'].render(q, qd)), t)
        assert spin_until(graph, lambda: len(graph['joints']) > count), f'no output, frame {k}'
        js = graph['joints'][-1]
        assert list(js.name) == ['shoulder_vision', 'elbow']
        assert js.header.stamp.sec == int(t) and abs(js.header.stamp.nanosec * 1e-9 -
                                                     t % 1.0) < 1e-6
        # Accuracy on the wire: 0.05 deg, far inside the 0.2 deg goal.
        assert abs(js.position[1] - q[1]) < math.radians(0.05)
        assert abs(js.position[0] - q[0]) < math.radians(0.05)
    # After 30 frames the 20 Hz filtered derivative has settled on the true rates.
    assert js.velocity[1] == pytest.approx(2.0, abs=0.05)
    assert js.velocity[0] == pytest.approx(-1.0, abs=0.05)
    assert spin_until(graph, lambda: len(graph['poses']) == 30 and len(graph['debug']) == 30)
    poses = graph['poses'][-1]
    elbow_xy = (poses.poses[1].position.x, poses.poses[1].position.y)
    t1 = q[0]
    assert elbow_xy == pytest.approx((0.4 * math.cos(t1), 0.4 * math.sin(t1)), abs=5e-4)
    yaw2 = 2.0 * math.atan2(poses.poses[1].orientation.z, poses.poses[1].orientation.w)
    assert math.remainder(yaw2 - (q[0] + q[1]), 2 * math.pi) == pytest.approx(0.0, abs=1e-3)
    assert graph['debug'][-1].encoding == 'bgr8' and graph['debug'][-1].width == 640
    assert spin_until(graph, lambda: any(
        s.message == 'tracking' for d in graph['diagnostics'] for s in d.status))


@pytest.mark.parametrize('case, reason', [
    ('encoding', 'not supported'),
    ('truncated', 'truncated'),
    ('empty', 'empty'),
    ('step', 'step'),
    ('size', 'calibration is for 640x480'),
    ('mono8', 'mono8'),
    ('missing', 'not found'),
    ('extra', 'blobs of the'),
])
def test_bad_frames_give_a_diagnostic_and_no_output_and_no_crash(graph, case, reason):
    frame = graph['camera'].render([0.5, 1.0])
    fields = image_fields(frame)
    if case == 'encoding':
        fields['encoding'] = '16UC1'
    elif case == 'truncated':
        fields['data'] = fields['data'][:-1000]
    elif case == 'empty':
        fields.update(height=0, width=0, step=0, data=b'')
    elif case == 'step':
        fields['step'] = 100
    elif case == 'size':
        fields = image_fields(np.ascontiguousarray(frame[:400, :600]))
    elif case == 'mono8':
        fields = image_fields(frame[..., 1].copy())
    elif case == 'missing':
        occluded = Camera(camera_params('rig', occlusions=((0, 0, 640, 200),)), ARM)
        fields = image_fields(occluded.render([math.pi / 2, 0.0]))   # elbow and tip hidden
    elif case == 'extra':
        frame = frame.copy()
        frame[400:412, 40:52] = (20, 10, 230)                        # a second red marker
        fields = image_fields(frame)
    send(graph, fields, 5.0)

    def said():
        return any(reason in kv.value for d in graph['diagnostics'] for s in d.status
                   for kv in s.values if kv.key == 'last_rejection')
    assert spin_until(graph, said), f'no diagnostic saying {reason!r}'
    assert graph['joints'] == []
    # The node is still alive and measures the next good frame.
    send(graph, image_fields(graph['camera'].render([0.5, 1.0])), 6.0)
    assert spin_until(graph, lambda: graph['joints'])
    assert graph['joints'][-1].position[1] == pytest.approx(1.0, abs=math.radians(0.05))


def latest_value(g, key):
    """Return the value of ``key`` in the newest /diagnostics status that has it, or None."""
    for array in reversed(g['diagnostics']):
        for status in array.status:
            for kv in status.values:
                if kv.key == key:
                    return kv.value
    return None


def count_measurements(node):
    """Return a list that gets each frame the node's pipeline measures from now on."""
    measured = []
    measure = node._pipeline.measure

    def counted(frame):
        measured.append(frame)
        return measure(frame)
    node._pipeline.measure = counted
    return measured


def tracker_state(node):
    return [(r._t, r._angle, r.rate) for r in node._rates]


@pytest.mark.parametrize('stamp, said', [
    (TimeMsg(sec=0, nanosec=0), 'frame stamped 0.000000000 s (an unset stamp)'),
    (TimeMsg(sec=-3, nanosec=0), 'stamped -3.000000000 s (an unset stamp)'),
])
def test_a_frame_stamped_zero_is_refused_before_it_is_measured(graph, stamp, said):
    node = graph['node']
    measured = count_measurements(node)
    msg = Image(**image_fields(graph['camera'].render([0.3, -1.2])))
    msg.header.stamp = stamp
    msg.header.frame_id = 'camera'
    graph['images'].publish(msg)
    assert spin_until(graph, lambda: latest_value(graph, 'rejected_stamp') == '1')
    assert said in latest_value(graph, 'last_rejection')
    assert latest_value(graph, 'accepted') == '0'
    # Refused before any processing: not measured, the velocity filters untouched.
    assert measured == []
    assert tracker_state(node) == [(None, None, None)] * 2
    # The next good frame is measured as usual: its angles, its stamp, its debug image.
    q = (0.5, 1.0)
    send(graph, image_fields(graph['camera'].render(q)), 6.0)
    assert spin_until(graph, lambda: graph['joints'] and graph['poses'] and graph['debug'])
    assert len(measured) == 1
    # Published in order on each topic: a refused frame's output would have come first.
    for out in (graph['joints'], graph['poses'], graph['debug']):
        assert (out[0].header.stamp.sec, out[0].header.stamp.nanosec) == (6, 0)
    js = graph['joints'][0]
    assert js.position[0] == pytest.approx(q[0], abs=math.radians(0.05))
    assert js.position[1] == pytest.approx(q[1], abs=math.radians(0.05))
    assert list(js.velocity) == [0.0, 0.0]           # the first sample of the filters
    assert latest_value(graph, 'rejected_stamp') == '1'


def test_a_frame_not_newer_than_the_newest_accepted_is_refused(graph):
    node = graph['node']
    q0, qd = np.array([0.4, -1.0]), np.array([-1.0, 2.0])

    def q_at(t):
        return q0 + qd * (t - 10.0)

    joints = graph['joints']
    for t in (10.0, 10.1):
        count = len(joints)
        send(graph, image_fields(graph['camera'].render(q_at(t), qd)), t)
        assert spin_until(graph, lambda: len(joints) > count), f'no output at {t} s'
    measured = count_measurements(node)
    tracker = tracker_state(node)
    # An arm far from its path: were either frame measured, the next rate would be far off.
    wrong = image_fields(graph['camera'].render((2.0, -2.5)))
    send(graph, wrong, 10.05)                       # runs backwards
    assert spin_until(graph, lambda: latest_value(graph, 'rejected_stamp') == '1')
    assert 'stamped 10.050000 s, not newer than the newest accepted (10.100000 s)' \
        in latest_value(graph, 'last_rejection')
    send(graph, wrong, 10.1)                        # repeats the newest accepted stamp
    assert spin_until(graph, lambda: latest_value(graph, 'rejected_stamp') == '2')
    assert 'stamped 10.100000 s, not newer' in latest_value(graph, 'last_rejection')
    assert measured == [] and tracker_state(node) == tracker
    assert len(joints) == 2
    # The next newer frame: its angles, and the rate over 10.1 -> 10.2 s as if no refused
    # frame had come.
    send(graph, image_fields(graph['camera'].render(q_at(10.2), qd)), 10.2)
    assert spin_until(graph, lambda: len(joints) == 3)
    assert len(measured) == 1
    js = joints[-1]
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (10, 200000000)
    q = q_at(10.2)
    assert js.position[0] == pytest.approx(q[0], abs=math.radians(0.05))
    assert js.position[1] == pytest.approx(q[1], abs=math.radians(0.05))
    assert js.velocity[0] == pytest.approx(qd[0], abs=0.05)
    assert js.velocity[1] == pytest.approx(qd[1], abs=0.05)
    assert [(j.header.stamp.sec, j.header.stamp.nanosec) for j in joints] == [
        (10, 0), (10, 100000000), (10, 200000000)]


def test_threshold_parameters_are_validated_live(graph):
    node = graph['node']
    result = node.set_parameters([Parameter('hue_tolerance', value=40.0)])[0]
    assert not result.successful and 'hue' in result.reason     # colours would be confused
    result = node.set_parameters([Parameter('length_tolerance_m', value=0.02)])[0]
    assert result.successful
    assert node._pipeline.geometry.length_tolerance_m == 0.02
    # The marker hues too (tuned on vision/debug_image under the lab's light), checked the same.
    result = node.set_parameters([Parameter('marker_hues', value=[118.0, 62.0, 2.0])])[0]
    assert result.successful
    assert [m.hue for m in node._pipeline.detector.config.markers] == [118.0, 62.0, 2.0]
    result = node.set_parameters([Parameter('marker_hues', value=[118.0, 110.0, 2.0])])[0]
    assert not result.successful and 'closer than two hue_tolerance' in result.reason


def test_camera_info_supplies_the_lens_model_for_undistortion():
    """And with K known, the camera's frame goes out on /tf_static where the camera is."""
    from rclpy.qos import DurabilityPolicy
    from sensor_msgs.msg import CameraInfo
    from tf2_msgs.msg import TFMessage

    from fmtej_sim.bench_vision import simulated_setup

    camera, pipeline = simulated_setup('rig_distorted', 5)
    homography = [float(v) for v in pipeline.calibration.homography.ravel()]
    context = Context()
    rclpy.init(context=context)
    node = VisionNode(context=context, parameter_overrides=[
        Parameter('use_camera_info', value=True), Parameter('homography', value=homography)])
    peer = rclpy.create_node('fmtej_test_camera_info', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(peer)
    joints = []
    peer.create_subscription(JointState, 'vision/joint_states', joints.append,
                             qos_profile_sensor_data)
    images = peer.create_publisher(Image, 'camera/image_raw', qos_profile_sensor_data)
    infos = peer.create_publisher(CameraInfo, 'camera/camera_info', qos_profile_sensor_data)
    frames = []
    peer.create_subscription(TFMessage, '/tf_static', frames.append, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    g = dict(executor=executor, images=images)
    try:
        assert spin_until(g, lambda: node.count_publishers('camera/camera_info') == 1 and
                          node.count_publishers('camera/image_raw') == 1 and
                          peer.count_publishers('vision/joint_states') == 1, timeout=10.0)
        info = CameraInfo(**camera.camera_info_fields())
        infos.publish(info)
        assert spin_until(g, lambda: node._pipeline.calibration.undistorts)
        for k, q in enumerate(((0.3, 1.1), (-2.4, -0.7), (1.9, 2.3))):
            send(g, image_fields(camera.render(q)), 10.0 + k)
            assert spin_until(g, lambda: len(joints) == k + 1)
            assert joints[-1].position[1] == pytest.approx(q[1], abs=math.radians(0.05))
            assert joints[-1].position[0] == pytest.approx(q[0], abs=math.radians(0.05))
        assert spin_until(g, lambda: bool(frames))
        t = frames[-1].transforms[0]
        assert (t.header.frame_id, t.child_frame_id) == ('fmtej_base', 'camera')
        p = camera.params
        v = t.transform.translation
        np.testing.assert_allclose([v.x, v.y, v.z], [p.x_m, p.y_m, p.height_m], atol=2e-3)
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()
        rclpy.try_shutdown(context=context)


def test_package_config_and_a_written_calibration_load_as_parameter_files(tmp_path):
    from pathlib import Path

    from fmtej_sim.calibrate_sim import main as calibrate_sim_main

    config = (Path(__file__).resolve().parents[1] / 'ros2_ws/src/fmtej_vision/config/'
              'fmtej_vision.yaml')
    calibration = tmp_path / 'calibration.yaml'
    assert calibrate_sim_main(['--camera-preset', 'rig_distorted', '-o',
                               str(calibration)]) == 0
    context = Context()
    rclpy.init(context=context)
    try:
        node = VisionNode(context=context, cli_args=[
            '--ros-args', '--params-file', str(config), '--params-file', str(calibration)])
        try:
            calib = node._pipeline.calibration
            assert calib.undistorts and (calib.width, calib.height) == (640, 480)
            assert node.get_parameter('shoulder_joint_name').value == 'shoulder_vision'
            camera = Camera(camera_params('rig_distorted'), ARM)
            q = (0.8, -2.1)
            m = node._pipeline.measure(camera.render(q))
            assert m.q[1] == pytest.approx(q[1], abs=math.radians(0.05))
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
