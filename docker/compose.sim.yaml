# The simulated closed loop on ROS 2 Jazzy (the image of docker/Dockerfile): plant in sim
# time, controller and recorder, the launch file fmtej_sim.launch.py. From the repository root:
#
#   docker compose -f docker/compose.sim.yaml up --build
#
# The bag lands in ./results/docker_sim_bag on the host (the folder must not exist yet).
# The network stays inside the container's own network (no host networking): nothing here
# talks to other machines.
services:
  sim:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: fmtej:jazzy
    environment:
      ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    volumes:
      - ../results:/results
    command: >-
      ros2 launch fmtej_sim fmtej_sim.launch.py preset:=table5 controller:=fmtej
      trajectory:=case2 bag_path:=/results/docker_sim_bag
