<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>capsule_graph</name>
  <version>0.1.0</version>
  <description>The suite's ROS graph defined once: the topic table (name, type, QoS, counter, publisher, required), the QoS profiles and their adaptation, the recorder handshake, the ack drain, the second-publisher check, time conversions, the logging helper and the exit-code names. Every node package may import it; it imports none of them.</description>
  <maintainer email="capsule-suite@example.com">Capsule suite team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>  <!-- liveliness: ~/alive is std_msgs/Empty -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
