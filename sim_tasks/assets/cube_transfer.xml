<!-- Cube transfer: a 4 cm cube on the table in reach of the right arm. -->
<mujoco model="cube_transfer">
  <include file="table.xml"/>
  <worldbody>
    <body name="cube" pos="0.1 0 0.02">
      <freejoint name="cube_joint"/>
      <geom name="cube" type="box" size="0.02 0.02 0.02" mass="0.05" rgba="0.85 0.15 0.12 1"
            contype="1" conaffinity="1" condim="4" friction="1.5 0.02 0.002" solref="0.004 1"/>
    </body>
  </worldbody>
</mujoco>
