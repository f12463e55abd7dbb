# fmtej on ROS 2 Jazzy (Ubuntu 24.04), built the way the rig builds it: apt/rosdep packages,
# colcon build, `ros2 run` / `ros2 launch`. (The PyPI-wheel environment of scripts/bootstrap.sh
# is the other way; this image has the full ROS 2 tools, launch and rosbag2 included.)
#
# From the repository root:
#   docker build -f docker/Dockerfile -t fmtej .
#   docker run --rm fmtej ros2 run fmtej_sim fmtej-experiment --scenario case2 \
#       --controller all --out /tmp/results/case2
#   docker run --rm fmtej ros2 launch fmtej_sim fmtej_sim.launch.py bag_path:=/tmp/bag
# or docker compose with docker/compose.sim.yaml (the simulated graph) and
# docker/compose.rig.yaml (the rig: serial line and camera passed through, host network).
# tests/test_packaging.py checks that this installs what the package.xml files declare
# (rosdep) and by pip only what has no rosdep key. No engine has built it here (CI has none).
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# PIP_BREAK_SYSTEM_PACKAGES: rosdep installs the `-pip` keys (python3-rosbags-pip) with pip,
# which Ubuntu 24.04 refuses into the system Python without it (PEP 668).
ENV DEBIAN_FRONTEND=noninteractive \
    MPLBACKEND=Agg \
    PIP_BREAK_SYSTEM_PACKAGES=1
WORKDIR /fmtej_ws

# Only src: ros2_ws/wheel_env (a minimal tf2_msgs for the wheel environment) would shadow the
# full tf2_msgs of the ROS install (ros2_ws/wheel_env/README.md).
COPY ros2_ws/src ./src

# Every dependency declared in the package.xml files (exec, build and test). The ros:jazzy
# image has no pip, which rosdep's pip installer and the line after this one need.
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-pip \
    && rosdep update --rosdistro "$ROS_DISTRO" \
    && rosdep install --from-paths src --ignore-src -y --rosdistro "$ROS_DISTRO" \
    && rm -rf /var/lib/apt/lists/*

# No rosdep key for scikit-fuzzy, nor one tests/test_packaging.py knows of for distributed
# (dask's, for fmtej-sweep --scheduler; it pins its dask), cmaes (fmtej-tune), numba (the
# compiled closed loop, fmtej_sim.batch) and pyarrow (fmtej-sweep's runs.parquet): pip, with
# the same pins as requirements.txt. scikit-fuzzy declares no dependencies of its own (scipy
# and networkx come from rosdep above); distributed brings its own from PyPI (dask, tornado,
# msgpack, ...), cmaes needs numpy only, numba brings llvmlite.
RUN pip3 install --no-cache-dir --break-system-packages scikit-fuzzy==0.5.0 \
    distributed==2026.8.0 cmaes==0.13.1 numba==0.68.1 pyarrow==26.0.1

RUN source "/opt/ros/$ROS_DISTRO/setup.bash" \
    && colcon build --base-paths src --event-handlers console_direct+

# Every command runs with ROS 2 and the workspace sourced.
ENTRYPOINT ["/bin/bash", "-c", "source \"/opt/ros/$ROS_DISTRO/setup.bash\" && source /fmtej_ws/install/setup.bash && exec \"$@\"", "--"]
CMD ["bash"]
