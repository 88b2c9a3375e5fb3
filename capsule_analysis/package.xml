<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>capsule_analysis</name>
  <version>0.1.0</version>
  <description>The paper's analyses on the model: sweeps, continuation, crossing maps, the closed-loop harness and the controller's map generation, on one executor (local pool or Dask). Imports no ROS.</description>
  <maintainer email="capsule-suite@example.com">Capsule suite team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>capsule_model</exec_depend>
  <exec_depend>capsule_coil</exec_depend>
  <exec_depend>capsule_control</exec_depend>
  <exec_depend>capsule_sim</exec_depend>
  <exec_depend>capsule_bag</exec_depend>
  <exec_depend>capsule_graph</exec_depend>
  <exec_depend>capsule_params</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- distributed (Dask): no rosdep key; README "In your own ROS 2 workspace" -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
