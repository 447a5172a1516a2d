<?xml version="1.0"?>
<!-- Oracle arm for trocar URDF-loader / dynamics tests. Synthetic, not a real robot.
     7 moving joints (revolute x5, prismatic x1, continuous x1), skewed axes, rotated joint origins,
     rotated inertial frames with full tensors, a massive link inside the chain on a fixed joint
     (link4 -> link4b), a massive side branch on a fixed joint (link3 -> sensor), massless tip. -->
<robot name="oracle_arm">
  <link name="base">
    <inertial>
      <origin xyz="0.01 -0.02 0.05" rpy="0.1 0 -0.2"/>
      <mass value="4.0"/>
      <inertia ixx="0.030135" ixy="-0.00103" ixz="-0.001752" iyy="0.034179" iyz="0.0025" izz="0.020686"/>
    </inertial>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0.12" rpy="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="150" velocity="1.8"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.02 0.01 0.11" rpy="0.3 -0.2 0.1"/>
      <mass value="3.2"/>
      <inertia ixx="0.022376" ixy="-0.001107" ixz="-0.001099" iyy="0.020177" iyz="0.004451" izz="0.014447"/>
    </inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.03 -0.01 0.2" rpy="1.2 0.15 -0.4"/>
    <axis xyz="0.300587 -0.500978 0.811584"/>
    <limit lower="-2.0" upper="2.1" effort="140" velocity="1.6"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="-0.015 0.06 0.09" rpy="-0.5 0.25 0.8"/>
      <mass value="2.7"/>
      <inertia ixx="0.025631" ixy="0.004482" ixz="0.003921" iyy="0.02468" iyz="-0.006815" izz="0.015689"/>
    </inertial>
  </link>
  <joint name="j3" type="prismatic">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.01 0.08 0.25" rpy="-0.3 0.4 0.2"/>
    <axis xyz="0.100458 0.200916 0.974444"/>
    <limit lower="-0.1" upper="0.15" effort="300" velocity="0.4"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.03 -0.02 0.07" rpy="0.7 0.1 -0.6"/>
      <mass value="2.1"/>
      <inertia ixx="0.014158" ixy="-0.000273" ixz="-0.002911" iyy="0.012965" iyz="0.001704" izz="0.009877"/>
    </inertial>
  </link>
  <joint name="sensor_mount" type="fixed">
    <parent link="link3"/>
    <child link="sensor"/>
    <origin xyz="0.06 0.04 0.1" rpy="0.5 -0.7 1.1"/>
  </joint>
  <link name="sensor">
    <inertial>
      <origin xyz="0.01 0.015 -0.02" rpy="0.9 -0.3 0.4"/>
      <mass value="0.45"/>
      <inertia ixx="0.000856" ixy="0.000123" ixz="-6.5e-05" iyy="0.001024" iyz="9.3e-05" izz="0.00082"/>
    </inertial>
  </link>
  <joint name="j4" type="continuous">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="-0.02 0.03 0.18" rpy="0.25 -0.6 0.9"/>
    <axis xyz="-0.400381 0.700666 0.590561"/>
    <limit effort="90" velocity="2.2"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.01 0.02 0.05" rpy="-0.2 0.6 0.3"/>
      <mass value="1.8"/>
      <inertia ixx="0.010549" ixy="-9e-06" ixz="0.001049" iyy="0.007636" iyz="0.001602" izz="0.007814"/>
    </inertial>
  </link>
  <joint name="link4_extension" type="fixed">
    <parent link="link4"/>
    <child link="link4b"/>
    <origin xyz="0.02 -0.03 0.15" rpy="0.4 0.3 -0.5"/>
  </joint>
  <link name="link4b">
    <inertial>
      <origin xyz="-0.01 0.03 0.06" rpy="0.2 -0.9 0.5"/>
      <mass value="1.1"/>
      <inertia ixx="0.00691" ixy="-0.000851" ixz="3.5e-05" iyy="0.005744" iyz="-0.001135" izz="0.004846"/>
    </inertial>
  </link>
  <joint name="j5" type="revolute">
    <parent link="link4b"/>
    <child link="link5"/>
    <origin xyz="0 0.04 0.12" rpy="-0.8 0.2 0.35"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="-2.5" upper="2.5" effort="60" velocity="2.5"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0.02 -0.01 0.06" rpy="0.5 0.5 -0.3"/>
      <mass value="1.3"/>
      <inertia ixx="0.006335" ixy="6.3e-05" ixz="0.00094" iyy="0.005785" iyz="0.001161" izz="0.00438"/>
    </inertial>
  </link>
  <joint name="j6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.03 0 0.1" rpy="0.6 -0.35 -0.7"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.0" upper="2.0" effort="40" velocity="3.0"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0 0.015 0.04" rpy="-0.4 0.2 0.9"/>
      <mass value="0.9"/>
      <inertia ixx="0.002933" ixy="-0.000169" ixz="0.000404" iyy="0.002645" iyz="0.000604" izz="0.002921"/>
    </inertial>
  </link>
  <joint name="j7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.01 -0.02 0.07" rpy="0.2 0.45 0.15"/>
    <axis xyz="0.206284 0.928279 -0.309426"/>
    <limit lower="-3.0" upper="3.0" effort="20" velocity="3.5"/>
  </joint>
  <link name="link7">
    <inertial>
      <origin xyz="0.005 -0.004 0.02" rpy="0.3 -0.1 0.2"/>
      <mass value="0.35"/>
      <inertia ixx="0.000549" ixy="4.1e-05" ixz="-7.4e-05" iyy="0.000508" iyz="5e-06" izz="0.000443"/>
    </inertial>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link7"/>
    <child link="tip"/>
    <origin xyz="0.02 0.01 0.09" rpy="0.1 -0.2 0.3"/>
  </joint>
  <link name="tip">
  </link>
</robot>
