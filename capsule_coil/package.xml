<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>capsule_coil</name>
  <version>0.1.0</version>
  <description>The coil driver contract (limits, boost budget, watchdog, lifecycle, synchronised bursts, applied pieces), the drivers found by entry points, the driver node and the conformance suite. Imports neither the model nor numba nor scipy.</description>
  <maintainer email="capsule-suite@example.com">Capsule suite team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>capsule_graph</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>capsule_params</exec_depend>
  <exec_depend>capsule_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>  <!-- <ns>/take_over (Trigger) -->
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
