<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fmtej_controller</name>
  <version>0.1.0</version>
  <description>
    Fuzzy MTEJ (modified transpose effective Jacobian) control of underactuated planar arms:
    a ROS-free core (planar kinematics and dynamics, effective Jacobian, TEJ / MTEJ / MTEJ with
    integrator / fuzzy MTEJ with integrator, the fuzzy gain tuner, trajectories, filters and
    metrics) and its nodes (the controller node, the Faulhaber drive node).
  </description>
  <maintainer email="replace-with-your-lab@fmtej.invalid">fmtej maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- fmtej/controller_state (fmtej_interfaces/ControllerState) -->
  <exec_depend>fmtej_interfaces</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <!-- scikit-fuzzy (the reference fuzzy implementation) imports scipy and networkx. -->
  <exec_depend>python3-scipy</exec_depend>
  <!-- sympy: only fmtej-derive-dynamics and chains beyond the committed 1-3 links -->
  <exec_depend>python3-sympy</exec_depend>
  <exec_depend>python3-networkx</exec_depend>
  <!-- The Faulhaber drive node talks to the motion controller over a serial line (pyserial). -->
  <exec_depend>python3-serial</exec_depend>
  <!-- The drive node's home file (fmtej_controller.homing). -->
  <exec_depend>python3-yaml</exec_depend>
  <!-- scikit-fuzzy itself has no rosdep key (none in ros/rosdistro rosdep/python.yaml), so it
       cannot be declared here without breaking `rosdep install`: it is installed by pip
       (requirements.txt, docker/Dockerfile: pip install scikit-fuzzy==0.5.0). -->

  <!-- launch/*.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
