<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fmtej_vision</name>
  <version>0.1.0</version>
  <description>
    Vision for fmtej: ROS-free marker detection, planar calibration (pixels to metres) and
    link-angle estimation, and the vision node (camera image to joint angles). Images are
    converted with numpy (no cv_bridge).
  </description>
  <maintainer email="replace-with-your-lab@fmtej.invalid">fmtej maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- the camera's frame on /tf_static -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>fmtej_controller</exec_depend>
  <!-- Nothing of fmtej_sim: the benchmark and the calibration of a rendered frame live
       there (fmtej-bench-vision, fmtej-calibrate-sim), so the rig's vision needs no
       simulator. -->

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-opencv</exec_depend>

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
