<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fmtej_sim</name>
  <version>0.1.0</version>
  <description>
    Simulated plant for fmtej: a ROS-free n-link planar arm (friction, deadband, saturation,
    backlash, encoder quantisation, noise), a camera renderer, a Faulhaber motion-controller
    emulator, the offline experiment runner (fmtej-experiment) and robustness sweeps; and the
    plant node.
  </description>
  <maintainer email="replace-with-your-lab@fmtej.invalid">fmtej maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- /tf, /tf_static (recorder_node, state_publisher_node). In the wheel environment
       ros2_ws/wheel_env/tf2_msgs builds it (no wheel exists). -->
  <exec_depend>tf2_msgs</exec_depend>
  <!-- progress bars of the long runs (fmtej_sim.progress) -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- rig_emulator/inject_stall -->
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>fmtej_interfaces</exec_depend>
  <exec_depend>fmtej_controller</exec_depend>
  <exec_depend>fmtej_vision</exec_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- Plots of the experiment runner (written with the Agg backend, no display). -->
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- The camera renderer draws the synthetic frames of the arm and its markers. -->
  <exec_depend>python3-opencv</exec_depend>
  <!-- The recorder node writes and fmtej-analyze reads rosbag2 bags with rosbags (PyPI). -->
  <exec_depend>python3-rosbags-pip</exec_depend>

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
