"""The pure vision core (fmtej_vision) against the synthetic camera's ground truth."""

import array
import math
from pathlib import Path

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import yaml

from fmtej_sim.camera import Camera, camera_params, MARKER_COLOURS
from fmtej_sim.presets import build_plant, preset_dict
from fmtej_vision.angles import arm_angles, ArmGeometry, RateEstimator, wrap_angle
from fmtej_sim.bench_vision import CONDITIONS, run_benchmark, simulated_setup
from fmtej_sim.calibrate_sim import main as calibrate_sim_main
from fmtej_vision.calibrate import DEFAULT_TARGET, main as calibrate_main
from fmtej_vision.calibration import (Calibration, fit_calibration, match_references,
                                      read_calibration, write_calibration)
from fmtej_vision.detection import DetectorConfig, MarkerDetector, MarkerSpec
from fmtej_vision.errors import CalibrationError, FrameRejected, ImageFormatError, VisionError
from fmtej_vision.image import array_to_fields, image_to_array
from fmtej_vision.pipeline import VisionPipeline

ARM = build_plant(preset_dict('rig')).arm
REPO = Path(__file__).resolve().parents[1]
DEG = math.radians(1.0)


@pytest.fixture(scope='module', params=['rig', 'rig_distorted'])
def setup(request):
    return simulated_setup(request.param, 3, **CONDITIONS)


def angle_error(a, b):
    return abs(wrap_angle(a - b))


# --- detection -------------------------------------------------------------------------------

@pytest.mark.parametrize('q, qd', [((0.2, 0.9), (0.0, 0.0)), ((-2.0, -2.4), (2.5, -3.0)),
                                   ((2.9, 1.6), (-3.0, 3.0)), ((-0.6, 0.0), (1.0, 1.0))])
def test_centroids_are_within_a_tenth_of_a_pixel_of_the_truth(setup, q, qd):
    camera, pipeline = setup
    blobs = pipeline.detector.detect(camera.render(q, qd))
    truth = camera.marker_pixels(q)
    for name, px in zip(('base', 'elbow', 'tip'), truth):
        assert math.hypot(blobs[name].u - px[0], blobs[name].v - px[1]) < 0.1, name
        # Coverage-weighted area of a 20 mm disc, about pi (5.7 px)^2 = 103 px.
        assert 70 < blobs[name].area_px < 140


def test_accuracy_across_the_workspace_with_noise_blur_and_lighting():
    # The benchmark's conditions, 300 frames: the goal is RMS <= 0.2 deg at 640x480; measured
    # (docs/vision.md) 0.005-0.010 deg. Pinned at a quarter of the goal.
    for preset in ('rig', 'rig_distorted'):
        r = run_benchmark(frames=300, preset=preset, seed=11)
        assert np.all(r['rms'] <= 0.05 * DEG), (preset, np.degrees(r['rms']))
        assert np.all(r['max'] <= 0.2 * DEG), (preset, np.degrees(r['max']))
        allowed = 0 if preset == 'rig' else 0.05 * r['frames']   # a tilted view clips the rim
        assert r['frames'] - r['accepted'] <= allowed, r['refused']
        assert set(r['refused']) <= {'border', 'occluded'}


def test_identity_is_never_confused_when_the_tip_folds_onto_the_base(setup):
    # With 0.4 m + 0.4 m links the tip passes over the base at elbow = +-pi. Every frame is
    # either measured right or refused with a reason: never a wrong angle.
    camera, pipeline = setup
    measured = refused = 0
    for q1 in np.linspace(-math.pi, math.pi, 13)[:-1]:
        for q2 in np.linspace(2.8, math.pi, 12):
            for sign in (1.0, -1.0):
                q = (q1, sign * q2)
                try:
                    m = pipeline.measure(camera.render(q, (0.5, -0.5)))
                except FrameRejected as exc:
                    assert exc.reason in ('overlap', 'geometry', 'missing', 'base', 'extra',
                                          'occluded')
                    refused += 1
                    continue
                measured += 1
                assert angle_error(m.q[1], q[1]) < 0.1 * DEG
                assert angle_error(m.q[0], q[0]) < 0.1 * DEG
    assert measured > 0 and refused > 0


