# One controller tick: the entries of fmtej/state as named fields, in the order of
# fmtej_controller.controller_settings.STATE_NAMES (NaN where the tick had no law step or the
# law has no such term). The law's internals are fmtej_controller.laws.INTERNAL_NAMES, lower-cased
# where the name is not a valid ROS field name (D1 -> d1, D2 -> d2, kI_eff -> ki_eff,
# kD_eff -> kd_eff).

std_msgs/Header header

float64 tau_cmd       # N m: the command sent
float64 y_des         # m: the reference
float64 y             # m: the end-effector
float64 step_time     # s: node time of the step
float64 commanded     # 1 when this tick sent a command, else 0
float64 tick          # the lockstep tick answered, -1 without lockstep

# The law's internals (first task coordinate).
float64 e             # m: task error
float64 de            # m/s: task error rate e'
float64 dde           # m/s^2: filtered task error acceleration e''
float64 d1            # 1: fuzzy output Delta1 (D1), kI~ = (0.5 + D1) kI
float64 d2            # 1: fuzzy output Delta2 (D2), kD~ = (1 + D2) kD
float64 ki_eff        # N/(m s): effective integral gain kI~ (kI_eff)
float64 kd_eff        # N s/m: effective derivative gain kD~ (kD_eff)
float64 kt            # 1: soft-switch gain of the tau^ memory term
float64 tau_hat       # N: task-space force tau^
float64 integral      # m s: integral of the task error
float64 integral_cmd  # N: integral term of the task force
float64 ja_eff        # m: det Ja~, the effective Jacobian
