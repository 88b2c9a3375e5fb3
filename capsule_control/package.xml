<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>capsule_control</name>
  <version>0.1.0</version>
  <description>Fold-crossing controller logic (pure Python) and the controller node.</description>
  <maintainer email="capsule-suite@example.com">Capsule suite team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>capsule_graph</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>capsule_coil</exec_depend>
  <exec_depend>capsule_params</exec_depend>
  <exec_depend>capsule_msgs</exec_depend>
  <exec_depend>capsule_bag</exec_depend>  <!-- the replay-controller reads bags -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