def test_swapped_marker_colours_are_refused_not_misread(setup):
    camera, pipeline = setup
    swapped = VisionPipeline(pipeline.calibration, pipeline.geometry, DetectorConfig(
        markers=(MarkerSpec('base', 120.0), MarkerSpec('elbow', 0.0), MarkerSpec('tip', 60.0))))
    for q in ((0.3, 1.0), (-1.2, -0.5), (2.0, 1.5)):
        with pytest.raises(FrameRejected, match='link') as info:
            swapped.measure(camera.render(q))
        assert info.value.reason == 'geometry'


def test_missing_extra_and_inconsistent_frames_are_refused_with_reasons(setup):
    camera, pipeline = setup
    q = (math.pi / 2, 0.0)                                    # straight up the image
    tip = camera.marker_pixels(q)[2]
    image = camera.render(q)
    hidden = image.copy()
    hidden[int(tip[1]) - 10:int(tip[1]) + 11, int(tip[0]) - 10:int(tip[0]) + 11] = 60
    with pytest.raises(FrameRejected, match='tip marker not found') as info:
        pipeline.measure(hidden)
    assert info.value.reason == 'missing'
    extra = image.copy()
    extra[420:432, 50:62] = MARKER_COLOURS['elbow']
    with pytest.raises(FrameRejected, match='2 blobs of the elbow') as info:
        pipeline.measure(extra)
    assert info.value.reason == 'extra'
    partly = image.copy()                                    # the right fifth of the tip
    partly[int(tip[1]) - 8:int(tip[1]) + 9, int(tip[0] + 3.4):int(tip[0]) + 9] = 60
    with pytest.raises(FrameRejected, match='tip marker shows') as info:
        pipeline.measure(partly)
    assert info.value.reason == 'occluded'
    # Why: the centroid of what is left moves about a pixel away from the hidden side.
    assert pipeline.detector.detect(partly)['tip'].u < tip[0] - 0.8
    short = VisionPipeline(pipeline.calibration, ArmGeometry((0.4, 0.35)))
    with pytest.raises(FrameRejected, match='link 2 measures .* configured 350.0 mm') as info:
        short.measure(image)
    assert info.value.reason == 'geometry'
    moved = VisionPipeline(pipeline.calibration, ArmGeometry(ARM.lengths, base_xy=(0.05, 0.0)))
    with pytest.raises(FrameRejected, match='base marker') as info:
        moved.measure(image)
    assert info.value.reason == 'base'
    with pytest.raises(FrameRejected, match='calibration is for 640x480') as info:
        pipeline.measure(np.ascontiguousarray(image[:, :600]))
    assert info.value.reason == 'size'
    with pytest.raises(FrameRejected, match='mono8'):
        pipeline.measure(image[..., 0].copy())


def test_marker_hues_too_close_are_refused():
    with pytest.raises(VisionError, match='confused'):
        DetectorConfig(markers=(MarkerSpec('a', 0.0), MarkerSpec('b', 170.0)))


# --- angles --------------------------------------------------------------------------------

@pytest.mark.parametrize('a, wrapped', [(math.pi, math.pi), (-math.pi, math.pi),
                                        (3 * math.pi / 2, -math.pi / 2), (0.1, 0.1),
                                        (-7.0, -7.0 + 2 * math.pi)])
def test_wrap_angle_to_minus_pi_exclusive_pi_inclusive(a, wrapped):
    assert wrap_angle(a) == pytest.approx(wrapped, abs=1e-12)
    assert wrap_angle(np.array([a]))[0] == pytest.approx(wrapped, abs=1e-12)


