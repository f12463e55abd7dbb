# Parameters of the fmtej_controller node (the node arrives with issue #4), keyed by node name.
# Load with:  --ros-args --params-file <share>/fmtej_controller/config/fmtej_controller.yaml
#
# Gains: the paper's Table 4 (rig), fuzzy MTEJ with integrator: kP 40, kI 350, kD 70.
# (The fixed-integrator variants use kI 100 and 250; plain MTEJ has no integrator.)
# Sensitivity thresholds of eq. (10): the paper prints "3 m and 30 m/s"; the millimetre reading
# (0.003 m, 0.03 m/s) is the one that makes kt a real switch (see docs and the paper notes).
fmtej_controller:
  ros__parameters:
    kp: 40.0                # task-space proportional gain kP, N/m
    kd: 70.0                # task-space derivative gain kD, N s/m
    ki: 350.0               # task-space integral gain kI, N/(m s)
    control_rate_hz: 1000.0 # control timer rate, Hz (1 ms control period)
    e_max_m: 0.003          # e_max of eq. (10), m
    de_max_mps: 0.03        # e'_max of eq. (10), m/s
    torque_limit_nm: 0.5    # shoulder torque saturation, +-N m

# The Faulhaber drive node (issue #6, docs/drive.md): a lifecycle node; configure and activate
# it (ChangeState service) before it moves the motor. Motor figures: the 2342L012 values of the
# issue (not yet checked against the data sheet); replace them with the sheet's.
fmtej_drive:
  ros__parameters:
    port: /dev/ttyUSB0          # device path or pyserial URL
    baud: 115200                # the drive's BAUD setting, 8N1
    rate_hz: 100.0              # drive cycle; ~180 Hz is the most 115200 baud gave (bench)
    reply_timeout_s: 0.05       # one retry after it, then the node faults
    command_timeout_s: 0.1      # no effort command this long: zero output
    torque_strategy: voltage    # or velocity_saturation
    encoder_counts: 2048        # IE2-512, x4
    joint_offset_rad: 0.0       # joint angle at encoder position 0 (power-up / homing)
    gear_ratio: 14.0
    gear_efficiency: 0.8
    torque_constant_nm_per_a: 0.0134
    back_emf_v_per_rpm: 0.0014
    resistance_ohm: 1.9
    supply_voltage_v: 12.0
    torque_limit_nm: 0.5
    peak_current_a: 3.5         # LPC
    continuous_current_a: 1.3   # LCC
