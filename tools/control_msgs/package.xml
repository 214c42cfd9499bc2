<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>control_msgs</name>
  <version>0.0.0</version>
  <description>Test stand-in for ROS 2 Jazzy's control_msgs: FollowJointTrajectory and the messages it uses,
    written from the published interface definitions. Built by tools/build_control_msgs.py where control_msgs
    cannot come from apt (CI, a laptop without ROS); never installed next to the real one.</description>
  <maintainer email="armangle-ik@example.com">armangle_ik_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>action_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>trajectory_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