def test_arm_angles_invert_the_forward_kinematics():
    rng = np.random.default_rng(4)
    geometry = ArmGeometry(ARM.lengths)
    for _ in range(200):
        q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-3.0, 3.0)])
        t1, t2 = q[0], q[0] + q[1]
        e = 0.4 * np.array([math.cos(t1), math.sin(t1)])
        tip = e + 0.4 * np.array([math.cos(t2), math.sin(t2)])
        a = arm_angles(np.array([[0.0, 0.0], e, tip]), geometry)
        assert angle_error(a.q[0], q[0]) < 1e-12 and angle_error(a.q[1], q[1]) < 1e-12
        assert -math.pi < a.q[1] <= math.pi


def test_rate_estimator_follows_a_rate_across_the_wrap_and_restarts_after_a_gap():
    est = RateEstimator(cutoff_hz=20.0, max_gap_s=0.1)
    rng = np.random.default_rng(0)
    rates = []
    for k in range(240):                                     # 2 s at 120 Hz through +-pi
        t = k / 120.0
        angle = wrap_angle(2.5 + 3.0 * t + rng.normal(0.0, math.radians(0.01)))
        rates.append(est.update(t, angle))
    assert rates[0] is None
    # 0.01 deg of angle noise differentiated at 120 Hz: about 0.02 rad/s of rate noise.
    assert np.mean(rates[20:]) == pytest.approx(3.0, abs=0.01)
    assert np.all(np.abs(np.array(rates[20:]) - 3.0) < 0.1)
    assert est.update(3.0, 0.0) is None                      # 1 s gap: restart
    assert est.update(3.0 + 1 / 120, 0.01) == pytest.approx(1.2)


# --- calibration -----------------------------------------------------------------------------

def test_calibration_from_a_rendered_target_maps_the_workspace_to_a_tenth_of_a_mm(setup):
    camera, pipeline = setup
    calib = pipeline.calibration
    assert calib.reprojection_error_px < 0.05
    rng = np.random.default_rng(2)
    r = 0.8 * np.sqrt(rng.uniform(0, 1, 500))
    a = rng.uniform(-math.pi, math.pi, 500)
    truth = np.column_stack([r * np.cos(a), r * np.sin(a)])
    err = np.linalg.norm(calib.pixel_to_plane(camera.project(truth)) - truth, axis=1)
    assert err.max() < 2e-4
    np.testing.assert_allclose(calib.plane_to_pixel(calib.pixel_to_plane(camera.project(
        truth))), camera.project(truth), atol=1e-6)


def test_calibration_yaml_round_trip_is_a_node_parameter_file(tmp_path, setup):
    calib = setup[1].calibration
    path = tmp_path / 'calibration.yaml'
    write_calibration(path, calib, 'test')
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == ['fmtej_vision'] and list(doc['fmtej_vision']) == ['ros__parameters']
    back = read_calibration(path)
    np.testing.assert_allclose(back.homography, calib.homography, rtol=1e-12)
    np.testing.assert_allclose(back.distortion, calib.distortion)
    assert (back.width, back.height) == (640, 480)
    px = np.array([[10.0, 20.0], [600.0, 400.0]])
    np.testing.assert_allclose(back.pixel_to_plane(px), calib.pixel_to_plane(px), atol=1e-12)


def test_calibrate_cli_writes_the_file_and_prints_the_error(tmp_path, capsys):
    out = tmp_path / 'c.yaml'
    assert calibrate_sim_main(['--camera-preset', 'rig_distorted', '-o', str(out)]) == 0
    text = capsys.readouterr().out
    rms = float(text.split('reprojection error: RMS ')[1].split(' px')[0])
    assert rms < 0.05
    mm = float(text.split('reachable disc (0.8 m): RMS ')[1].split(' mm')[0])
    assert mm < 0.2
    assert read_calibration(out).undistorts


