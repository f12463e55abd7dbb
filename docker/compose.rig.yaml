# The rig: camera, vision, Faulhaber drive, controller and recorder on ROS 2 Jazzy, from the
# image of docker/Dockerfile, with the rig launch file fmtej_bringup rig.launch.py.
# The drive comes up configured but NOT active (motor disabled); activate it by hand when the
# arm is clear (README: On the rig). From the repository root:
#
#   FMTEJ_SERIAL=/dev/ttyUSB0 FMTEJ_VIDEO=/dev/video0 docker compose -f docker/compose.rig.yaml up
#
# Host networking, so `ros2 topic`, RViz and `ros2 bag record` on the rig PC see the nodes;
# the serial line and the camera are passed through. Bags go to ./results on the host.
services:
  rig:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: fmtej:jazzy
    network_mode: host
    ipc: host
    devices:
      - ${FMTEJ_SERIAL:-/dev/ttyUSB0}:/dev/fmtej_drive
      - ${FMTEJ_VIDEO:-/dev/video0}:/dev/fmtej_camera
    volumes:
      - ../results:/results
    command: >-
      ros2 launch fmtej_bringup rig.launch.py serial_port:=/dev/fmtej_drive
      camera_source:=/dev/fmtej_camera bag_path:=/results/rig_bag_{time}
