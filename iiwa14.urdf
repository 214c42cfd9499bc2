<?xml version="1.0"?>
<robot name="iiwa14">
  <material name="armangle_link"><color rgba="0.75 0.75 0.78 1"/></material>
  <material name="armangle_joint"><color rgba="0.95 0.45 0.1 1"/></material>
  <material name="armangle_tool"><color rgba="0.2 0.5 0.9 1"/></material>
  <link name="base_link"/>
  <link name="link_0">
    <visual>
      <origin xyz="0 0 -0.016325000000000003" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09795000000000001" length="0.032650000000000005"/></geometry>
      <material name="armangle_link"/>
    </visual>
  </link>
  <link name="link_1">
    <visual>
      <origin xyz="0 0 0.18" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06530000000000001" length="0.36"/></geometry>
      <material name="armangle_link"/>
    </visual>
  </link>
  <link name="link_2">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.08489000000000002"/></geometry>
      <material name="armangle_joint"/>
    </visual>
  </link>
  <link name="link_3">
    <visual>
      <origin xyz="0 0 0.21" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06530000000000001" length="0.42"/></geometry>
      <material name="armangle_link"/>
    </visual>
  </link>
  <link name="link_4">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.08489000000000002"/></geometry>
      <material name="armangle_joint"/>
    </visual>
  </link>
  <link name="link_5">
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06530000000000001" length="0.4"/></geometry>
      <material name="armangle_link"/>
    </visual>
  </link>
  <link name="link_6">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.08489000000000002"/></geometry>
      <material name="armangle_joint"/>
    </visual>
  </link>
  <link name="link_7">
    <visual>
      <origin xyz="0 0 0.063" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06530000000000001" length="0.126"/></geometry>
      <material name="armangle_link"/>
    </visual>
  </link>
  <link name="flange">
    <visual>
      <origin xyz="0 0 -0.006530000000000001" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05224000000000001" length="0.013060000000000002"/></geometry>
      <material name="armangle_joint"/>
    </visual>
  </link>
  <link name="tool0">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.026120000000000004"/></geometry>
      <material name="armangle_tool"/>
    </visual>
  </link>
  <joint name="base_mount" type="fixed">
    <parent link="base_link"/>
    <child link="link_0"/>
    <origin xyz="0.0 0.0 0.8" rpy="0.0 0.0 0.0"/>
  </joint>
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="link_0"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.0" rpy="0.0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.4835298641951802" effort="100.0"/>
  </joint>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.36" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.4835298641951802" effort="100.0"/>
  </joint>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.7453292519943295" effort="100.0"/>
  </joint>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0.42" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.3089969389957472" effort="100.0"/>
  </joint>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0.0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.2689280275926285" effort="100.0"/>
  </joint>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0.4" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.356194490192345" effort="100.0"/>
  </joint>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="link_6"/>
    <child link="link_7"/>
    <origin xyz="0 0 0.0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543261909900767" upper="3.0543261909900767" velocity="2.356194490192345" effort="100.0"/>
  </joint>
  <joint name="flange_joint" type="fixed">
    <parent link="link_7"/>
    <child link="flange"/>
    <origin xyz="0 0 0.126" rpy="0.0 0 0"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0.0 0.0 0.12" rpy="0.0 0.0 0.0"/>
  </joint>
</robot>
