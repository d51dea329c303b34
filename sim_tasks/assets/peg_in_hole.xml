<!-- Peg in hole: a base block with a square vertical hole stands in reach of the left arm, a round peg
     stands upright in reach of the right arm. The task's build() makes the base's walls (bottom plate and
     four walls around the hole) from its config, so the hole clearance and depth are config values. -->
<mujoco model="peg_in_hole">
  <include file="table.xml"/>
  <default>
    <default class="object">
      <geom condim="4" friction="1.2 0.02 0.002" solref="0.004 1" solimp="0.95 0.99 0.001"/>
    </default>
    <default class="base_wall">
      <geom type="box" condim="4" friction="0.6 0.02 0.002" solref="0.004 1" solimp="0.95 0.99 0.001"
            density="700" rgba="0.35 0.45 0.75 1"/>
    </default>
  </default>
  <worldbody>
    <body name="base" pos="-0.05 0 0">
      <freejoint name="base_joint"/>
      <!-- walls are added by PegInHoleTask.build; this marks the hole's top centre -->
      <site name="hole_top" pos="0 0 0.04" size="0.002" group="4"/>
    </body>
    <body name="peg" pos="0.1 0 0.04" childclass="object">
      <freejoint name="peg_joint"/>
      <geom name="peg" type="cylinder" size="0.01 0.04" mass="0.04" rgba="0.85 0.7 0.2 1"/>
      <geom name="peg_band" type="cylinder" size="0.0102 0.003" pos="0 0 0.03" mass="0" contype="0"
            conaffinity="0" rgba="0.2 0.2 0.2 1"/>
    </body>
  </worldbody>
</mujoco>
