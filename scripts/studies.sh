#!/usr/bin/env bash
# Re-runs every fmtej-experiment study quoted in docs/control-laws.md and docs/plant.md and
# prints its per-controller lines (steady-state error, RMS, overshoot, torque quality,
# min |Ja~|). The studies of the paper's open readings, the integration and the damping run
# on the ideal loop (measure, compute, act at each tick), as the paper's simulation does;
# `loop` is the study of the rig's loop.
#
#   bash scripts/studies.sh [ambiguities|readings|integration|damping|camera|drive|loop|
#                            performance|all]
#   (default: all)
#
# Bootstraps like scripts/main.sh; results go to results/studies/<name>/. `camera` (docs/
# vision.md) runs the ROS graph through the camera and the vision node (fmtej-graph --vision)
# on case 1, at 30 and 120 fps with 0 and 30 ms latency, and against the true elbow; about
# 4 minutes. `drive` (docs/drive.md) is fmtej-study-drive: case 2 in lockstep through the
# emulated serial drive against the plant read directly, with and without a reading-to-command
# delay and a GN older than POS; about 9 minutes (the serial line runs in real time). `loop`
# (docs/delay-margins.md, docs/control-laws.md) is fmtej-study-loop: the delay margins of each
# law on both arms, fmtej_rig's ablation and its figures against issue #12's bounds over 8
# seeds, written to docs/delay-margins.md and docs/figures/margins_*.png; about 10 minutes on
# two cores. `performance` (docs/performance.md) is fmtej-bench-sim, the robustness map of
# fmtej-sweep over the shoulder's Coulomb friction and the camera's latency (docs/sweep/) and
# fmtej-tune's held-out comparison (docs/tune/); a few minutes.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$root"
bash scripts/bootstrap.sh
which=${1:-all}
exec bash scripts/isolate.sh bash -c '
  source scripts/env.sh || exit 1
  which=$1
  run() {  # run NAME ARG...: one experiment, its per-controller lines
    local name=$1; shift
    echo "== fmtej-experiment $*"
    fmtej_run fmtej_sim fmtej-experiment "$@" --out "results/studies/$name" --no-plots \
      | grep -Ev "^(scenario|wrote)"
  }
  t5="--scenario case2 --plant table5 --duration 30"
  if [ "$which" = all ] || [ "$which" = ambiguities ]; then
    run defaults $t5 --controller all
    run emax_metres $t5 --controller all --set controller.e_max=3.0 --set controller.de_max=30.0
    for sp in 0.2 1.0; do
      run spread_$sp $t5 --controller fmtej --set controller.fuzzy.output_spread=$sp
    done
    run l_reading_a $t5 --controller fmtej --set controller.l_reading=a
    run memory_applied $t5 --controller mtej --controller fmtej --set controller.memory_source=applied
    for fc in 0 20; do
      run filter_$fc $t5 --controller mtej --controller fmtej --set controller.filter_cutoff_hz=$fc
    done
  fi
  if [ "$which" = all ] || [ "$which" = readings ]; then
    for lr in a b; do
      run lr_case2_rig_$lr --scenario case2 --loop ideal --controller fmtej \
        --set controller.l_reading=$lr
      run lr_case1_rig_$lr --scenario case1 --loop ideal --controller fmtej \
        --set controller.l_reading=$lr
      run lr_case1_table5_$lr --scenario case1 --plant table5 --controller fmtej \
        --set controller.l_reading=$lr
      for b in 1 -1; do
        run lr_section5_${b}_$lr --scenario section5 --controller fmtej \
          --set controller.l_reading=$lr --set initial_state.branch=$b
      done
    done
  fi
  if [ "$which" = all ] || [ "$which" = integration ]; then
    for s in "1 0" "1 4" "4 4" "32 4" "32 0"; do
      set -- $s
      run substeps_$1_$2 $t5 --controller mtej --controller fmtej --controller mtej_i250 \
        --set plant.substeps=$1 --set plant.event_splits=$2
    done
  fi
  if [ "$which" = all ] || [ "$which" = camera ]; then
    graph() {  # graph NAME ARG...: one fmtej-graph run of case 1 (rig), its metrics line
      local name=$1; shift
      rm -rf "results/studies/$name"
      echo "== fmtej-graph --scenario case1 $*"
      fmtej_run fmtej_sim fmtej-graph --scenario case1 --controller fmtej --loop ideal \
        --out "results/studies/$name" "$@" \
        | grep -E "ss error"
    }
    graph camera_truth --no-lockstep     # the camera rows cannot run in lockstep: alike
    for fps in 30 120; do
      for lat in 0.0 0.03; do
        graph camera_${fps}fps_${lat}s --vision --camera fps=$fps --camera latency_s=$lat \
          --camera exposure_s=0.002
      done
    done
  fi
  if [ "$which" = all ] || [ "$which" = drive ]; then
    echo "== fmtej-study-drive"
    fmtej_run fmtej_sim fmtej-study-drive
  fi
  if [ "$which" = all ] || [ "$which" = loop ]; then
    # The diagnosis of docs/control-laws.md (Through the rig loop), then the study.
    r100="--set plant.shoulder_rate_hz=100 --set plant.elbow_rate_hz=60"
    run loop_tej_100hz --scenario case2 --loop ideal $r100 --controller tej
    run loop_tej_100hz_kd30 --scenario case2 --loop ideal $r100 --controller tej \
      --set controller.kd=30
    for d in 0.001 0.004; do
      run loop_delay_$d --scenario case2 --loop ideal --controller mtej --controller fmtej \
        --set plant.shoulder_latency_s=$d --set plant.elbow_latency_s=$d
    done
    run loop_fmtej_no_memory --scenario case2 --loop ideal --controller fmtej \
      --set controller.use_memory=false --set plant.shoulder_latency_s=0.004 \
      --set plant.elbow_latency_s=0.004
    run loop_rig --scenario case2 --controller all
    echo "== fmtej-study-loop --out docs"
    fmtej_run fmtej_sim fmtej-study-loop --out docs | tail -n 1
  fi
  if [ "$which" = all ] || [ "$which" = performance ]; then
    echo "== fmtej-bench-sim --repeat 3"
    fmtej_run fmtej_sim fmtej-bench-sim --repeat 3
    echo "== fmtej-sweep (docs/sweep): 1000 variations x 2 controllers"
    rm -rf docs/sweep
    # 20 shoulder Coulomb frictions, 0 to 0.06 N m (the static friction of the rig bounds it)
    coulomb="[[0.0000,0.0],[0.0032,0.0],[0.0063,0.0],[0.0095,0.0],[0.0126,0.0],[0.0158,0.0],[0.0189,0.0],[0.0221,0.0],[0.0253,0.0],[0.0284,0.0],[0.0316,0.0],[0.0347,0.0],[0.0379,0.0],[0.0411,0.0],[0.0442,0.0],[0.0474,0.0],[0.0505,0.0],[0.0537,0.0],[0.0568,0.0],[0.0600,0.0]]"
    fmtej_run fmtej_sim fmtej-sweep --scenario case2 --controllers fmtej_rig,fmtej \
      --vary "plant.coulomb=$coulomb" --vary plant.elbow_latency_s=0:0.1:50 --duration 30 \
      --out docs/sweep
    echo "== fmtej-tune (docs/tune)"
    rm -rf docs/tune
    fmtej_run fmtej_sim fmtej-tune --scenario case2 --controller fmtej_rig \
      --vary plant.elbow_latency_s=0:0.1:6 --vary plant.actuation_delay_s=0:0.004:5 \
      --vary "plant.coulomb=[[0.0,0.0],[0.03,0.0],[0.06,0.0]]" \
      --train 16 --held-out 64 --generations 12 --population 12 --duration 30 --out docs/tune
  fi
  if [ "$which" = all ] || [ "$which" = damping ]; then
    for b in 0.0 0.005 0.02; do
      run damping_case2_table5_$b $t5 --controller mtej --controller fmtej --set "plant.viscous=[0.0,$b]"
      run damping_section5_$b --scenario section5 --duration 30 --controller mtej --controller fmtej \
        --set "plant.viscous=[0.0,$b]"
      run damping_case2_rig_$b --scenario case2 --loop ideal --controller mtej \
        --controller fmtej --set "plant.viscous=[0.01,$b]"
    done
  fi
' fmtej-studies "$which"
