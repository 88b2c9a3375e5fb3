<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>capsule_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the whole suite (the demo): recorder, simulator, controller (and a driver node) as supervised child processes.</description>
  <maintainer email="capsule-suite@example.com">Capsule suite team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>capsule_graph</exec_depend>
  <exec_depend>capsule_params</exec_depend>
  <exec_depend>capsule_sim</exec_depend>
  <exec_depend>capsule_analysis</exec_depend>
  <exec_depend>capsule_control</exec_depend>
  <exec_depend>capsule_bag</exec_depend>
  <exec_depend>capsule_coil</exec_depend>
  <exec_depend>capsule_model</exec_depend>
  <exec_depend>capsule_analysis</exec_depend>  <!-- ./capsule trial: the virtual trial, with a bag -->
  <exec_depend>capsule_msgs</exec_depend>  <!-- demo: reads /coil/applied (CoilApplied) from the bag -->
  <exec_depend>rclpy</exec_depend>  <!-- liveness: the supervisor listens to ~/alive -->
  <exec_depend>ament_index_python</exec_depend>  <!-- demo: a child's executable, found as ros2 run finds it -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>launch</exec_depend>  <!-- launch/*.launch.py and launching.py -->
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>  <!-- the `ros2 launch` command -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
