<!-- H1-2-like humanoid built from MuJoCo primitives (generated mirror-symmetric; edit both sides).
     About 1.79 m tall, about 52 kg with hands. Frames: x forward, y left, z up. Hip yaw/roll/pitch axes
     meet at one point and ankle pitch/roll axes meet at the ankle point, so the legs have closed-form IK
     (sim_tasks/embodiments/h1_2.py). PD gains and effort limits are the published H1-2 figures quoted in
     the issue; the torso (not given there) uses the hip figures. Position actuators' ctrlrange is wider than
     the joint range so that a controller can express a feed-forward torque tau_ff as the target
     q_des + tau_ff / kp (the actuator's forcerange still caps the torque). Robot geoms use contype 2 /
     conaffinity 1: they touch the world (contype 1) but not each other. Hands: the four fingers curl
     towards the palm face; open, the thumb lies in the palm plane beside the palm's edge, and closing
     swings it in front of the palm face (opposition). -->
<mujoco model="h1_2">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <joint damping="0.3" armature="0.05"/>
    <geom contype="0" conaffinity="0" group="1" rgba="0.75 0.77 0.8 1"/>
    <position ctrllimited="true" inheritrange="0"/>
    <default class="visual"><geom contype="0" conaffinity="0" group="1"/></default>
    <default class="collision"><geom contype="2" conaffinity="1" group="2" condim="3" friction="1 0.005 0.0001"/></default>
    <default class="foot"><geom contype="2" conaffinity="1" group="2" condim="3" friction="1.2 0.01 0.001" rgba="0.2 0.2 0.22 1"/></default>
    <default class="fingertip"><geom contype="2" conaffinity="1" group="2" condim="4" friction="1.5 0.02 0.002" rgba="0.3 0.3 0.32 1"/></default>
    <default class="hip_yaw"><joint axis="0 0 1" range="-0.6 0.6"/><position kp="170" kv="7" forcerange="-138 138" ctrlrange="-1.6 1.6"/></default>
    <default class="hip_roll"><joint axis="1 0 0" range="-0.5 0.5"/><position kp="210" kv="7" forcerange="-138 138" ctrlrange="-1.5 1.5"/></default>
    <default class="hip_pitch"><joint axis="0 1 0" range="-2.0 1.0"/><position kp="230" kv="7" forcerange="-138 138" ctrlrange="-3.0 2.0"/></default>
    <default class="knee"><joint axis="0 1 0" range="-0.05 2.2"/><position kp="290" kv="12" forcerange="-230 230" ctrlrange="-1.05 3.2"/></default>
    <default class="ankle_pitch"><joint axis="0 1 0" range="-0.9 0.55" armature="0.02"/><position kp="46" kv="3" forcerange="-46 46" ctrlrange="-1.9 1.55"/></default>
    <default class="ankle_roll"><joint axis="1 0 0" range="-0.3 0.3" armature="0.02"/><position kp="46" kv="3" forcerange="-46 46" ctrlrange="-1.3 1.3"/></default>
    <default class="torso"><joint axis="0 0 1" range="-1.5 1.5"/><position kp="230" kv="7" forcerange="-138 138" ctrlrange="-2.5 2.5"/></default>
    <default class="arm"><joint armature="0.02"/><position kp="120" kv="6" forcerange="-80 80" ctrlrange="-3.6 3.6"/></default>
    <default class="finger"><joint armature="0.001" damping="0.02"/><position kp="5" kv="0.5" forcerange="-5 5" ctrlrange="0 1.6"/></default>
  </default>
  <worldbody>
    <body name="pelvis" pos="0 0 1.05">
      <freejoint name="floating_base"/>
      <geom name="pelvis" class="collision" type="box" size="0.07 0.13 0.05" mass="6.5" rgba="0.3 0.32 0.36 1"/>
      <site name="imu" size="0.01"/>
      <!-- third-person view for videos and reports: tracks the robot's centre of mass from behind and to its
           right at a fixed world offset (trackcom), aimed a little below the pelvis; not an observation unless
           asked for -->
      <camera name="follow" mode="trackcom" pos="-2.2 -2.2 0.5" xyaxes="0.707 -0.707 0 0.134 0.134 0.982" fovy="45"/>
      
      <body name="left_hip_yaw_link" pos="0 0.100 -0.14">
        <joint name="left_hip_yaw" class="hip_yaw"/>
        <geom class="visual" type="cylinder" size="0.045 0.03" pos="0 0 0.03" mass="1.5"/>
        <body name="left_hip_roll_link">
          <joint name="left_hip_roll" class="hip_roll"/>
          <geom class="visual" type="cylinder" size="0.05 0.035" quat="0.7071 0.7071 0 0" mass="1.5"/>
          <body name="left_hip_pitch_link">
            <joint name="left_hip_pitch" class="hip_pitch"/>
            <geom name="left_thigh" class="collision" type="capsule" fromto="0 0 -0.04 0 0 -0.39" size="0.055" mass="4.0"/>
            <body name="left_knee_link" pos="0 0 -0.43">
              <joint name="left_knee" class="knee"/>
              <geom name="left_shank" class="collision" type="capsule" fromto="0 0 -0.02 0 0 -0.36" size="0.045" mass="2.2"/>
              <body name="left_ankle_pitch_link" pos="0 0 -0.43">
                <joint name="left_ankle_pitch" class="ankle_pitch"/>
                <geom class="visual" type="sphere" size="0.025" mass="0.1"/>
                <body name="left_ankle_roll_link">
                  <joint name="left_ankle_roll" class="ankle_roll"/>
                  <geom name="left_foot" class="foot" type="box" size="0.11 0.05 0.02" pos="0.03 0 -0.05" mass="0.7"/>
                  <site name="left_sole" pos="0.03 0 -0.07" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="right_hip_yaw_link" pos="0 -0.100 -0.14">
        <joint name="right_hip_yaw" class="hip_yaw"/>
        <geom class="visual" type="cylinder" size="0.045 0.03" pos="0 0 0.03" mass="1.5"/>
        <body name="right_hip_roll_link">
          <joint name="right_hip_roll" class="hip_roll"/>
          <geom class="visual" type="cylinder" size="0.05 0.035" quat="0.7071 0.7071 0 0" mass="1.5"/>
          <body name="right_hip_pitch_link">
            <joint name="right_hip_pitch" class="hip_pitch"/>
            <geom name="right_thigh" class="collision" type="capsule" fromto="0 0 -0.04 0 0 -0.39" size="0.055" mass="4.0"/>
            <body name="right_knee_link" pos="0 0 -0.43">
              <joint name="right_knee" class="knee"/>
              <geom name="right_shank" class="collision" type="capsule" fromto="0 0 -0.02 0 0 -0.36" size="0.045" mass="2.2"/>
              <body name="right_ankle_pitch_link" pos="0 0 -0.43">
                <joint name="right_ankle_pitch" class="ankle_pitch"/>
                <geom class="visual" type="sphere" size="0.025" mass="0.1"/>
                <body name="right_ankle_roll_link">
                  <joint name="right_ankle_roll" class="ankle_roll"/>
                  <geom name="right_foot" class="foot" type="box" size="0.11 0.05 0.02" pos="0.03 0 -0.05" mass="0.7"/>
                  <site name="right_sole" pos="0.03 0 -0.07" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="torso_link" pos="0 0 0.05">
        <joint name="torso" class="torso"/>
        <geom name="torso" class="collision" type="box" size="0.08 0.13 0.16" pos="0 0 0.24" mass="15.5" rgba="0.3 0.32 0.36 1"/>
        <geom name="head" class="collision" type="sphere" size="0.09" pos="0 0 0.6" mass="1.5"/>
        <geom class="visual" type="capsule" fromto="0 0 0.42 0 0 0.5" size="0.04" mass="0.3"/>
        <camera name="head" pos="0.09 0 0.58" xyaxes="0 -1 0 0.574 0 0.819" fovy="80"/>
        
        <body name="left_shoulder_pitch_link" pos="0 0.200 0.40">
          <joint name="left_shoulder_pitch" class="arm" axis="0 1 0" range="-2.9 1.5"/>
          <geom class="visual" type="sphere" size="0.05" mass="0.6"/>
          <body name="left_shoulder_roll_link" pos="0 0.030 0">
            <joint name="left_shoulder_roll" class="arm" axis="1 0 0" range="-0.5 2.6"/>
            <geom class="visual" type="cylinder" size="0.045 0.03" quat="0.7071 0.7071 0 0" mass="0.6"/>
            <body name="left_shoulder_yaw_link" pos="0 0 -0.04">
              <joint name="left_shoulder_yaw" class="arm" axis="0 0 1" range="-2.6 2.6"/>
              <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.22" size="0.04" mass="1.2"/>
              <body name="left_elbow_link" pos="0 0 -0.25">
                <joint name="left_elbow" class="arm" axis="0 -1 0" range="-0.3 2.6"/>
                <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.24" size="0.035" mass="0.8"/>
                <body name="left_wrist_roll_link" pos="0 0 -0.26">
                  <joint name="left_wrist_roll" class="arm" axis="0 0 1" range="-2.9 2.9"/>
                  <geom class="visual" type="cylinder" size="0.03 0.015" mass="0.3"/>
                  <body name="left_wrist_pitch_link" pos="0 0 -0.03">
                    <joint name="left_wrist_pitch" class="arm" axis="0 1 0" range="-1.5 1.5"/>
                    <site name="left_wrist_ft" size="0.012"/>
                    <geom name="left_palm" class="collision" type="box" size="0.045 0.018 0.05" pos="0 0 -0.055" mass="0.45"/>
                    <site name="left_hand" pos="0 -0.020 -0.06" size="0.01"/>
                    <camera name="left_wrist" pos="0 0.030 -0.02" xyaxes="-1 0 0 0 0.500 0.866" fovy="75"/>
                    <body name="left_thumb_yaw_link" pos="0.045 -0.006 -0.03">
                      <joint name="left_thumb_yaw" class="finger" axis="0 0 -1" range="0 1.3"/>
                      <geom class="visual" type="sphere" size="0.012" mass="0.02"/>
                      <body name="left_thumb_pitch_link">
                        <joint name="left_thumb_pitch" class="finger" axis="-1 0 0" range="0 0.8"/>
                        <geom name="left_thumb" class="fingertip" type="capsule" fromto="0 0 0 0.025 0 -0.04" size="0.01" mass="0.03"/>
                      </body>
                    </body>
                  <body name="left_index_link" pos="0.030 -0.009 -0.105">
                    <joint name="left_index" class="finger" axis="-1 0 0" range="0 1.6"/>
                    <geom name="left_index" class="fingertip" type="capsule" fromto="0 0 0 0 0 -0.065" size="0.009" mass="0.03"/>
                  </body>
                  <body name="left_middle_link" pos="0.010 -0.009 -0.105">
                    <joint name="left_middle" class="finger" axis="-1 0 0" range="0 1.6"/>
                    <geom name="left_middle" class="fingertip" type="capsule" fromto="0 0 0 0 0 -0.065" size="0.009" mass="0.03"/>
                  </body>
                  <body name="left_ring_link" pos="-0.010 -0.009 -0.105">
                    <joint name="left_ring" class="finger" axis="-1 0 0" range="0 1.6"/>
                    <geom name="left_ring" class="fingertip" type="capsule" fromto="0 0 0 0 0 -0.065" size="0.009" mass="0.03"/>
                  </body>
                  <body name="left_pinky_link" pos="-0.030 -0.009 -0.105">
                    <joint name="left_pinky" class="finger" axis="-1 0 0" range="0 1.6"/>
                    <geom name="left_pinky" class="fingertip" type="capsule" fromto="0 0 0 0 0 -0.065" size="0.009" mass="0.03"/>
                  </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
        <body name="right_shoulder_pitch_link" pos="0 -0.200 0.40">
          <joint name="right_shoulder_pitch" class="arm" axis="0 1 0" range="-2.9 1.5"/>
          <geom class="visual" type="sphere" size="0.05" mass="0.6"/>
          <body name="right_shoulder_roll_link" pos="0 -0.030 0">
            <joint name="right_shoulder_roll" class="arm" axis="1 0 0" range="-2.6 0.5"/>
            <geom class="visual" type="cylinder" size="0.045 0.03" quat="0.7071 0.7071 0 0" mass="0.6"/>
            <body name="right_shoulder_yaw_link" pos="0 0 -0.04">
              <joint name="right_shoulder_yaw" class="arm" axis="0 0 1" range="-2.6 2.6"/>
              <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.22" size="0.04" mass="1.2"/>
              <body name="right_elbow_link" pos="0 0 -0.25">
                <joint name="right_elbow" class="arm" axis="0 -1 0" range="-0.3 2.6"/>
                <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.24" size="0.035" mass="0.8"/>
                <body name="right_wrist_roll_link" pos="0 0 -0.26">
                  <joint name="right_wrist_roll" class="arm" axis="0 0 1" range="-2.9 2.9"/>
                  <geom class="visual" type="cylinder" size="0.03 0.015" mass="0.3"/>
                  <body name="right_wrist_pitch_link" pos="0 0 -0.03">
                    <joint name="right_wrist_pitch" class="arm" axis="0 1 0" range="-1.5 1.5"/>
                    <site name="right_wrist_ft" size="0.012"/>
                    <geom name="right_palm" class="collision" type="box" size="0.045 0.018 0.05" pos="0 0 -0.055" mass="0.45"/>
                    <site name="right_hand" pos="0 0.020 -0.06" size="0.01"/>
                    <camera name="right_wrist" pos="0 -0.030 -0.02" xyaxes="1 0 0 0 -0.500 0.866" fovy="75"/>
                    <body name="right_thumb_yaw_link" pos="0.045 0.006 -0.03">
                      <joint name="right_thumb_yaw" class="finger" axis="0 0 1" range="0 1.3"/>
                      <geom class="visual" type="sphere" size="0.012" mass="0.02"/>
                      <body name="right_thumb_pitch_link">
                        <joint name="right_thumb_pitch" class="finger" axis="1 0 0" range="0 0.8"/>
                        <geom name="right_thumb" class="fingertip" type="capsule" fromto="0 0 0 0.025 0 -0.04" size="0.01" mass="0.03"/>
                      </body>
                    </body>
                  <body name="right_index_link" pos="0.030 0.009 -0.105">
                    <joint name="right_index" class="finger" axis="1 0 0" range="0 1.6"/>
                    <geom name="right_index" class="fingertip" type="capsule" fromto="0 0 0 0 0 -0.065" size="0.009" mass="0.03"/>
                  </body>
                  <body name="right_middle_link" pos="0.010 0.009 -0.105">
                    <joint name="right_middle" class="finger" axis="1 0 0" range="0 1.6"/>
                    <geom name="right_middle" class="fingertip" type="capsule" fromto="0 0 0 0 0 -0.065" size="0.009" mass="0.03"/>
                  </body>
                  <body name="right_ring_link" pos="-0.010 0.009 -0.105">
                    <joint name="right_ring" class="finger" axis="1 0 0" range="0 1.6"/>
                    <geom name="right_ring" class="fingertip" type="capsule" fromto="0 0 0 0 0 -0.065" size="0.009" mass="0.03"/>
                  </body>
                  <body name="right_pinky_link" pos="-0.030 0.009 -0.105">
                    <joint name="right_pinky" class="finger" axis="1 0 0" range="0 1.6"/>
                    <geom name="right_pinky" class="fingertip" type="capsule" fromto="0 0 0 0 0 -0.065" size="0.009" mass="0.03"/>
                  </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="left_hip_yaw" joint="left_hip_yaw" class="hip_yaw"/>
    <position name="left_hip_roll" joint="left_hip_roll" class="hip_roll"/>
    <position name="left_hip_pitch" joint="left_hip_pitch" class="hip_pitch"/>
    <position name="left_knee" joint="left_knee" class="knee"/>
    <position name="left_ankle_pitch" joint="left_ankle_pitch" class="ankle_pitch"/>
    <position name="left_ankle_roll" joint="left_ankle_roll" class="ankle_roll"/>
    <position name="right_hip_yaw" joint="right_hip_yaw" class="hip_yaw"/>
    <position name="right_hip_roll" joint="right_hip_roll" class="hip_roll"/>
    <position name="right_hip_pitch" joint="right_hip_pitch" class="hip_pitch"/>
    <position name="right_knee" joint="right_knee" class="knee"/>
    <position name="right_ankle_pitch" joint="right_ankle_pitch" class="ankle_pitch"/>
    <position name="right_ankle_roll" joint="right_ankle_roll" class="ankle_roll"/>
    <position name="torso" joint="torso" class="torso"/>
    <position name="left_shoulder_pitch" joint="left_shoulder_pitch" class="arm"/>
    <position name="left_shoulder_roll" joint="left_shoulder_roll" class="arm"/>
    <position name="left_shoulder_yaw" joint="left_shoulder_yaw" class="arm"/>
    <position name="left_elbow" joint="left_elbow" class="arm"/>
    <position name="left_wrist_roll" joint="left_wrist_roll" class="arm"/>
    <position name="left_wrist_pitch" joint="left_wrist_pitch" class="arm"/>
    <position name="left_thumb_yaw" joint="left_thumb_yaw" class="finger"/>
    <position name="left_thumb_pitch" joint="left_thumb_pitch" class="finger"/>
    <position name="left_index" joint="left_index" class="finger"/>
    <position name="left_middle" joint="left_middle" class="finger"/>
    <position name="left_ring" joint="left_ring" class="finger"/>
    <position name="left_pinky" joint="left_pinky" class="finger"/>
    <position name="right_shoulder_pitch" joint="right_shoulder_pitch" class="arm"/>
    <position name="right_shoulder_roll" joint="right_shoulder_roll" class="arm"/>
    <position name="right_shoulder_yaw" joint="right_shoulder_yaw" class="arm"/>
    <position name="right_elbow" joint="right_elbow" class="arm"/>
    <position name="right_wrist_roll" joint="right_wrist_roll" class="arm"/>
    <position name="right_wrist_pitch" joint="right_wrist_pitch" class="arm"/>
    <position name="right_thumb_yaw" joint="right_thumb_yaw" class="finger"/>
    <position name="right_thumb_pitch" joint="right_thumb_pitch" class="finger"/>
    <position name="right_index" joint="right_index" class="finger"/>
    <position name="right_middle" joint="right_middle" class="finger"/>
    <position name="right_ring" joint="right_ring" class="finger"/>
    <position name="right_pinky" joint="right_pinky" class="finger"/>
  </actuator>
  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <force name="left_wrist_force" site="left_wrist_ft"/>
    <torque name="left_wrist_torque" site="left_wrist_ft"/>
    <force name="right_wrist_force" site="right_wrist_ft"/>
    <torque name="right_wrist_torque" site="right_wrist_ft"/>
    <subtreecom name="com_pos" body="pelvis"/>
    <subtreelinvel name="com_vel" body="pelvis"/>
  </sensor>
</mujoco>
