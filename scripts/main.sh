#!/usr/bin/env bash
# THE main job: the simulated ROS 2 closed loop of the paper's case 2 with the fuzzy MTEJ as the
# rig runs it (fmtej_rig, through the rig's loop of sampled, delayed sensors; docs/control-laws.md),
# recorded to a bag and analysed.
#
#   bash scripts/main.sh [GRAPH-ARG...]   e.g.  bash scripts/main.sh --scenario case1 --plant table5
#
# Bootstraps (.venv from requirements.txt, colcon build of ros2_ws; fast when current), then
# runs the installed `fmtej-graph` console script of fmtej_sim inside scripts/isolate.sh with
# scripts/env.sh sourced, from the repository root:
#
#   fmtej-graph --scenario case2 --controller fmtej_rig --tf [GRAPH-ARG...]
#
# which starts plant_node (sim time), controller_node and recorder_node as processes (and, for
# --tf, joint_state_merger and state_publisher_node: the bag then has the arm's /tf and
# fmtej/controller_state for RViz, Foxglove and PlotJuggler), runs the scenario's duration, and
# leaves results/graph/<scenario>-<controller>-<date-time>/ with the
# bag (MCAP), params.yaml, the node logs and analysis/bag/{timeseries.csv,metrics.json,*.png}.
# Later arguments win (--scenario, --controller, --plant, --duration, --out, ...).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$root"
bash scripts/bootstrap.sh
exec bash scripts/isolate.sh bash -c '
  source scripts/env.sh || exit 1
  fmtej_run fmtej_sim fmtej-graph --scenario case2 --controller fmtej_rig --tf "$@"
' fmtej-main "$@"
