# Parameters of the vision node (fmtej_vision.vision_node), keyed by node name.
# Load with:  --ros-args --params-file <share>/fmtej_vision/config/fmtej_vision.yaml
# A calibration written by fmtej-calibrate is a second --params-file (it sets homography,
# camera_matrix, distortion, image_width, image_height and overrides the values below).
fmtej_vision:
  ros__parameters:
    link_lengths_m: [0.4, 0.4]          # rig: both links 0.4 m (paper section 4), m
    base_xy_m: [0.0, 0.0]               # base marker = shoulder axis = work-plane origin, m
    # Calibration of the simulated rig camera (fmtej_sim.camera preset 'rig': 1.5 m over the
    # base, fx = fy = 430 px, 640x480, ideal lens): undistorted pixel -> work plane (m).
    homography: [0.0034883720930232558, 0.0, -1.1145348837209303,
                 0.0, -0.0034883720930232558, 0.8354651162790697, 0.0, 0.0, 1.0]
    camera_matrix: [430.0, 0.0, 319.5, 0.0, 430.0, 239.5, 0.0, 0.0, 1.0]
    distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
    image_width: 640
    image_height: 480
    use_camera_info: false              # true: K and D from camera/camera_info
    # Markers (OpenCV hue 0..179) and detection thresholds.
    marker_hues: [120.0, 60.0, 0.0]     # base blue, elbow green, tip red
    hue_tolerance: 12.0
    saturation_min: 90.0
    value_min: 50.0
    min_area_px: 12.0
    max_area_px: 800.0
    chroma_floor: 12.0
    coarse_step: 3
    # Geometry checks: a frame that fails one is refused, not repaired.
    length_tolerance_m: 0.01
    base_tolerance_m: 0.015
    min_separation_m: 0.05
    marker_radius_m: 0.02               # marker discs, m
    min_area_fraction: 0.8              # less of a disc visible: partly hidden, refused
    # Output.
    velocity_cutoff_hz: 20.0
    max_gap_s: 0.2
    elbow_joint_name: elbow
    shoulder_joint_name: shoulder_vision   # not 'shoulder': that is the encoder's
    frame_id: fmtej_base
    publish_debug_image: false
    reliable_images: false              # true only for a reliable camera (fmtej-graph sets it)
    diagnostics_period_s: 1.0
