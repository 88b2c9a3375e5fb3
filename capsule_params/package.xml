<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>capsule_params</name>
  <version>0.1.0</version>
  <description>The suite's one parameter system: the spec type, the checker, the error, and the function that declares a table on a ROS node. Pure; every suite package may import it.</description>
  <maintainer email="capsule-suite@example.com">Capsule suite team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-yaml</exec_depend>  <!-- cli.load_yaml, imported when called -->
  <exec_depend>rcl_interfaces</exec_depend>  <!-- declare(): the descriptors, imported when called -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
