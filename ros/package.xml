<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>exo_ros</name>
  <version>0.1.0</version>
  <description>
    ROS 2 (rclpy) node graph for rehabilitation exoskeletons (RAX-1 shoulder, hip-knee LLE):
    plant simulator, one 2-DOF PID node per joint, trajectory generator, tuner and recorder.
    Installed with pip from the exo-stack Python distribution; the executables live in
    lib/exo_ros/ so that `ros2 run exo_ros plant_sim` works.
  </description>
  <maintainer email="maintainers@exo-stack.invalid">exo-stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
