<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nav2_msgs</name>
  <version>0.0.1</version>
  <description>Stand-in for ROS 2 Jazzy's nav2_msgs (ros-navigation/navigation2, jazzy branch)
    with only the ComputePathToPose and ComputePathThroughPoses actions and the IsPathValid
    service (the same definitions), built into a PyPI venv by metareason_ros's
    scripts/build_msgs.py where no nav2_msgs is installed. Not the full package.</description>
  <maintainer email="dev@metareason.invalid">metareason_ros developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>action_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
