<!-- Flat-ground scene for the humanoid tasks: a 60 m x 60 m floor, lights, a fixed wide `top` camera over
     the walking area, a 0.70 m table (mocap, placed per episode) and a visual reach marker for
     walk_and_reach, and the carry payload (a free box). Each task deletes what it does not use in
     build(). World frame: the robot starts at the origin facing +x. -->
<mujoco model="locomotion">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <rgba haze="0 0 0 0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.25 0.27 0.3"
             rgb2="0.32 0.34 0.37"/>
    <material name="floor" texture="grid" texrepeat="30 30" reflectance="0"/>
    <material name="table" rgba="0.55 0.5 0.45 1" reflectance="0"/>
  </asset>
  <worldbody>
    <light name="key" pos="2 -1 4" dir="0 0.3 -1" directional="true" castshadow="false" diffuse="0.6 0.6 0.6"/>
    <geom name="floor" type="plane" size="30 30 0.1" material="floor" contype="1" conaffinity="1" condim="3"
          friction="1 0.005 0.0001"/>
    <camera name="top" pos="2.5 -6.5 3.2" xyaxes="1 0 0 0 0.45 0.893" fovy="60"/>
    <!-- table: origin at the middle of the top's front edge, floor level; a slab top (0.66-0.70 m, so the reach point at 0.8 m leaves room for the fingers) on a
         pedestal at the back, so a crouching robot's knees fit under the top -->
    <body name="table" mocap="true" pos="3.5 0 0">
      <geom name="table" type="box" size="0.3 0.6 0.02" pos="0.3 0 0.68" material="table" contype="1"
            conaffinity="1" condim="3"/>
      <geom name="table_pedestal" type="box" size="0.06 0.4 0.33" pos="0.5 0 0.33" material="table" contype="1"
            conaffinity="1" condim="3"/>
    </body>
    <body name="reach_target" mocap="true" pos="3.3 0 0.8">
      <geom name="reach_target" type="sphere" size="0.025" rgba="0.1 0.8 0.2 0.6" contype="0" conaffinity="0"/>
    </body>
    <!-- carry payload: a 0.12 x 0.32 x 0.12 m box (about a box of books at 5 kg) carried on the upturned
         palms; its mass is set per task config -->
    <body name="payload" pos="0.4 0 1.0">
      <freejoint name="payload_joint"/>
      <geom name="payload" type="box" size="0.06 0.16 0.06" mass="2.0" rgba="0.8 0.55 0.2 1" contype="1"
            conaffinity="1" condim="4" friction="1.2 0.02 0.002"/>
    </body>
  </worldbody>
</mujoco>
