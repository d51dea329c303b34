<!-- Shared ALOHA-style workcell: table top at z = 0, lights without shadows, the overhead `top` camera,
     and visual settings that are cheap in software (EGL/llvmpipe) rendering. Task scenes include it. -->
<mujoco model="workcell">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <rgba haze="0 0 0 0"/>
  </visual>
  <asset>
    <material name="table" rgba="0.55 0.5 0.45 1" reflectance="0"/>
    <material name="floor" rgba="0.25 0.27 0.3 1" reflectance="0"/>
  </asset>
  <worldbody>
    <light name="key" pos="0 -0.3 1.5" dir="0 0.2 -1" directional="true" castshadow="false" diffuse="0.6 0.6 0.6"/>
    <!-- the floor collides, so that an object knocked off the table lands there (a cap or peg that fell
         through it would leave metrics and states of tens of metres); nothing reaches it in a normal
         episode, so it changes no trajectory that stays on the table. A box, not a plane: a plane is paired with
         every body in the broad phase (5% of a pour step, measured), a box only with what comes near it -->
    <geom name="floor" type="box" size="2 2 0.05" pos="0 0 -0.8" material="floor" contype="1" conaffinity="1"
          condim="3" friction="1 0.005 0.0001"/>
    <geom name="table" type="box" size="0.6 0.4 0.02" pos="0 0 -0.02" material="table"
          contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001"/>
    <camera name="top" pos="0 -0.12 0.72" xyaxes="1 0 0 0 0.985 0.174" fovy="78"/>
  </worldbody>
</mujoco>
