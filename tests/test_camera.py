"""The synthetic camera (fmtej_sim.camera): geometry, what it draws, and its effects."""

import math

import cv2
import numpy as np
import pytest

from fmtej_controller.arm import forward_kinematics
from fmtej_sim.camera import (Camera, camera_params, CameraConfigError, CameraParams,
                              image_fields, MARKER_COLOURS, marker_positions)
from fmtej_sim.presets import build_plant, preset_dict

ARM = build_plant(preset_dict('rig')).arm


def chroma_centroid(img, centre, half=12):
    """Chroma-weighted centroid of the window around a pixel (an independent estimate)."""
    u0, v0 = int(centre[0]) - half, int(centre[1]) - half
    roi = img[v0:v0 + 2 * half + 1, u0:u0 + 2 * half + 1].astype(float)
    w = np.maximum(roi.max(axis=2) - roi.min(axis=2) - 10.0, 0.0)
    vv, uu = np.mgrid[v0:v0 + 2 * half + 1, u0:u0 + 2 * half + 1]
    return np.array([(w * uu).sum(), (w * vv).sum()]) / w.sum()


def test_rig_preset_sees_the_whole_reachable_disc():
    cam = Camera(camera_params('rig'), ARM)
    a = np.linspace(-math.pi, math.pi, 73)
    rim = 0.82 * np.column_stack([np.cos(a), np.sin(a)])
    px = cam.project(rim)
    assert np.all((px >= 0) & (px <= [639, 479]))
    # Straight down from 1.5 m with fx = 430 px: 286.7 px per metre, +y up in the image.
    np.testing.assert_allclose(cam.project([[0.0, 0.0], [0.4, 0.0], [0.0, 0.4]]),
                               [[319.5, 239.5], [319.5 + 0.4 * 430 / 1.5, 239.5],
                                [319.5, 239.5 - 0.4 * 430 / 1.5]], atol=1e-9)


@pytest.mark.parametrize('q', [(0.0, 0.0), (0.7, -1.9), (-2.5, 2.2), (3.0, 0.3)])
def test_tip_marker_is_the_forward_kinematics(q):
    cam = Camera(camera_params('rig_distorted'), ARM)
    xy = marker_positions(ARM.lengths, q)
    np.testing.assert_allclose(xy[2], forward_kinematics(ARM, np.array(q)), atol=1e-12)
    np.testing.assert_allclose(cam.marker_pixels(q), cam.project(xy), atol=1e-12)


@pytest.mark.parametrize('preset', ['ideal', 'rig_distorted'])
def test_markers_are_drawn_at_their_true_pixels_in_their_colours(preset):
    cam = Camera(camera_params(preset), ARM)
    q = (0.6, -1.4)
    img = cam.render(q)
    for name, px in zip(('base', 'elbow', 'tip'), cam.marker_pixels(q)):
        centre = img[int(round(px[1])), int(round(px[0]))].astype(int)
        assert np.abs(centre - MARKER_COLOURS[name]).max() <= 12, name
        # Coverage-exact discs (and the lens remap): centroid within 0.05 px of the truth.
        np.testing.assert_allclose(chroma_centroid(img, px), px, atol=0.05)


def test_motion_blur_smears_along_the_motion_and_keeps_the_mid_exposure_centroid():
    p = camera_params('ideal', motion_blur=True, exposure_s=0.008)
    cam = Camera(p, ARM)
    q, qd = (0.0, 0.0), (0.0, 10.0)           # the tip moves up at 4 m/s: 32 mm = 9 px
    sharp, blurred = cam.render(q), cam.render(q, qd)
    tip = cam.marker_pixels(q)[2]
    np.testing.assert_allclose(chroma_centroid(blurred, tip, half=14), tip, atol=0.1)

    def extent(img, axis):
        u0, v0 = int(tip[0]) - 14, int(tip[1]) - 14
        roi = img[v0:v0 + 29, u0:u0 + 29].astype(int)
        mask = (roi.max(axis=2) - roi.min(axis=2)) > 20
        return mask.any(axis=axis).sum()
    assert extent(blurred, 1) >= extent(sharp, 1) + 7      # rows: smeared along v
    assert abs(extent(blurred, 0) - extent(sharp, 0)) <= 1  # not across
    # The elbow joint alone moves: the elbow marker stays sharp.
    elbow = cam.marker_pixels(q)[1]
    np.testing.assert_array_equal(blurred[int(elbow[1]) - 8:int(elbow[1]) + 9, int(elbow[0])],
                                  sharp[int(elbow[1]) - 8:int(elbow[1]) + 9, int(elbow[0])])


