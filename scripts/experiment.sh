#!/usr/bin/env bash
# The offline experiment (no ROS graph): the paper's case 2 with every controller, side by side.
#
#   bash scripts/experiment.sh [EXPERIMENT-ARG...]   e.g.  bash scripts/experiment.sh --plant table5
#
# Bootstraps like the other commands, then runs inside scripts/isolate.sh with scripts/env.sh:
#
#   fmtej-experiment --scenario case2 --controller all --out results/case2 [EXPERIMENT-ARG...]
#
# It leaves results/case2/<controller>/{timeseries.csv,metrics.json,*.png} and
# results/case2/summary.md (later arguments win, e.g. --out).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$root"
bash scripts/bootstrap.sh
exec bash scripts/isolate.sh bash -c '
  source scripts/env.sh || exit 1
  fmtej_run fmtej_sim fmtej-experiment --scenario case2 --controller all --out results/case2 "$@"
' fmtej-experiment "$@"
