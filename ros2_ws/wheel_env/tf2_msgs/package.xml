<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>
    A minimal tf2_msgs for the PyPI-wheel environment only (ros2_ws/wheel_env/README.md): the
    message tf2_msgs/msg/TFMessage, with the upstream text (ros2/geometry2, jazzy) so that its
    type hash is upstream's. No srv, no action.
  </description>
  <maintainer email="replace-with-your-lab@fmtej.invalid">fmtej maintainers</maintainer>
  <!-- The message text is upstream's (ros2/geometry2, BSD-3-Clause). -->
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
