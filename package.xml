<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>metareason_ros</name>
  <version>0.1.0</version>
  <description>Learning when to stop anytime motion planners (OMPL RRT*, PRM*, Lazy PRM*):
    an anytime planner node, a meta-reasoner node, and offline tools to generate profiles,
    train stopping policies and evaluate them.</description>
  <maintainer email="dev@metareason.invalid">metareason_ros developers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- every runtime import of the nodes, the launch file and the CLI, by rosdep key -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>unique_identifier_msgs</exec_depend>
  <exec_depend>metareason_msgs</exec_depend>
  <!-- the robot's pose from TF (tf2_ros's Python listener) and heartbeats to Nav2's lifecycle
       manager; in the PyPI venv, stand-ins of tf2_msgs and bond built by scripts/build_msgs.py -->
  <exec_depend>tf2_ros_py</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>bond</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ompl</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-pyarrow</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
