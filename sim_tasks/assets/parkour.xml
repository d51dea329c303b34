<!-- Parkour scene for the humanoid: lights, a fixed `top` camera over the course start, a terrain material, and
     no floor: the course boxes (added by the parkour task's build(), sim_tasks.terrain.attach_course) are the
     only ground, so a gap or a pit is a real hole. World frame: the robot starts at the origin facing +x. -->
<mujoco model="parkour">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>
  <!-- a fixed extent: the spare terrain boxes wait 1 km below the course, which would otherwise make the
       computed extent (and with it the cameras' near plane, znear x extent) a kilometre -->
  <statistic extent="6" center="4 0 0.5"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <rgba haze="0 0 0 0"/>
    <map znear="0.02" zfar="50"/>
  </visual>
  <asset>
    <!-- texuniform: the checker is 0.5 m in world units on every box face, so edges and sizes read in images -->
    <texture name="terrain" type="2d" builtin="checker" width="64" height="64" rgb1="0.36 0.38 0.42"
             rgb2="0.5 0.52 0.55"/>
    <material name="terrain" texture="terrain" texuniform="true" texrepeat="2 2" reflectance="0"/>
  </asset>
  <worldbody>
    <light name="key" pos="2 -1 4" dir="0 0.3 -1" directional="true" castshadow="false" diffuse="0.6 0.6 0.6"/>
    <camera name="top" pos="2.5 -6.5 3.2" xyaxes="1 0 0 0 0.45 0.893" fovy="60"/>
  </worldbody>
</mujoco>
