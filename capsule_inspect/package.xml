<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>capsule_inspect</name>
  <version>0.1.0</version>
  <description>ros2cli-like inspection of a running suite without ros2cli: topic, node, param, service and lifecycle commands, and a YAML/dict converter for any installed message type.</description>
  <maintainer email="capsule-suite@example.com">Capsule suite team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>capsule_graph</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>std_srvs</exec_depend>  <!-- topic pub, option take-over: <ns>/take_over (Trigger) -->
  <exec_depend>capsule_params</exec_depend>  <!-- YAML 1.2 numbers (capsule_params.cli) -->
  <exec_depend>rosidl_parser</exec_depend>

  <test_depend>capsule_msgs</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
