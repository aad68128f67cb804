<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>map_msgs</name>
  <version>0.0.1</version>
  <description>Stand-in for ROS 2 Jazzy's map_msgs (ros-planning/navigation_msgs) with only its
    OccupancyGridUpdate message (the same definition), built into a PyPI venv by metareason_ros's
    scripts/build_msgs.py where no map_msgs is installed. Not the full package: no
    PointCloud2Update, ProjectedMap*, GetMapROI, SaveMap or the other services.</description>
  <maintainer email="dev@metareason.invalid">metareason_ros developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
