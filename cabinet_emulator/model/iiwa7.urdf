<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 7 R800, authored for libiiwa from shared/reference/kuka-sunrise-and-iiwa-model.md:
  * inertial parameters: the lbr_stack iiwa7 table (CAD-derived, normalised to the 23.9 kg spec,
    full inertia tensors at the CoM);
  * joint frames: lbr_stack's layout (every link frame parallel to the base at q = 0, axes
    z, +y, z, -y, z, +y, z, small y offsets that cancel);
  * limits: table B.1 iiwa7 columns (velocity in rad/s, effort = maximum joint torque in Nm);
  * collision: one cylinder per link between its two joint axes;
  * flange: massless link on a fixed joint 0.035 m beyond link_7 (z = 1.266 m at q = 0).
-->
<robot name="iiwa7">
  <link name="iiwa_link_0">
    <inertial>
      <origin xyz="-0.012857 0 0.069964" rpy="0 0 0"/>
      <mass value="4.855658"/>
      <inertia ixx="0.017839" ixy="0" ixz="0.000781" iyy="0.022294" iyz="0" izz="0.021334"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.14"/></geometry>
    </collision>
  </link>

  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/>
    <child link="iiwa_link_1"/>
    <origin xyz="0 0 0.1475" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="176" velocity="1.710422666954443"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="iiwa_link_1">
    <inertial>
      <origin xyz="0 -0.034819 0.123299" rpy="0 0 0"/>
      <mass value="3.394011"/>
      <inertia ixx="0.021383" ixy="0" ixz="0" iyy="0.020403" iyz="0.003797" izz="0.007563"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.18"/></geometry>
    </collision>
  </link>

  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/>
    <child link="iiwa_link_2"/>
    <origin xyz="0 -0.0105 0.1925" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="176" velocity="1.710422666954443"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="iiwa_link_2">
    <inertial>
      <origin xyz="0 0.039793 0.086944" rpy="0 0 0"/>
      <mass value="4.031991"/>
      <inertia ixx="0.031697" ixy="0" ixz="0" iyy="0.03008" iyz="0.005889" izz="0.009666"/>
    </inertial>
    <collision>
      <origin xyz="0 0.0105 0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.19"/></geometry>
    </collision>
  </link>

  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/>
    <child link="iiwa_link_3"/>
    <origin xyz="0 0.0105 0.2075" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="110" velocity="1.7453292519943295"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="iiwa_link_3">
    <inertial>
      <origin xyz="0 0.034819 0.123299" rpy="0 0 0"/>
      <mass value="3.394011"/>
      <inertia ixx="0.021383" ixy="0" ixz="0" iyy="0.020403" iyz="-0.003797" izz="0.007563"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.18"/></geometry>
    </collision>
  </link>

  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/>
    <child link="iiwa_link_4"/>
    <origin xyz="0 0.0105 0.1925" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="110" velocity="2.2689280275926285"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="iiwa_link_4">
    <inertial>
      <origin xyz="0 -0.039793 0.086944" rpy="0 0 0"/>
      <mass value="4.031989"/>
      <inertia ixx="0.031695" ixy="0" ixz="0" iyy="0.030079" iyz="-0.005889" izz="0.009665"/>
    </inertial>
    <collision>
      <origin xyz="0 -0.0105 0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.19"/></geometry>
    </collision>
  </link>

  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/>
    <child link="iiwa_link_5"/>
    <origin xyz="0 -0.0105 0.2075" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="110" velocity="2.443460952792061"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="iiwa_link_5">
    <inertial>
      <origin xyz="0 -0.029824 0.076267" rpy="0 0 0"/>
      <mass value="1.529239"/>
      <inertia ixx="0.008485" ixy="0" ixz="0" iyy="0.007136" iyz="0.002806" izz="0.003848"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.18"/></geometry>
    </collision>
  </link>

  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/>
    <child link="iiwa_link_6"/>
    <origin xyz="0 -0.0707 0.1925" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="40" velocity="3.141592653589793"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="iiwa_link_6">
    <inertial>
      <origin xyz="0 0.07102 0.00495" rpy="0 0 0"/>
      <mass value="2.403626"/>
      <inertia ixx="0.007067" ixy="0" ixz="0" iyy="0.006804" iyz="0.000311" izz="0.004629"/>
    </inertial>
    <collision>
      <origin xyz="0 0.0707 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.07"/></geometry>
    </collision>
  </link>

  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/>
    <child link="iiwa_link_7"/>
    <origin xyz="0 0.0707 0.091" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543261909900767" upper="3.0543261909900767" effort="40" velocity="3.141592653589793"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="iiwa_link_7">
    <inertial>
      <origin xyz="0.000003 -0.000002 0.013782" rpy="0 0 0"/>
      <mass value="0.259474"/>
      <inertia ixx="0.000171" ixy="0" ixz="0" iyy="0.000171" iyz="0" izz="0.000299"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0195" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.031"/></geometry>
    </collision>
  </link>

  <joint name="iiwa_joint_flange" type="fixed">
    <parent link="iiwa_link_7"/>
    <child link="flange"/>
    <origin xyz="0 0 0.035" rpy="0 0 0"/>
  </joint>
  <link name="flange"/>
</robot>
