# shellcheck shell=bash
# Source this file (do not run it) to get the environment the fmtej commands run in:
#
#   source scripts/env.sh        (after `bash scripts/bootstrap.sh`)
#
# - activates .venv (the pinned ROS 2 Jazzy wheels, numpy, scikit-fuzzy, pytest, colcon, ...);
# - exports AMENT_PREFIX_PATH=$VIRTUAL_ENV, where the wheels keep their ament index, and then
#   sources ros2_ws/install/setup.bash, which prepends the fmtej packages (and the wheel
#   environment's own tf2_msgs, ros2_ws/wheel_env) to it and to PYTHONPATH: setup.bash only
#   prepends, so the venv stays on AMENT_PREFIX_PATH behind them;
# - keeps ROS discovery on this machine: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, and
#   ROS_LOCALHOST_ONLY / ROS_STATIC_PEERS unset (scripts/isolate.sh adds a private network
#   namespace where it can);
# - MPLBACKEND=Agg: plots are written to files, no display is needed;
# - defines `fmtej_run PKG EXE [ARG...]`, which does what `ros2 run PKG EXE` does (there is no
#   ros2cli wheel): runs <prefix>/lib/PKG/EXE from the first AMENT_PREFIX_PATH entry that has it.
#
# Returns non-zero (without exiting your shell) when the workspace has not been bootstrapped.

_fmtej_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)
if [ ! -x "$_fmtej_root/.venv/bin/python" ] || [ ! -f "$_fmtej_root/ros2_ws/install/setup.bash" ]
then
  echo "env.sh: $_fmtej_root is not set up yet: run 'bash scripts/bootstrap.sh' first" >&2
  unset _fmtej_root
  return 1 2>/dev/null || exit 1
fi

# The activate and colcon setup scripts read unset variables; tolerate a caller's `set -u`.
case $- in *u*) _fmtej_nounset=1; set +u ;; *) _fmtej_nounset= ;; esac

# shellcheck disable=SC1091
source "$_fmtej_root/.venv/bin/activate"
export AMENT_PREFIX_PATH=$VIRTUAL_ENV
unset COLCON_PREFIX_PATH
# shellcheck disable=SC1091
source "$_fmtej_root/ros2_ws/install/setup.bash"

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS
export MPLBACKEND=Agg
export FMTEJ_ROOT=$_fmtej_root

fmtej_run() {
  if [ $# -lt 2 ]; then
    echo 'usage: fmtej_run PKG EXE [ARG...]' >&2
    return 2
  fi
  local pkg=$1 exe=$2 prefix
  shift 2
  local IFS=:
  for prefix in $AMENT_PREFIX_PATH; do
    if [ -x "$prefix/lib/$pkg/$exe" ]; then
      "$prefix/lib/$pkg/$exe" "$@"
      return
    fi
  done
  echo "fmtej_run: no executable '$exe' in package '$pkg' (searched AMENT_PREFIX_PATH)" >&2
  return 1
}

[ -n "$_fmtej_nounset" ] && set -u
unset _fmtej_root _fmtej_nounset
