<!-- Towel folding: the shared workcell plus the towel's look. The towel itself (a flexcomp grid cloth whose
     size, resolution and mass come from TowelFoldConfig) is generated and attached by TowelFoldTask.build,
     because MjSpec cannot resize a flexcomp after the XML has been expanded. -->
<mujoco model="towel_fold">
  <include file="table.xml"/>
  <asset>
    <material name="towel" rgba="0.2 0.45 0.8 1" specular="0" shininess="0" reflectance="0"/>
  </asset>
</mujoco>
