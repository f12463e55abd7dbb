# Parameters of the fmtej_controller node, keyed by node name. Load with:
#   --ros-args --params-file <share>/fmtej_controller/config/fmtej_controller.yaml
#
# Controller: fmtej_rig, the fuzzy MTEJ with integrator configured for the rig's loop of sampled,
# delayed sensors (an observer predicts the state to the instant the command acts, the damping
# is discretised for the 100 Hz drive cycle, a rest band stops the hunting against stiction;
# docs/control-laws.md, 'Through the rig's loop', and docs/delay-margins.md). The paper's
# literal law is `fmtej`: through the rig's loop it chatters between the torque limits.
# What is not set here is the code's default, written once: the gains and thresholds are the
# chosen law's (fmtej_controller.laws.LawConfig and its presets: the paper's Table 4 for the
# rig, kP 40, kD 70, kI 350 for the fuzzy MTEJ, 100 and 250 for the fixed integrators; e_max
# 0.003 m and e'_max 0.03 m/s, the millimetre reading of the paper's "3 m and 30 m/s",
# docs/control-laws.md), the arm model is the rig's URDF (fmtej_controller.rig), and the
# drive's motor is fmtej_controller.faulhaber.MotorModel. Set any of them here to override:
#   kp, kd, ki (task-space gains: N/m, N s/m, N/(m s)), e_max_m, de_max_mps, torque_limit_nm,
#   ja_min_m, fuzzy_L_m, fuzzy_L1_rate_mps, fuzzy_L2_rate_mps, fuzzy_L1_accel_mps2,
#   fuzzy_L2_accel_mps2 (the fuzzy sets' breakpoints, reading 'b' by default),
#   filter_cutoff_hz, link_lengths_m, link_com_m, link_masses_kg, link_inertias_kgm2
# (`ros2 param describe` lists every parameter with its unit and range).
fmtej_controller:
  ros__parameters:
    controller: fmtej_rig     # open_loop, tej, mtej, mtej_i100, mtej_i250, fmtej or fmtej_rig
    trajectory: case2         # case1 (tracking), case2 (point to point) or section5
    control_rate_hz: 1000.0   # control timer rate, Hz (1 ms control period)
    observer_horizon_s: -1.0  # fmtej_rig's prediction horizon, s (< 0: its own 1.5 ms); set the
                              # rig's measured sample-to-torque delay (docs/rig.md, step 6)
    stale_timeout_s: 0.05     # older measurements command zero torque, s
# The Faulhaber drive node (docs/drive.md): the motor and gearhead are MotorModel's defaults
# (the 2342L012 with its 14:1 gearhead; the figures are assumptions argued in docs/drive.md):
#   torque_constant_nm_per_a, back_emf_v_per_rpm, resistance_ohm, gear_ratio, gear_efficiency,
#   supply_voltage_v, voltage_full_scale, torque_limit_nm, peak_current_a,
#   continuous_current_a, encoder_counts, saturation_speed_rpm.
fmtej_drive:
  ros__parameters:
    port: /dev/ttyUSB0          # device path or pyserial URL
    baud: 115200                # the drive's BAUD setting, 8N1
    rate_hz: 100.0              # drive cycle; ~180 Hz is the most 115200 baud gave (bench)
    reply_timeout_s: 0.05       # one retry after it, then the node faults
    command_timeout_s: 0.1      # no effort command this long: zero output
    torque_strategy: voltage    # or velocity_saturation
    joint_offset_rad: 0.0       # joint angle at encoder position 0 (power-up / homing)
