<!-- A user's own structural model for flapcosim.structure.MujocoRigidBody.from_mjcf:
     the flying body ("glider") is a direct child of the world with a free joint, its
     frame at its CG (inertial pos = 0), mass and full inertia tensor about the CG in
     body axes (x forward, y right, z down). The integrator, timestep and gravity given
     here are overridden by flapcosim (RK4, dt/substeps, (0, 0, +g)); contacts are off.
     "test_stand" is a fixed body, present to show that other bodies may exist. -->
<mujoco model="example_free_body">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.002" integrator="Euler" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="test_stand" pos="0 0 2">
      <geom type="box" size="0.1 0.1 0.1" contype="0" conaffinity="0"/>
    </body>
    <body name="glider" pos="0 0 0">
      <freejoint name="glider_free"/>
      <inertial pos="0 0 0" mass="1.2" fullinertia="0.05 0.08 0.12 0.002 -0.004 0.001"/>
      <geom type="box" size="0.3 0.6 0.01" contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>