def test_calibrate_from_an_image_file_is_the_rendered_frames_calibration(tmp_path, capsys):
    # The rig's command (an image file, the lens's K and D) and the simulator's (the rendered
    # frame) run the same steps: the same homography from the same frame.
    frame, sim, real = tmp_path / 'frame.png', tmp_path / 'sim.yaml', tmp_path / 'real.yaml'
    assert calibrate_sim_main(['--camera-preset', 'rig_distorted', '--save-image', str(frame),
                               '-o', str(sim)]) == 0
    camera = simulated_setup('rig_distorted')[0]
    assert calibrate_main(['--image', str(frame), '-o', str(real), '--camera-matrix',
                           ' '.join(map(str, np.ravel(camera.K))), '--distortion',
                           ' '.join(map(str, np.ravel(camera.D)))]) == 0
    np.testing.assert_allclose(read_calibration(real).homography,
                               read_calibration(sim).homography, rtol=1e-9)


@pytest.mark.parametrize('main', ['image', 'sim'])
@pytest.mark.parametrize('hue', ['500', '-1', '180', 'red'])
def test_calibrate_cli_refuses_a_hue_outside_opencv_range_in_one_line(tmp_path, capsys, hue,
                                                                      main):
    out = tmp_path / 'c.yaml'
    with pytest.raises(SystemExit) as exit_:
        if main == 'image':
            calibrate_main(['--image', str(tmp_path / 'x.png'), '--hue', hue, '-o', str(out)])
        else:
            calibrate_sim_main(['--hue', hue, '-o', str(out)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert '--hue' in err and 'Traceback' not in err, err
    assert not out.exists()


def test_config_yaml_homography_is_the_rig_camera(setup):
    doc = yaml.safe_load((REPO / 'ros2_ws/src/fmtej_vision/config/fmtej_vision.yaml')
                         .read_text())
    params = doc['fmtej_vision']['ros__parameters']
    calib = Calibration(params['homography'])
    cam = Camera(camera_params('rig'), ARM)
    xy = np.array([[0.0, 0.0], [0.5, -0.3], [-0.7, 0.6]])
    np.testing.assert_allclose(calib.pixel_to_plane(cam.project(xy)), xy, atol=1e-12)


def test_bad_reference_sets_are_refused():
    pts = np.array(DEFAULT_TARGET)
    with pytest.raises(CalibrationError, match='>= 4'):
        fit_calibration(pts[:3] * 100, pts[:3])
    line = np.column_stack([np.linspace(0, 1, 5), np.zeros(5)])
    with pytest.raises(CalibrationError, match='line'):
        fit_calibration(line * 100, line)
    # A square with its centre: its symmetries fit as well as the truth.
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], float)
    with pytest.raises(CalibrationError, match='asymmetric'):
        match_references(square * 200 + 50, square)
    with pytest.raises(CalibrationError, match='found 5'):
        match_references(square, pts)


# --- image messages --------------------------------------------------------------------------

def test_image_fields_round_trip_and_rgb_and_padded_rows():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (6, 5, 3), dtype=np.uint8)
    f = array_to_fields(frame)
    np.testing.assert_array_equal(image_to_array(f['encoding'], f['height'], f['width'],
                                                 f['step'], array.array('B', f['data'])), frame)
    rgb = frame[..., ::-1].tobytes()
    np.testing.assert_array_equal(image_to_array('rgb8', 6, 5, 15, rgb), frame)
    padded = np.zeros((6, 16), np.uint8)
    padded[:, :15] = frame.reshape(6, 15)
    np.testing.assert_array_equal(image_to_array('bgr8', 6, 5, 16, padded.tobytes()), frame)
    mono = image_to_array('mono8', 6, 5, 5, frame[..., 0].tobytes())
    np.testing.assert_array_equal(mono, frame[..., 0])