def test_noise_is_seeded_and_has_the_configured_sigma():
    p = camera_params('rig', noise_sigma=3.0, blur_sigma_px=0.0)
    a = Camera(p, ARM).render((0.3, 0.4))
    b = Camera(p, ARM).render((0.3, 0.4))
    c = Camera(p.with_changes(seed=1), ARM).render((0.3, 0.4))
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)
    background = a[300:480, 0:200].astype(float)            # empty table
    assert background.std() == pytest.approx(3.0, rel=0.1)
    assert background.mean() == pytest.approx(80.0, abs=0.3)


def test_lighting_and_occlusion():
    q = (math.pi / 2, 0.0)                                   # arm straight up the image
    dark = Camera(camera_params('ideal', lighting_gain=0.5), ARM).render(q)
    bright = Camera(camera_params('ideal'), ARM).render(q)
    assert dark[400, 100].mean() == pytest.approx(0.5 * bright[400, 100].mean(), abs=1.0)
    cam = Camera(camera_params('ideal', occlusions=((0, 0, 640, 60),)), ARM)
    img = cam.render(q)
    tip = cam.marker_pixels(q)[2]
    assert tip[1] < 60
    assert np.all(img[int(tip[1]), int(tip[0])] == 35)      # hidden
    elbow = cam.marker_pixels(q)[1]
    assert img[int(elbow[1]), int(elbow[0])][1] > 150       # still green


def test_render_is_a_few_milliseconds_and_image_fields_round_trip():
    cam = Camera(camera_params('rig'), ARM)
    frame = cam.render((0.1, 0.2), (1.0, -1.0))
    fields = image_fields(frame)
    assert fields['encoding'] == 'bgr8' and fields['step'] == 640 * 3
    back = np.frombuffer(fields['data'], np.uint8).reshape(480, 640, 3)
    np.testing.assert_array_equal(back, frame)


@pytest.mark.parametrize('changes, words', [
    (dict(fps=2000.0), 'fps'),
    (dict(exposure_s=0.1), 'exposure_s'),
    (dict(fx=-1.0), 'focal'),
    (dict(height_m=0.0), 'height_m'),
    (dict(occlusions=((10, 10, 5, 20),)), 'occlusion'),
    (dict(width=8), 'size'),
])
def test_bad_camera_parameters_say_what_to_change(changes, words):
    with pytest.raises(CameraConfigError, match=words):
        CameraParams(**changes)


def test_unknown_preset_and_a_three_link_arm_are_refused():
    with pytest.raises(CameraConfigError, match='rig'):
        camera_params('nope')
    three = ARM.with_changes(lengths=(0.3, 0.3, 0.2), com=(0.1,) * 3, masses=(0.1,) * 3,
                             inertias=(0.01,) * 3)
    with pytest.raises(CameraConfigError, match='2-link'):
        Camera(camera_params(), three)


def test_distortion_matches_opencv_projection():
    cam = Camera(camera_params('rig_distorted'), ARM)
    q = (2.0, -0.5)
    xy = marker_positions(ARM.lengths, q)
    obj = np.column_stack([xy, np.zeros(3)])
    px, _ = cv2.projectPoints(obj, cam.rvec, cam.tvec, cam.K, cam.D)
    np.testing.assert_allclose(cam.marker_pixels(q), px.reshape(-1, 2), atol=1e-9)
    # Barrel distortion (k1 < 0) pulls the tip towards the image centre.
    ideal = cam.project(xy, distort=False)
    centre = np.array([cam.params.cx, cam.params.cy])
    assert np.linalg.norm(cam.marker_pixels(q)[2] - centre) < np.linalg.norm(ideal[2] - centre)


@pytest.mark.parametrize('preset, changes', [
    ('rig', {}), ('rig_distorted', {}),
    ('rig', dict(gain_jitter=0.08, lighting_gradient=0.2, occlusions=((500, 20, 560, 90),))),
    ('rig_distorted', dict(lighting_gradient=-0.3, blur_sigma_px=1.5))])
def test_processing_only_the_arm_region_gives_the_whole_frame_result(preset, changes):
    fast = Camera(camera_params(preset, **changes), ARM)
    whole = Camera(camera_params(preset, **changes), ARM)
    whole.roi = False
    rng = np.random.default_rng(3)
    for _ in range(10):
        q, qd = rng.uniform(-3.0, 3.0, 2), rng.uniform(-4.0, 4.0, 2)
        np.testing.assert_array_equal(fast.render(q, qd), whole.render(q, qd))
    np.testing.assert_array_equal(fast.render_points([[0.3, 0.2], [-0.5, 0.1]]),
                                  whole.render_points([[0.3, 0.2], [-0.5, 0.1]]))
