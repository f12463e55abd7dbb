<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fmtej_bringup</name>
  <version>0.1.0</version>
  <description>
    The launch files that start nodes of several fmtej packages together: the rig (camera,
    vision, drive, controller, recorder). It holds no code, and no package depends on it, so
    the node packages' dependencies point one way (docs/architecture.md).
  </description>
  <maintainer email="replace-with-your-lab@fmtej.invalid">fmtej maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>fmtej_controller</exec_depend>
  <exec_depend>fmtej_vision</exec_depend>
  <exec_depend>fmtej_sim</exec_depend>
  <!-- The arm's TF on the rig. RViz (rviz2, for rviz/fmtej.rviz) is the user's to install
       on the PC with a screen, not a dependency of the rig's image. -->
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