@pytest.mark.parametrize('fields, words', [
    (('16UC1', 4, 4, 8, bytes(32)), 'not supported'),
    (('bgr8', 0, 0, 0, b''), 'empty'),
    (('bgr8', 4, 4, 12, b''), 'empty'),
    (('bgr8', 4, 4, 12, bytes(47)), 'truncated'),
    (('bgr8', 4, 4, 12, bytes(49)), 'too long'),
    (('bgr8', 4, 4, 10, bytes(40)), 'step'),
])
def test_bad_image_messages_say_what_is_wrong(fields, words):
    with pytest.raises(ImageFormatError, match=words):
        image_to_array(*fields)


def test_detector_refuses_to_run_on_a_non_colour_array():
    with pytest.raises(FrameRejected, match='bgr8'):
        MarkerDetector().detect(np.zeros((10, 10), np.uint8))


# --- robustness ------------------------------------------------------------------------------

@settings(max_examples=150, deadline=None)
@given(encoding=st.sampled_from(['bgr8', 'rgb8', 'mono8', 'bgra8', 'yuv422', '']),
       height=st.integers(-2, 40), width=st.integers(-2, 40), step=st.integers(-2, 200),
       data=st.binary(max_size=3000))
def test_any_image_fields_give_an_array_or_a_clear_error(encoding, height, width, step, data):
    try:
        frame = image_to_array(encoding, height, width, step, data)
    except ImageFormatError as exc:
        assert str(exc)
        return
    assert frame.shape[:2] == (height, width) and frame.dtype == np.uint8


@settings(max_examples=60, deadline=None)
@given(h=st.integers(1, 120), w=st.integers(1, 160), seed=st.integers(0, 2 ** 16),
       blobs=st.integers(0, 6))
def test_random_frames_are_measured_consistently_or_refused(h, w, seed, blobs):
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 256, (h, w, 3), dtype=np.uint8) // rng.integers(1, 8)
    colours = list(MARKER_COLOURS.values())
    for _ in range(blobs):
        u, v = rng.integers(0, w), rng.integers(0, h)
        frame[v:v + 6, u:u + 6] = colours[rng.integers(0, 3)]
    pipeline = VisionPipeline(Calibration(np.diag([0.01, 0.01, 1.0])), ArmGeometry(ARM.lengths))
    try:
        m = pipeline.measure(frame)
    except FrameRejected as exc:
        assert exc.reason and str(exc)
        return
    # Anything accepted satisfies the geometry it was checked against.
    assert np.all(np.abs(np.array(m.measured_lengths) - 0.4) <= 0.01)


@pytest.mark.parametrize('changes', [{}, {'yaw_rad': 0.4, 'pitch_rad': 0.05, 'roll_rad': -0.04,
                                          'x_m': 0.3, 'y_m': -0.1}])
def test_the_camera_pose_from_the_calibration_is_where_the_camera_is(changes):
    """The camera's frame for TF (fmtej_base -> camera): from the fitted homography and K,
    the simulated camera's centre to a millimetre and its axes to a milliradian."""
    from fmtej_sim.camera import _rotation
    from fmtej_vision.calibration import camera_pose, quaternion_from_matrix
    camera, pipeline = simulated_setup('rig', **changes)
    p = camera.params
    R, centre = camera_pose(pipeline.calibration)
    np.testing.assert_allclose(centre, [p.x_m, p.y_m, p.height_m], atol=1e-3)
    truth = _rotation(p.yaw_rad, p.pitch_rad, p.roll_rad)          # camera -> plane
    angle = math.acos(min(1.0, (np.trace(R.T @ truth) - 1.0) / 2.0))
    assert angle < 1e-3, angle
    x, y, z, w = quaternion_from_matrix(R)
    assert abs(x * x + y * y + z * z + w * w - 1.0) < 1e-9
    # The quaternion rotates as R does.
    v = np.array([0.3, -0.2, 0.9])
    qv = np.array([x, y, z])
    rotated = v + 2.0 * np.cross(qv, np.cross(qv, v) + w * v)
    np.testing.assert_allclose(rotated, R @ v, atol=1e-9)
    with pytest.raises(CalibrationError, match='camera matrix'):
        camera_pose(Calibration(pipeline.calibration.homography))
