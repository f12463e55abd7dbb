# fmtej-tune: fmtej_rig, tuned on case2 (see tune.md)
fmtej_controller:
  ros__parameters:
    controller: fmtej_rig
    kp: 146.65668302648155
    kd: 115.42430727567177
    ki: 426.2532999668506
    e_max_m: 0.008748207872536272
    de_max_mps: 0.023581463782576022
    fuzzy_L_m: 0.0004920317318978977
    fuzzy_L1_rate_mps: 0.0028668981231822588
    fuzzy_L2_rate_mps: 0.008012339006630786
    fuzzy_L1_accel_mps2: 0.06939664451506093
    fuzzy_L2_accel_mps2: 0.28672658235977266
