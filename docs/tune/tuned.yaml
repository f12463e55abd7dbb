# fmtej-tune: fmtej_rig, tuned on case2 (see tune.md)
fmtej_controller:
  ros__parameters:
    controller: fmtej_rig
    kp: 101.88664426559691
    kd: 86.83858543444173
    ki: 703.7628192434535
    e_max_m: 0.006284292123590419
    de_max_mps: 0.021978627284763644
