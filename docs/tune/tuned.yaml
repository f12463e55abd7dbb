# fmtej-tune: fmtej_rig, tuned on case2 (see tune.md)
fmtej_controller:
  ros__parameters:
    controller: fmtej_rig
    kp: 66.41130898698046
    kd: 74.52378567563117
    ki: 1314.7788396948793
    e_max_m: 0.003127036461049273
    de_max_mps: 0.018918217611203183
