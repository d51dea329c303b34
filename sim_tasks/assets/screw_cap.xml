<!-- Cap screwing: a bottle stands on the table in reach of the left arm, its cap lies (open side down) in
     reach of the right arm. The task's build() adds the cap's inner skirt (a ring of boxes sized from
     its config) and sets the thread pitch, travel and clearances.

     Collision bits: fingers, palms, the table and the bottle body are contype 1 / conaffinity 1. The cap
     shell (what the fingers grip) is contype 0 / conaffinity 1, so it touches those but not the neck's
     collision capsule (contype 2 / conaffinity 3); the hidden skirt (contype 2 / conaffinity 2) touches only the neck. So
     the cap slides down over the neck only when it is centred within the skirt clearance. -->
<mujoco model="screw_cap">
  <include file="table.xml"/>
  <default>
    <default class="object">
      <geom condim="4" friction="1.2 0.02 0.002" solref="0.004 1" solimp="0.95 0.99 0.001"/>
    </default>
    <default class="cap_inner">
      <!-- the skirt slides on the neck: low friction, hidden (group 3), massless -->
      <geom contype="2" conaffinity="2" condim="3" friction="0.1 0.005 0.0001" group="3" mass="0"
            solref="0.004 1" solimp="0.95 0.99 0.001" rgba="0.2 0.6 0.9 1"/>
    </default>
  </default>
  <worldbody>
    <body name="bottle" pos="-0.05 0 0" childclass="object">
      <freejoint name="bottle_joint"/>
      <!-- a square bottle: its box-box contacts with the table and the fingers are MuJoCo's native ones,
           several times cheaper than a cylinder's -->
      <geom name="bottle_body" type="box" size="0.028 0.028 0.045" pos="0 0 0.045" mass="0.3"
            rgba="0.3 0.65 0.4 1"/>
      <geom name="bottle_shoulder" type="cylinder" size="0.02 0.004" pos="0 0 0.094" mass="0.005"
            contype="0" conaffinity="0" rgba="0.3 0.65 0.4 1"/>
      <!-- the neck: drawn as a cylinder, collides as a capsule (native capsule-box contacts with the cap's
           skirt and the fingers); its round top is the thread's lead-in -->
      <geom name="bottle_neck" type="cylinder" size="0.014 0.0175" pos="0 0 0.1075" mass="0.01"
            contype="0" conaffinity="0" rgba="0.85 0.9 0.85 1"/>
      <geom name="bottle_neck_collision" type="capsule" size="0.014 0.0035" pos="0 0 0.1075" mass="0"
            contype="2" conaffinity="3" friction="0.1 0.005 0.0001" group="3"/>
      <!-- Thread follower: its slide and hinge (about the neck axis) are tied by the pitch equality; the
           cap is welded to it once seated on the neck (see sim_tasks/tasks/assembly.py). Its frame is
           where the cap's centre sits when the thread engages; build() places it. -->
      <body name="thread" pos="0 0 0.1235" gravcomp="1">
        <joint name="thread_slide" type="slide" axis="0 0 1" damping="0.01"/>
        <joint name="thread_hinge" type="hinge" axis="0 0 1" armature="0.001" damping="0.002"
               frictionloss="0.01"/>
        <geom name="thread_marker" type="sphere" size="0.002" mass="0.002" contype="0" conaffinity="0"
              group="3"/>
      </body>
    </body>
    <body name="cap" pos="0.1 0 0.009" childclass="object">
      <freejoint name="cap_joint"/>
      <geom name="cap_shell" type="cylinder" size="0.019 0.009" mass="0.015" contype="0" conaffinity="1"
            rgba="0.9 0.55 0.1 1"/>
      <!-- a stripe on the top so that cameras see the cap turn -->
      <geom name="cap_stripe" type="box" size="0.016 0.003 0.0005" pos="0 0 0.0092" mass="0"
            contype="0" conaffinity="0" rgba="0.15 0.15 0.15 1"/>
    </body>
  </worldbody>
  <equality>
    <joint name="thread_pitch" joint1="thread_slide" joint2="thread_hinge" polycoef="0 0.000477 0 0 0"
           solref="0.002 1" solimp="0.99 0.999 0.0001"/>
    <weld name="cap_on_thread" body1="thread" body2="cap" active="false" solref="0.004 1"
          solimp="0.95 0.99 0.001"/>
  </equality>
</mujoco>
