<?xml version="1.0"?>
<!-- h3dkit's NAO H25 V5 model, written by scripts/nao_urdf.py from docs/nao.md. Inertial values
     are those of solids filling each link's collision primitives (see the script). -->
<robot name="nao_h25_v5_h3dkit">
  <link name="torso">
    <inertial>
      <origin xyz="-0.00552327158 0 0.0150316679" rpy="0 0 0"/>
      <mass value="1.04956"/>
      <inertia ixx="0.00296581906" ixy="0" ixz="-0.000321750093" iyy="0.00306580652" iyz="0" izz="0.00152320863"/>
    </inertial>
    <collision>
      <origin xyz="0.0019 0 0.056" rpy="0 0 0"/>
      <geometry><sphere radius="0.0642"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.01 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.0006 0 -0.015" rpy="0 0 0"/>
      <geometry><sphere radius="0.0453"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.03 0 -0.06" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
  </link>
  <link name="Neck">
    <inertial>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <mass value="0.07842"/>
      <inertia ixx="2.7937125e-05" ixy="0" ixz="0" iyy="2.7937125e-05" iyz="0" izz="8.82225e-06"/>
    </inertial>
  </link>
  <joint name="HeadYaw" type="revolute">
    <parent link="torso"/>
    <child link="Neck"/>
    <origin xyz="0 0 0.1265" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.08567" upper="2.08567" velocity="8.26797" effort="1.547"/>
  </joint>
  <link name="Head">
    <inertial>
      <origin xyz="0 0 0.053" rpy="0 0 0"/>
      <mass value="0.60533"/>
      <inertia ixx="0.00142797347" ixy="0" ixz="0" iyy="0.00142797347" iyz="0" izz="0.000850185985"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.053" rpy="0 0 0"/>
      <geometry><cylinder radius="0.053" length="0.141"/></geometry>
    </collision>
  </link>
  <joint name="HeadPitch" type="revolute">
    <parent link="Neck"/>
    <child link="Head"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.671952" upper="0.514872" velocity="7.19407" effort="1.532"/>
  </joint>
  <link name="LShoulder">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.09304"/>
      <inertia ixx="3.34944e-05" ixy="0" ixz="0" iyy="3.34944e-05" iyz="0" izz="3.34944e-05"/>
    </inertial>
  </link>
  <joint name="LShoulderPitch" type="revolute">
    <parent link="torso"/>
    <child link="LShoulder"/>
    <origin xyz="0 0.098 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.08567" upper="2.08567" velocity="8.26797" effort="1.329"/>
  </joint>
  <link name="LBicep">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="0.15777"/>
      <inertia ixx="6.57375e-05" ixy="0" ixz="0" iyy="0.00029055975" iyz="0" izz="0.00029055975"/>
    </inertial>
  </link>
  <joint name="LShoulderRoll" type="revolute">
    <parent link="LShoulder"/>
    <child link="LBicep"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.314159" upper="1.32645" velocity="7.19407" effort="1.7835"/>
  </joint>
  <link name="LElbow">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.06483"/>
      <inertia ixx="1.62075e-05" ixy="0" ixz="0" iyy="1.62075e-05" iyz="0" izz="1.62075e-05"/>
    </inertial>
  </link>
  <joint name="LElbowYaw" type="revolute">
    <parent link="LBicep"/>
    <child link="LElbow"/>
    <origin xyz="0.105 0.015 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.08567" upper="2.08567" velocity="8.26797" effort="1.547"/>
  </joint>
  <link name="LForeArm">
    <inertial>
      <origin xyz="0.0275 0 0" rpy="0 0 0"/>
      <mass value="0.07761"/>
      <inertia ixx="2.8573415e-05" ixy="0" ixz="0" iyy="3.3850895e-05" iyz="0" izz="3.3850895e-05"/>
    </inertial>
    <collision>
      <origin xyz="0.08715 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.036" length="0.1743"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.116 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
  </link>
  <joint name="LElbowRoll" type="revolute">
    <parent link="LElbow"/>
    <child link="LForeArm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.54462" upper="-0.0349066" velocity="7.19407" effort="1.532"/>
  </joint>
  <link name="l_wrist">
    <inertial>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <mass value="0.18533"/>
      <inertia ixx="7.72208333e-05" ixy="0" ixz="0" iyy="0.000137453083" iyz="0" izz="0.000137453083"/>
    </inertial>
  </link>
  <joint name="LWristYaw" type="revolute">
    <parent link="LForeArm"/>
    <child link="l_wrist"/>
    <origin xyz="0.05595 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.82387" upper="1.82387" velocity="24.6229" effort="0.4075"/>
  </joint>
  <link name="l_gripper">
  </link>
  <joint name="l_gripper_fixedjoint" type="fixed">
    <parent link="l_wrist"/>
    <child link="l_gripper"/>
    <origin xyz="0.05775 0 -0.01231" rpy="0 0 0"/>
  </joint>
  <link name="RShoulder">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.09304"/>
      <inertia ixx="3.34944e-05" ixy="0" ixz="0" iyy="3.34944e-05" iyz="0" izz="3.34944e-05"/>
    </inertial>
  </link>
  <joint name="RShoulderPitch" type="revolute">
    <parent link="torso"/>
    <child link="RShoulder"/>
    <origin xyz="0 -0.098 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.08567" upper="2.08567" velocity="8.26797" effort="1.329"/>
  </joint>
  <link name="RBicep">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="0.15777"/>
      <inertia ixx="6.57375e-05" ixy="0" ixz="0" iyy="0.00029055975" iyz="0" izz="0.00029055975"/>
    </inertial>
  </link>
  <joint name="RShoulderRoll" type="revolute">
    <parent link="RShoulder"/>
    <child link="RBicep"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.32645" upper="0.314159" velocity="7.19407" effort="1.783"/>
  </joint>
  <link name="RElbow">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.06483"/>
      <inertia ixx="1.62075e-05" ixy="0" ixz="0" iyy="1.62075e-05" iyz="0" izz="1.62075e-05"/>
    </inertial>
  </link>
  <joint name="RElbowYaw" type="revolute">
    <parent link="RBicep"/>
    <child link="RElbow"/>
    <origin xyz="0.105 -0.015 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.08567" upper="2.08567" velocity="8.26797" effort="1.547"/>
  </joint>
  <link name="RForeArm">
    <inertial>
      <origin xyz="0.0275 0 0" rpy="0 0 0"/>
      <mass value="0.07761"/>
      <inertia ixx="2.8573415e-05" ixy="0" ixz="0" iyy="3.3850895e-05" iyz="0" izz="3.3850895e-05"/>
    </inertial>
    <collision>
      <origin xyz="0.08715 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.036" length="0.1743"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.116 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
  </link>
  <joint name="RElbowRoll" type="revolute">
    <parent link="RElbow"/>
    <child link="RForeArm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0349066" upper="1.54462" velocity="7.19407" effort="1.532"/>
  </joint>
  <link name="r_wrist">
    <inertial>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <mass value="0.18533"/>
      <inertia ixx="7.72208333e-05" ixy="0" ixz="0" iyy="0.000137453083" iyz="0" izz="0.000137453083"/>
    </inertial>
  </link>
  <joint name="RWristYaw" type="revolute">
    <parent link="RForeArm"/>
    <child link="r_wrist"/>
    <origin xyz="0.05595 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.82387" upper="1.82387" velocity="24.6229" effort="0.4075"/>
  </joint>
  <link name="r_gripper">
  </link>
  <joint name="r_gripper_fixedjoint" type="fixed">
    <parent link="r_wrist"/>
    <child link="r_gripper"/>
    <origin xyz="0.05775 0 -0.01213" rpy="0 0 0"/>
  </joint>
  <link name="LPelvis">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.06981"/>
      <inertia ixx="3.42069e-05" ixy="0" ixz="0" iyy="3.42069e-05" iyz="0" izz="3.42069e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
  </link>
  <joint name="LHipYawPitch" type="revolute">
    <parent link="torso"/>
    <child link="LPelvis"/>
    <origin xyz="0 0.05 -0.085" rpy="0 0 0"/>
    <axis xyz="0 0.707106781 -0.707106781"/>
    <limit lower="-1.14529" upper="0.740718" velocity="4.16174" effort="3.348"/>
  </joint>
  <link name="LHip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.14053"/>
      <inertia ixx="0.0001700413" ixy="0" ixz="0" iyy="0.0001700413" iyz="0" izz="0.0001700413"/>
    </inertial>
  </link>
  <joint name="LHipRoll" type="revolute">
    <parent link="LPelvis"/>
    <child link="LHip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.379435" upper="0.79046" velocity="4.16174" effort="3.348"/>
  </joint>
  <link name="LThigh">
    <inertial>
      <origin xyz="0 0 -0.0308598154" rpy="0 0 0"/>
      <mass value="0.38968"/>
      <inertia ixx="0.000854030852" ixy="0" ixz="0" iyy="0.000854030852" iyz="0" izz="0.000392686363"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1327"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="LHipPitch" type="revolute">
    <parent link="LHip"/>
    <child link="LThigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.53589" upper="0.48398" velocity="6.40239" effort="3.023"/>
  </joint>
  <link name="LTibia">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.30142"/>
      <inertia ixx="0.000661595801" ixy="0" ixz="0" iyy="0.000661595801" iyz="0" izz="0.00033291839"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.047" length="0.1404"/></geometry>
    </collision>
  </link>
  <joint name="LKneePitch" type="revolute">
    <parent link="LThigh"/>
    <child link="LTibia"/>
    <origin xyz="0 0 -0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.0923279" upper="2.11255" velocity="6.40239" effort="3.023"/>
  </joint>
  <link name="LAnklePitch">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.13416"/>
      <inertia ixx="0.00013416" ixy="0" ixz="0" iyy="0.00013416" iyz="0" izz="0.00013416"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="LAnklePitch" type="revolute">
    <parent link="LTibia"/>
    <child link="LAnklePitch"/>
    <origin xyz="0 0 -0.1029" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.18944" upper="0.922581" velocity="6.40239" effort="3.023"/>
  </joint>
  <link name="l_ankle">
    <inertial>
      <origin xyz="0.02 0 -0.02761" rpy="0 0 0"/>
      <mass value="0.17184"/>
      <inertia ixx="0.000133534" ixy="0" ixz="0" iyy="0.000384134" iyz="0" izz="0.000482584"/>
    </inertial>
    <collision>
      <origin xyz="0.02 0 -0.02761" rpy="0 0 0"/>
      <geometry><box size="0.16 0.09 0.035"/></geometry>
    </collision>
  </link>
  <joint name="LAnkleRoll" type="revolute">
    <parent link="LAnklePitch"/>
    <child link="l_ankle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.397761" upper="0.768992" velocity="4.16174" effort="3.348"/>
  </joint>
  <link name="l_sole">
  </link>
  <joint name="l_sole_fixedjoint" type="fixed">
    <parent link="l_ankle"/>
    <child link="l_sole"/>
    <origin xyz="0 0 -0.04511" rpy="0 0 0"/>
  </joint>
  <link name="RPelvis">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.06981"/>
      <inertia ixx="3.42069e-05" ixy="0" ixz="0" iyy="3.42069e-05" iyz="0" izz="3.42069e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
  </link>
  <joint name="RHipYawPitch" type="revolute">
    <parent link="torso"/>
    <child link="RPelvis"/>
    <origin xyz="0 -0.05 -0.085" rpy="0 0 0"/>
    <axis xyz="0 0.707106781 0.707106781"/>
    <limit lower="-1.14529" upper="0.740718" velocity="4.16174" effort="3.348"/>
    <mimic joint="LHipYawPitch" multiplier="1" offset="0"/>
  </joint>
  <link name="RHip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.14053"/>
      <inertia ixx="0.0001700413" ixy="0" ixz="0" iyy="0.0001700413" iyz="0" izz="0.0001700413"/>
    </inertial>
  </link>
  <joint name="RHipRoll" type="revolute">
    <parent link="RPelvis"/>
    <child link="RHip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.79046" upper="0.379435" velocity="4.16174" effort="3.348"/>
  </joint>
  <link name="RThigh">
    <inertial>
      <origin xyz="0 0 -0.0308598154" rpy="0 0 0"/>
      <mass value="0.38968"/>
      <inertia ixx="0.000854030852" ixy="0" ixz="0" iyy="0.000854030852" iyz="0" izz="0.000392686363"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1327"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="RHipPitch" type="revolute">
    <parent link="RHip"/>
    <child link="RThigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.53589" upper="0.48398" velocity="6.40239" effort="3.0226"/>
  </joint>
  <link name="RTibia">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.30142"/>
      <inertia ixx="0.000661595801" ixy="0" ixz="0" iyy="0.000661595801" iyz="0" izz="0.00033291839"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.047" length="0.1404"/></geometry>
    </collision>
  </link>
  <joint name="RKneePitch" type="revolute">
    <parent link="RThigh"/>
    <child link="RTibia"/>
    <origin xyz="0 0 -0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.0923279" upper="2.11255" velocity="6.40239" effort="3.0226"/>
  </joint>
  <link name="RAnklePitch">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.13416"/>
      <inertia ixx="0.00013416" ixy="0" ixz="0" iyy="0.00013416" iyz="0" izz="0.00013416"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="RAnklePitch" type="revolute">
    <parent link="RTibia"/>
    <child link="RAnklePitch"/>
    <origin xyz="0 0 -0.1029" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.1863" upper="0.932006" velocity="6.40239" effort="3.0226"/>
  </joint>
  <link name="r_ankle">
    <inertial>
      <origin xyz="0.02 0 -0.02761" rpy="0 0 0"/>
      <mass value="0.17184"/>
      <inertia ixx="0.000133534" ixy="0" ixz="0" iyy="0.000384134" iyz="0" izz="0.000482584"/>
    </inertial>
    <collision>
      <origin xyz="0.02 0 -0.02761" rpy="0 0 0"/>
      <geometry><box size="0.16 0.09 0.035"/></geometry>
    </collision>
  </link>
  <joint name="RAnkleRoll" type="revolute">
    <parent link="RAnklePitch"/>
    <child link="r_ankle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.768992" upper="0.397761" velocity="4.16174" effort="3.348"/>
  </joint>
  <link name="r_sole">
  </link>
  <joint name="r_sole_fixedjoint" type="fixed">
    <parent link="r_ankle"/>
    <child link="r_sole"/>
    <origin xyz="0 0 -0.04511" rpy="0 0 0"/>
  </joint>
</robot>
