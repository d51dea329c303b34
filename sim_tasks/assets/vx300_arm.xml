<!-- One ViperX-300-like 6-DOF arm with a parallel gripper, built from MuJoCo primitives.
     Kinematics follow the public ViperX-300 joint offsets; link shapes are simple capsules and boxes
     (cheap to simulate and to render in software). The embodiment attaches this model twice,
     with the prefixes "left_" and "right_". The arm faces +x in its own frame. -->
<mujoco model="vx300_arm">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="link">
      <geom type="capsule" contype="0" conaffinity="0" group="1" density="600" rgba="0.16 0.16 0.18 1"/>
      <joint damping="0.5" armature="0.01" frictionloss="0.02"/>
    </default>
    <default class="finger">
      <geom type="box" contype="1" conaffinity="1" group="1" condim="4" friction="1.5 0.02 0.002"
            solref="0.004 1" solimp="0.95 0.99 0.001" density="1000" rgba="0.85 0.85 0.88 1"/>
      <joint type="slide" range="0 0.04" damping="2" armature="0.01"/>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="link">
      <geom name="base_plate" type="cylinder" size="0.06 0.01" pos="0 0 0.01" rgba="0.1 0.1 0.1 1"/>
      <body name="shoulder_link" pos="0 0 0.079" gravcomp="1">
        <joint name="waist" axis="0 0 1" range="-3.14158 3.14158"/>
        <geom name="shoulder_geom" type="cylinder" size="0.045 0.03" pos="0 0 0.0"/>
        <body name="upper_arm" pos="0 0 0.048" gravcomp="1">
          <joint name="shoulder" axis="0 1 0" range="-1.85 1.256"/>
          <geom name="upper_arm_geom" fromto="0 0 0 0.0596 0 0.3" size="0.03"/>
          <body name="forearm" pos="0.0596 0 0.3" gravcomp="1">
            <joint name="elbow" axis="0 1 0" range="-1.76 1.605"/>
            <geom name="forearm_geom" fromto="0 0 0 0.2 0 0" size="0.028"/>
            <body name="forearm_roll_link" pos="0.2 0 0" gravcomp="1">
              <joint name="forearm_roll" axis="1 0 0" range="-3.14158 3.14158"/>
              <geom name="forearm_roll_geom" fromto="0 0 0 0.1 0 0" size="0.025"/>
              <body name="wrist" pos="0.1 0 0" gravcomp="1">
                <joint name="wrist_angle" axis="0 1 0" range="-1.8675 2.23"/>
                <geom name="wrist_geom" fromto="0 0 0 0.0697 0 0" size="0.022"/>
                <body name="gripper" pos="0.0697 0 0" gravcomp="1">
                  <joint name="wrist_rotate" axis="1 0 0" range="-3.14158 3.14158"/>
                  <geom name="palm" type="box" size="0.04 0.05 0.018" pos="0.035 0 0"
                        contype="1" conaffinity="1" rgba="0.2 0.2 0.22 1"/>
                  <site name="tcp" pos="0.11 0 0" size="0.004" rgba="1 0 0 0.5" group="4"/>
                  <camera name="wrist" pos="0.072 0 0.03" xyaxes="0 -1 0 0.42 0 0.91" fovy="75"/>
                  <body name="finger_a" pos="0.08 0 0" childclass="finger" gravcomp="1">
                    <joint name="finger_a" axis="0 1 0"/>
                    <geom name="finger_a" size="0.025 0.005 0.008" pos="0.025 0.005 0"/>
                  </body>
                  <body name="finger_b" pos="0.08 0 0" childclass="finger" gravcomp="1">
                    <joint name="finger_b" axis="0 -1 0"/>
                    <geom name="finger_b" size="0.025 0.005 0.008" pos="0.025 -0.005 0"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="finger_a" body2="finger_b"/>
  </contact>

  <actuator>
    <position name="waist" joint="waist" kp="300" kv="25" ctrlrange="-3.14158 3.14158" forcerange="-40 40"/>
    <position name="shoulder" joint="shoulder" kp="400" kv="35" ctrlrange="-1.85 1.256" forcerange="-60 60"/>
    <position name="elbow" joint="elbow" kp="300" kv="25" ctrlrange="-1.76 1.605" forcerange="-40 40"/>
    <position name="forearm_roll" joint="forearm_roll" kp="100" kv="6" ctrlrange="-3.14158 3.14158" forcerange="-15 15"/>
    <position name="wrist_angle" joint="wrist_angle" kp="100" kv="6" ctrlrange="-1.8675 2.23" forcerange="-15 15"/>
    <position name="wrist_rotate" joint="wrist_rotate" kp="60" kv="3" ctrlrange="-3.14158 3.14158" forcerange="-10 10"/>
    <position name="finger_a" joint="finger_a" kp="300" kv="8" ctrlrange="0 0.04" forcerange="-8 8"/>
    <position name="finger_b" joint="finger_b" kp="300" kv="8" ctrlrange="0 0.04" forcerange="-8 8"/>
  </actuator>
</mujoco>
