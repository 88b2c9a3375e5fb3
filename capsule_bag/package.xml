<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>capsule_bag</name>
  <version>0.1.0</version>
  <description>Recording, replay and offline loading of capsule runs as rosbag2-compatible MCAP files (no model import).</description>
  <maintainer email="capsule-suite@example.com">Capsule suite team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>capsule_graph</exec_depend>
  <exec_depend>capsule_params</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>capsule_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>  <!-- mcap: no rosdep key of its own; this pip key requires mcap -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>  <!-- rosbags: a pip key -->
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
