<?xml version="1.0"?>
<!-- ductpaint: the 10-DOF duct-painting arm (paper section 4, Figure 19).
     Joints 1-3: a telescoping boom along the duct axis (x of base_link), three stages of 1.25 m stroke;
     each stage frame sits at the stage tip and its tube trails 1.3 m behind it.
     Joints 4, 5, 7, 9 bend (axes across the arm), 6, 8, 10 roll about the arm (x), 10 carries the gun.
     Link lengths 0.40, 0.35, 0.05, 0.30, 0.05, 0.15 m; gun 0.10 m along the roll axis then 0.12 m across
     to the nozzle. Frame "nozzle": z = spray axis, x = long axis of the elliptical spray pattern.
     Collision cylinders are read as capsules (same radius and axis segment) by plans/robot.py.
     Limits match config/cell.yaml (positions in m / rad, velocity in m/s / rad/s). The hose limit on the
     total roll q6 + q8 + q10 is not a URDF concept: plans/robot.py holds it (HOSE_LIMIT_RAD). -->
<robot name="ductpaint_arm">
  <link name="base_link"/>
  <joint name="j1" type="prismatic">
    <parent link="base_link"/>
    <child link="stage1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="1.25" velocity="0.3" effort="2000"/>
  </joint>
  <link name="stage1">
    <visual name="stage1"><origin xyz="-0.65 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.06" length="1.3"/></geometry></visual>
    <collision name="stage1"><origin xyz="-0.65 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.06" length="1.3"/></geometry></collision>
  </link>
  <joint name="j2" type="prismatic">
    <parent link="stage1"/>
    <child link="stage2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="1.25" velocity="0.3" effort="2000"/>
  </joint>
  <link name="stage2">
    <visual name="stage2"><origin xyz="-0.65 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.052" length="1.3"/></geometry></visual>
    <collision name="stage2"><origin xyz="-0.65 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.052" length="1.3"/></geometry></collision>
  </link>
  <joint name="j3" type="prismatic">
    <parent link="stage2"/>
    <child link="stage3"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="1.25" velocity="0.3" effort="2000"/>
  </joint>
  <link name="stage3">
    <visual name="stage3"><origin xyz="-0.65 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.045" length="1.3"/></geometry></visual>
    <collision name="stage3"><origin xyz="-0.65 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.045" length="1.3"/></geometry></collision>
  </link>
  <joint name="j4" type="revolute"><!-- bend, +/-100 deg -->
    <parent link="stage3"/>
    <child link="link4"/>
    <origin xyz="0.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.745329" upper="1.745329" velocity="1.2" effort="200"/>
  </joint>
  <link name="link4">
    <visual name="link4"><origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.05" length="0.4"/></geometry></visual>
    <collision name="link4"><origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.05" length="0.4"/></geometry></collision>
  </link>
  <joint name="j5" type="revolute"><!-- bend, +/-100 deg -->
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.745329" upper="1.745329" velocity="1.2" effort="200"/>
  </joint>
  <link name="link5">
    <visual name="link5"><origin xyz="0.175 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.045" length="0.35"/></geometry></visual>
    <collision name="link5"><origin xyz="0.175 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.045" length="0.35"/></geometry></collision>
  </link>
  <joint name="j6" type="revolute"><!-- roll, +/-180 deg -->
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.141593" upper="3.141593" velocity="1.2" effort="200"/>
  </joint>
  <link name="link6">
    <visual name="link6"><origin xyz="0.025 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.045" length="0.05"/></geometry></visual>
    <collision name="link6"><origin xyz="0.025 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.045" length="0.05"/></geometry></collision>
  </link>
  <joint name="j7" type="revolute"><!-- bend, +/-100 deg -->
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.745329" upper="1.745329" velocity="1.2" effort="200"/>
  </joint>
  <link name="link7">
    <visual name="link7"><origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.04" length="0.3"/></geometry></visual>
    <collision name="link7"><origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.04" length="0.3"/></geometry></collision>
  </link>
  <joint name="j8" type="revolute"><!-- roll, +/-180 deg -->
    <parent link="link7"/>
    <child link="link8"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.141593" upper="3.141593" velocity="1.2" effort="200"/>
  </joint>
  <link name="link8">
    <visual name="link8"><origin xyz="0.025 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.04" length="0.05"/></geometry></visual>
    <collision name="link8"><origin xyz="0.025 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.04" length="0.05"/></geometry></collision>
  </link>
  <joint name="j9" type="revolute"><!-- bend, +/-100 deg -->
    <parent link="link8"/>
    <child link="link9"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.745329" upper="1.745329" velocity="1.2" effort="200"/>
  </joint>
  <link name="link9">
    <visual name="link9"><origin xyz="0.075 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.035" length="0.15"/></geometry></visual>
    <collision name="link9"><origin xyz="0.075 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.035" length="0.15"/></geometry></collision>
  </link>
  <joint name="j10" type="revolute"><!-- roll, carries the gun, +/-210 deg -->
    <parent link="link9"/>
    <child link="gun"/>
    <origin xyz="0.15 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.665191" upper="3.665191" velocity="1.2" effort="200"/>
  </joint>
  <link name="gun">
    <visual name="gun_body"><origin xyz="0.05 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.032" length="0.1"/></geometry></visual>
    <collision name="gun_body"><origin xyz="0.05 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.032" length="0.1"/></geometry></collision>
    <visual name="gun_head"><origin xyz="0.10 0.06 0" rpy="-1.5707963267948966 0 0"/><geometry><cylinder radius="0.03" length="0.12"/></geometry></visual>
    <collision name="gun_head"><origin xyz="0.10 0.06 0" rpy="-1.5707963267948966 0 0"/><geometry><cylinder radius="0.03" length="0.12"/></geometry></collision>
  </link>
  <joint name="nozzle_joint" type="fixed">
    <parent link="gun"/>
    <child link="nozzle"/>
    <origin xyz="0.10 0.12 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <link name="nozzle"/>
</robot>
