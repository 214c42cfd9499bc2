<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>armangle_ik_ros</name>
  <version>0.1.0</version>
  <description>Closed-form arm-angle inverse kinematics for 7-DOF SRS arms with the exact feasible
    arm-angle domain under joint limits, an rclpy node, and a CAN bridge to an MRJ-style joint
    controller (simulated by default).</description>
  <maintainer email="armangle-ik@example.com">armangle_ik_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every run dependency by its rosdep key; test/test_package_xml.py checks them against the imports. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
  <!-- FollowJointTrajectory action (imported guarded: without it the node runs and says the action is off) -->
  <exec_depend>control_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <!-- cantools is not packaged for Ubuntu; rosdep installs it with pip. -->
  <exec_depend>python3-cantools-pip</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- ruckig and toppra have no rosdep keys: setup.py install_requires pulls them from PyPI. -->
  <!-- launch/armangle_ik.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>rviz2</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
