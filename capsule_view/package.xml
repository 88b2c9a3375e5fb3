<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>capsule_view</name>
  <version>0.1.0</version>
  <description>Live and recorded view of a capsule run in Foxglove: a WebSocket server (foxglove-sdk) with a 3D scene of capsule, magnet, springs, folds and forces, and plots.</description>
  <maintainer email="capsule-suite@example.com">Capsule suite team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>capsule_graph</exec_depend>
  <exec_depend>capsule_params</exec_depend>  <!-- the one-line option parser (capsule_params.cli) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>capsule_msgs</exec_depend>
  <exec_depend>capsule_model</exec_depend>  <!-- fold shapes and presets -->
  <exec_depend>capsule_bag</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- foxglove-sdk (import foxglove): no rosdep key; README "In your own ROS 2 workspace" -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
