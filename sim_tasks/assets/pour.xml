<!-- Pouring: a pitcher of "water" (a particle proxy: small frictionless spheres) for the right arm and a cup
     for the left arm. Both containers are open boxes built from five thin box geoms (floor + four walls),
     with their body origin at the centre of the outer bottom face; x is the axis a gripper approaches
     along, y the axis its fingers close along. The pitcher pours over its -y wall (the lip).

     The particles are added by the task (PourTask.build) from the `particle` default class, because their
     number and radius come from the task config.

     Collision bits: bit 0 is the ordinary world (table, fingers, palms, containers); bit 1 is water.
     Particles (contype 2, conaffinity 2) collide with each other and with whatever has bit 1 in its
     conaffinity: the container walls and the table (the task sets the table's bit at build time), never
     with the arms. Particle contacts take the particle's parameters (priority 1): frictionless, condim 1. -->
<mujoco model="pour">
  <include file="table.xml"/>
  <default>
    <default class="container">
      <geom type="box" contype="1" conaffinity="3" condim="4" friction="1.5 0.02 0.002" density="800"
            solref="0.004 1"/>
    </default>
    <default class="particle">
      <geom type="sphere" size="0.0065" contype="2" conaffinity="2" condim="1" priority="1"
            solref="0.01 1" solimp="0.9 0.95 0.001" friction="0 0 0" rgba="0.2 0.45 0.95 1"/>
    </default>
  </default>
  <worldbody>
    <!-- inner 5.0 x 5.6 cm, 6 cm deep; walls and floor 5 mm thick -->
    <body name="pitcher" pos="0.12 0.1 0">
      <freejoint name="pitcher_joint"/>
      <geom name="pitcher_floor" class="container" size="0.03 0.033 0.0025" pos="0 0 0.0025"
            rgba="0.85 0.85 0.9 1"/>
      <geom name="pitcher_lip" class="container" size="0.03 0.0025 0.03" pos="0 -0.0305 0.035"
            rgba="0.9 0.55 0.2 1"/>
      <geom name="pitcher_back" class="container" size="0.03 0.0025 0.03" pos="0 0.0305 0.035"
            rgba="0.85 0.85 0.9 1"/>
      <geom name="pitcher_side_nx" class="container" size="0.0025 0.028 0.03" pos="-0.0275 0 0.035"
            rgba="0.85 0.85 0.9 1"/>
      <geom name="pitcher_side_px" class="container" size="0.0025 0.028 0.03" pos="0.0275 0 0.035"
            rgba="0.85 0.85 0.9 1"/>
    </body>
    <!-- inner 6.0 x 5.6 cm, 4 cm deep; walls and floor 5 mm thick -->
    <body name="cup" pos="-0.12 -0.08 0">
      <freejoint name="cup_joint"/>
      <geom name="cup_floor" class="container" size="0.035 0.033 0.0025" pos="0 0 0.0025"
            rgba="0.9 0.9 0.9 1"/>
      <geom name="cup_wall_ny" class="container" size="0.035 0.0025 0.02" pos="0 -0.0305 0.025"
            rgba="0.2 0.7 0.35 1"/>
      <geom name="cup_wall_py" class="container" size="0.035 0.0025 0.02" pos="0 0.0305 0.025"
            rgba="0.2 0.7 0.35 1"/>
      <geom name="cup_wall_nx" class="container" size="0.0025 0.028 0.02" pos="-0.0325 0 0.025"
            rgba="0.2 0.7 0.35 1"/>
      <geom name="cup_wall_px" class="container" size="0.0025 0.028 0.02" pos="0.0325 0 0.025"
            rgba="0.2 0.7 0.35 1"/>
    </body>
  </worldbody>
</mujoco>
